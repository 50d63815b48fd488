"""groundstation.telemetry.scene: what the Rerun view and the MCAP export draw, from tick
samples and from the FC's log alike; the mission and fence in ENU from the FC's
``mission/plan`` answer and from a mission file alike."""

from __future__ import annotations

import dataclasses

import msgspec
import numpy as np

from common import telemetry as tm
from common.frames import DEFAULT_HOME, euler_to_quat
from common.state_layout import X_EULER, X_EULER_RATE, X_POS, X_VEL
from fc.core import flightlog
from groundstation.sitl.runner import ROOT
from groundstation.telemetry import scene
from missions import read_mission_file, read_plan_fence

FENCE_PLAN = str(ROOT / "missions" / "fence_example.plan")


def _tick(tick: int, row: np.ndarray, ueq: list[float], cmd: list[float]) -> tm.Tick:
    """A tick sample carrying ``row`` as the FC sends it (common.telemetry.schema: the
    attitude and position streams with their rates, smc_terms with the equivalent parts
    first, rotor_cmd with the speeds before the clip first)."""
    c = {k: v.tolist() for k, v in flightlog.columns(row[None, :]).items()}
    x = row[flightlog.OFFSETS["x"]]
    return tm.Tick(tick, tick * 2000, 0, tick,
                   (*x[X_EULER], *x[X_EULER_RATE]), (*x[X_POS], *x[X_VEL]), tuple(c["ref"][0]),
                   tuple(c["err"][0]), tuple(c["surf"][0]),
                   (*ueq, *c["usw"][0], *c["u"][0], *c["angles_d"][0], *c["sat"][0]),
                   (*cmd, *c["omega"][0]),
                   (bool(c["armed"][0][0]), int(c["main_mode"][0][0]), int(c["sub_mode"][0][0])))


def test_tick_samples_become_the_log_rows_they_carry() -> None:
    rng = np.random.default_rng(3)
    rows = rng.normal(size=(5, flightlog.WIDTH))
    rows[:, flightlog.OFFSETS["armed"]] = 1.0
    rows[:, flightlog.OFFSETS["main_mode"]] = 4.0
    rows[:, flightlog.OFFSETS["sub_mode"]] = 4.0
    ticks = [_tick(i + 1, rows[i], [9.0] * 6, [-1.0] * 4) for i in range(5)]
    rec = scene.rows_from_ticks(ticks)
    np.testing.assert_array_equal(rec.rows, rows)
    np.testing.assert_array_equal(rec.ticks, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(rec.t_us, [2000, 4000, 6000, 8000, 10000])
    # a stream decimated away: NaN in its blocks, the others intact
    thin = msgspec.structs.replace(ticks[0], smc_surface=None)
    one = scene.rows_from_ticks([thin]).rows[0]
    assert np.isnan(one[flightlog.OFFSETS["surf"]]).all()
    np.testing.assert_array_equal(one[flightlog.OFFSETS["err"]], rows[0, flightlog.OFFSETS["err"]])


def test_the_pose_quaternion_is_the_euler_attitude() -> None:
    rng = np.random.default_rng(4)
    euler = rng.uniform(-1.2, 1.2, size=(50, 3))
    q = scene.quaternions_xyzw(euler)
    for e, qx in zip(euler, q, strict=True):
        w, x, y, z = euler_to_quat(*e)
        np.testing.assert_allclose(qx, [x, y, z, w], atol=1e-12)


def test_mode_changes_name_each_change_once() -> None:
    rows = np.zeros((6, flightlog.WIDTH))
    armed, main = flightlog.OFFSETS["armed"], flightlog.OFFSETS["main_mode"]
    rows[:, main] = 4.0  # AUTO
    rows[:, flightlog.OFFSETS["sub_mode"]] = 3.0  # LOITER: HOLD
    rows[2:5, armed] = 1.0
    rows[4:, flightlog.OFFSETS["sub_mode"]] = 4.0  # MISSION
    rec = scene.Records(np.arange(1, 7), np.arange(6) * 2000, rows)
    assert scene.mode_changes(rec) == [(0, "HOLD disarmed"), (2, "HOLD armed"),
                                       (4, "MISSION armed"), (5, "MISSION disarmed")]
    assert scene.mode_changes(rec, "HOLD disarmed")[0] == (2, "HOLD armed")


def test_the_fc_plan_answer_and_the_mission_file_draw_the_same_geometry() -> None:
    mission, _ = read_mission_file(FENCE_PLAN)
    fence, _ = read_plan_fence(FENCE_PLAN)

    # as fc.telemetry sends it: NaN as null
    doc = msgspec.json.decode(tm.encode_json({
        "home": list(DEFAULT_HOME), "mission": [dataclasses.asdict(i) for i in mission],
        "fence": dataclasses.asdict(fence), "gf_max_hor_m": 0.0}))
    assert isinstance(doc, dict)
    a = scene.plan_from_doc(doc)
    b = scene.plan_from_file(FENCE_PLAN, DEFAULT_HOME)
    np.testing.assert_array_equal(a.waypoints_m, b.waypoints_m)
    assert a.labels == b.labels and a.outline_names == b.outline_names
    assert a.outline_names == ("inclusion polygon 1", "exclusion circle 1")
    assert a.inclusion == (True, False)
    for oa, ob in zip(a.outlines_m, b.outlines_m, strict=True):
        np.testing.assert_array_equal(oa, ob)
    poly, circle = a.outlines_m
    np.testing.assert_array_equal(poly[0], poly[-1])  # closed
    ring = circle[:-1, :2]  # (the last point closes the loop)
    r = np.hypot(*(ring - ring.mean(axis=0)).T)
    np.testing.assert_allclose(r, 1.0, atol=1e-3)  # the exclusion circle's radius, m
    # the takeoff (no horizontal position) drawn above home at its altitude
    np.testing.assert_allclose(a.waypoints_m[0], [0.0, 0.0, mission[0].alt_m])
    limited = scene.plan_from_doc({**doc, "gf_max_hor_m": 30.0})
    assert limited.outline_names[-1] == "GF_MAX_HOR_DIST"
    np.testing.assert_allclose(np.hypot(*limited.outlines_m[-1][:, :2].T), 30.0)
