"""Missions flown at speed (NAV_TRAJ 1, fc.core.cornering through fc.core.guidance): PX4's
corner speed, the table within the MPC_* limits, MAVSDK mission.py's geometry flown closed
loop by the FC's Flight with the plant model, and mode switches at 10 m/s that continue the
reference instead of stepping it."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from common.airframe import QuadParams
from common.frames import Home, geodetic_to_enu
from common.mavlink.modes import MISSION
from common.parameters import SPEC_BY_NAME
from common.state_layout import X_DZ
from fc.core.config import configs_from_params
from fc.core.control import R_ACC, R_POS, R_VEL
from fc.core.cornering import brake, change_dist, change_time, corner_speed, plan_run
from fc.core.guidance import (
    NAV_LAND,
    NAV_RTL,
    NAV_WAYPOINT,
    SET_SPEED,
    GuidanceConfig,
    NavItem,
    plan_mission,
    reference_at,
)
from fc.core.shaping import ShapingLimits
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from missions import Loop, gains_path, read_parm
from missions.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
)
from sim_plant.dynamics import new_work, rk4_step
from sim_plant.params import Disturbance, initial_state

DT = 0.002
LIM = ShapingLimits()
TILT_BOUND_DEG = 50.0  # MPC_TILTMAX_AIR 45 plus a small margin
NAV_ACC_RAD_M = SPEC_BY_NAME["NAV_ACC_RAD"].default  # PX4's 10 m


# --- the corner speed and the speed profile --------------------------------------------

@pytest.mark.parametrize(("alpha_deg", "acc", "radius", "p", "expected"), [
    (90.0, 3.0, 2.0, 0.5, math.sqrt(3.0)),
    (120.0, 3.0, 10.0, 0.5, math.sqrt(0.5 * 3.0 * 10.0 * math.tan(math.radians(60.0)))),
    (30.0, 2.0, 0.3, 1.0, math.sqrt(2.0 * 0.3 * math.tan(math.radians(15.0)))),
    (0.0, 3.0, 2.0, 0.5, 0.0),  # a reversal stops
])
def test_corner_speed_is_pxs_formula(alpha_deg: float, acc: float, radius: float, p: float,
                                     expected: float) -> None:
    assert corner_speed(math.radians(alpha_deg), acc, radius, p) == pytest.approx(expected)


def test_straight_on_keeps_the_cruise_and_a_reversal_stops() -> None:
    assert corner_speed(math.pi, 3.0, 2.0, 0.5) == math.inf
    pts = [np.zeros(3), np.array([20.0, 0.0, 5.0]), np.array([40.0, 0.0, 5.0])]
    flat = [np.zeros(3), np.array([20.0, 0.0, 0.0]), np.array([40.0, 0.0, 0.0])]
    run = plan_run(flat, [5.0, 5.0], LIM, 0.3, 0.5)
    assert run is not None
    # Straight on: the speed flows through the middle waypoint at the cruise.
    ends = [float(np.linalg.norm(p.v0 + p.dv)) for p in run.pieces]
    assert min(ends[:-1]) == pytest.approx(5.0) and ends[-1] == 0.0
    back = plan_run([pts[0], pts[1], pts[0]], [5.0, 5.0], LIM, 2.0, 0.5)
    assert back is not None
    # A 180 deg reversal: the velocity is zero where the first leg ends.
    end_vels = [p.v0 + p.dv for p in back.pieces]
    assert min(float(np.linalg.norm(v)) for v in end_vels[:-1]) == 0.0


def test_change_distance_is_the_mean_speed_times_the_time() -> None:
    assert change_dist(0.0, 10.0, 3.0, 4.0) == pytest.approx(5.0 * max(5.0, math.sqrt(15.0)))
    assert change_time(0.0, 3.0, 4.0) == 0.0
    stop = brake(np.array([10.0, 0.0, 3.0]), LIM)
    assert stop.dur_s == pytest.approx(max(1.5 * 10.0 / 3.0, 1.5 * 3.0 / 3.0,
                                           math.sqrt(60.0 / 4.0)))


def _rows(table: np.ndarray, t0: float, t1: float) -> np.ndarray:
    ref = np.zeros(12)
    out = []
    for t in np.arange(t0, t1, DT):
        reference_at(table, float(t), ref)
        out.append(ref.copy())
    return np.array(out)


def _within(rows: np.ndarray, v_cap: float, lim: ShapingLimits) -> None:
    eps = 1e-6
    vh = np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1])
    assert vh.max() <= min(v_cap, lim.xy_vel_max_mps) + eps
    assert rows[:, R_VEL + 2].max() <= lim.z_vel_up_mps + eps
    assert rows[:, R_VEL + 2].min() >= -lim.z_vel_dn_mps - eps
    ah = np.hypot(rows[:, R_ACC], rows[:, R_ACC + 1])
    assert ah.max() <= lim.acc_hor_mps2 + eps
    assert rows[:, R_ACC + 2].max() <= lim.acc_up_mps2 + eps
    assert rows[:, R_ACC + 2].min() >= -lim.acc_dn_mps2 - eps
    # Continuous acceleration, jerk within MPC_JERK_AUTO (per tick differences).
    jerk = np.linalg.norm(np.diff(rows[:, R_ACC:R_ACC + 3], axis=0), axis=1) / DT
    assert jerk.max() <= lim.jerk_mps3 * (1.0 + 1e-3) + eps
    # Continuous position and velocity: the reference never jumps.
    dp = np.linalg.norm(np.diff(rows[:, R_POS:R_POS + 3], axis=0), axis=1)
    assert dp.max() <= DT * (math.hypot(lim.xy_vel_max_mps, lim.z_vel_up_mps) + 0.1)


_xy = st.floats(-60.0, 60.0)
_lim = st.builds(ShapingLimits, xy_vel_max_mps=st.floats(2.0, 20.0),
                 acc_hor_mps2=st.floats(0.5, 8.0), acc_up_mps2=st.floats(0.5, 8.0),
                 acc_dn_mps2=st.floats(0.5, 8.0), jerk_mps3=st.floats(1.0, 20.0))


@settings(max_examples=25, deadline=None)
@given(lim=_lim, wps=st.lists(st.tuples(_xy, _xy, st.floats(2.0, 30.0)), min_size=2,
                              max_size=5),
       speed=st.floats(1.0, 12.0), acc_rad=st.floats(0.1, 10.0))
def test_property_the_table_stays_within_the_limits_and_passes_each_waypoint(  # type: ignore[no-untyped-def]
        lim, wps, speed, acc_rad) -> None:
    cfg = GuidanceConfig(traj=1, acc_rad_m=acc_rad, limits=lim)
    start = np.array([0.0, 0.0, 10.0])
    items = [NavItem(SET_SPEED, speed_mps=speed)] + [
        NavItem(NAV_WAYPOINT, w, seq=i) for i, w in enumerate(wps)]
    plan = plan_mission(items, start, 0.0, 0.0, cfg)
    rows = _rows(plan.table, 0.0, plan.end_s + 0.5)
    _within(rows, speed, lim)
    pos = rows[:, R_POS:R_POS + 3]
    for w in wps:  # the reference passes within the acceptance radius (to 0.1 mm: sampling)
        assert np.linalg.norm(pos - np.array(w), axis=1).min() <= acc_rad + 1e-4
    np.testing.assert_allclose(pos[-1], wps[-1], atol=1e-6)
    np.testing.assert_allclose(rows[-1, R_VEL:R_VEL + 3], 0.0, atol=1e-9)
    done = [t for s, t in plan.item_done_s if s >= 0]
    assert done == sorted(done) and len(done) == len(wps)


def test_nav_traj_is_declared_1_and_the_paper_loop_sets_0() -> None:
    assert configs_from_params({}).guidance.traj == 1
    assert configs_from_params(Loop.PAPER.applied({})).guidance.traj == 0


# --- closed loop: the FC's Flight on the plant model -----------------------------------

Script = Callable[[Flight, float], None]
MISSION_PY_WPS = ((47.398039859999997, 8.5455725400000002),
                  (47.398036222362471, 8.5450146439425509),
                  (47.397825620791885, 8.5450092830163271))
"""MAVSDK-Python examples/mission.py: three waypoints at 25 m, 10 m/s, then RTL."""


def _mission_py() -> tuple[MissionItem, ...]:
    out: list[MissionItem] = []
    for lat, lon in MISSION_PY_WPS:  # MAVSDK sends each waypoint, then its speed
        out.append(MissionItem(MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon, alt_m=25.0))
        out.append(MissionItem(MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=10.0, param3=-1.0))
    out.append(MissionItem(MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return tuple(out)


def flight_run(script: Script, seconds: float, params: dict[str, float] | None = None
               ) -> dict[str, np.ndarray]:
    """Fly ``script`` with paper-pso's gains; per tick: tilt (deg), position, reference."""
    reg = ParamRegistry()
    for k, v in {**read_parm(gains_path("paper-pso")), **(params or {})}.items():
        assert reg.set(k, v)[0]
    f = Flight(reg, Home())
    p, dist = QuadParams().as_array(), Disturbance().as_array()
    x, work, t = initial_state(), new_work(), 0.0
    f.set_state(x[:12].copy(), t)
    assert f.arm(True) is None
    tilt, pos, ref, reached = [], [], [], []
    while t < seconds and f.armed:
        script(f, t)
        f.set_state(x[:12].copy(), t)
        reached += f.tick().reached
        ref.append(f.ref.copy())
        omega = f.out[0:4].copy()
        for j in range(2):
            rk4_step(x, omega, t + j * 0.001, 0.001, p, dist, work)
        t += DT
        assert np.isfinite(x).all()
        tilt.append(math.degrees(math.acos(min(1.0, math.cos(x[0]) * math.cos(x[1])))))
        pos.append(x[3:6].copy())
    return {"tilt": np.array(tilt), "pos": np.array(pos), "ref": np.array(ref),
            "reached": np.array(reached), "armed": np.array(f.armed)}


def test_mission_py_flies_at_speed_through_its_corners_and_lands_home() -> None:
    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            assert f.start_mission(_mission_py()) is None
    r = flight_run(script, 150.0)
    assert not r["armed"]  # landed and disarmed
    pos, ref = r["pos"], r["ref"]
    assert r["tilt"].max() <= TILT_BOUND_DEG
    err = np.linalg.norm(pos - ref[:, R_POS:R_POS + 3], axis=1)
    assert err.max() < 0.1  # the vehicle follows its reference (measured 1.3 cm)
    home = Home()
    for lat, lon in MISSION_PY_WPS:
        e, n, _ = geodetic_to_enu(lat, lon, home.alt_m + 25.0, home)
        miss = np.linalg.norm(pos - np.array([e, n, 25.0]), axis=1).min()
        assert miss <= NAV_ACC_RAD_M  # (measured 1.47 m; 0.10 m at NAV_ACC_RAD 0.3)
    assert np.linalg.norm(pos[-1, :2]) < 1.0 and pos[-1, 2] < 0.05
    vh = np.hypot(ref[:, R_VEL], ref[:, R_VEL + 1])
    assert 9.0 < vh.max() <= 10.0 + 1e-6  # 10 m/s is the peak, not the mean
    assert list(r["reached"]) == list(range(7))
    # PX4's default NAV_ACC_RAD: the 90 deg corner (the second waypoint) is flown at speed,
    # not nearly stopped: the reference's speed where it passes nearest it.
    e, n, _ = geodetic_to_enu(*MISSION_PY_WPS[1], home.alt_m + 25.0, home)
    nearest = int(np.argmin(np.linalg.norm(ref[:, R_POS:R_POS + 3] - (e, n, 25.0), axis=1)))
    assert vh[nearest] > 2.5  # measured 2.81 m/s (0.49 at NAV_ACC_RAD 0.3)


def _dash_then(switch: Callable[[Flight], object]) -> Script:
    """A 10 m/s dash east at 25 m, then ``switch`` once the reference is at 10 m/s."""
    state = {"switched": False}

    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            f.fly_nav(MISSION, [NavItem(SET_SPEED, speed_mps=10.0),
                                NavItem(NAV_WAYPOINT, (0.0, 0.0, 25.0)),
                                NavItem(NAV_WAYPOINT, (300.0, 0.0, 25.0))])
        elif not state["switched"] and f.ref[R_VEL] >= 10.0 - 1e-9:
            switch(f)
            state["switched"] = True
    return script


@pytest.mark.parametrize("switch", [Flight.hold, Flight.land, Flight.rtl],
                         ids=["hold", "land", "rtl"])
def test_a_mode_switch_at_10_mps_brakes_from_the_reference_in_force(switch) -> None:  # type: ignore[no-untyped-def]
    r = flight_run(_dash_then(switch), 120.0)
    ref, tilt = r["ref"], r["tilt"]
    assert tilt.max() <= TILT_BOUND_DEG
    vel = ref[:, R_VEL:R_VEL + 3]
    # No velocity step anywhere: at most what MPC_ACC_HOR gives in one tick.
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= LIM.acc_hor_mps2 * DT + 1e-6
    err = np.linalg.norm(r["pos"] - ref[:, R_POS:R_POS + 3], axis=1)
    assert err.max() < 0.2
    if switch is not Flight.hold:
        assert not r["armed"] and r["pos"][-1, 2] < 0.05
    if switch is Flight.rtl:
        assert np.linalg.norm(r["pos"][-1, :2]) < 1.0


def test_the_paper_loop_still_plans_from_the_vehicle_at_rest() -> None:
    # NAV_TRAJ 0: the same switch plans from the position with no velocity (a step).
    r = flight_run(_dash_then(Flight.hold), 30.0, {"NAV_TRAJ": 0, "NAV_CRUISE_SPD": 10.0})
    vel = r["ref"][:, R_VEL:R_VEL + 3]
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() > 5.0


def test_rtl_without_items_is_planned_with_the_same_planner() -> None:
    cfg = GuidanceConfig(traj=1)
    plan = plan_mission([NavItem(NAV_RTL)], np.array([40.0, 30.0, 25.0]), 0.0, 0.0, cfg,
                        start_vel_enu_mps=np.array([0.0, 8.0, 0.0]))
    rows = _rows(plan.table, 0.0, plan.end_s + 0.5)
    _within(rows, cfg.xy_cruise_mps + 8.0, LIM)
    np.testing.assert_allclose(rows[0, R_VEL:R_VEL + 3], (0.0, 8.0, 0.0))
    np.testing.assert_allclose(rows[-1, R_POS:R_POS + 3], 0.0, atol=1e-6)
    assert np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1])[int(8.0 / DT):].max() <= \
        cfg.xy_cruise_mps + 1e-6


def test_do_change_speed_mid_leg_flows_into_the_new_speed_within_the_limits() -> None:
    from fc.vehicle.navigation import change_speed

    state = {"t": math.inf}
    dash = _dash_then(lambda f: None)

    def script(f: Flight, t: float) -> None:
        dash(f, t)
        if state["t"] == math.inf and f.ref[R_VEL] >= 10.0 - 1e-9:
            assert change_speed(f, f.registry, (1.0, 4.0, -1.0, 0.0, 0.0, 0.0, 0.0)) is None
            state["t"] = t
    r = flight_run(script, 40.0)
    ref, t_change = r["ref"], int(state["t"] / DT)
    vel = ref[:, R_VEL:R_VEL + 3]
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= LIM.acc_hor_mps2 * DT + 1e-6
    # No stop: it slows along the leg, at 4 m/s within 3 s (10 -> 4 at MPC_ACC_HOR 3: 3 s).
    assert vel[t_change:t_change + int(3.0 / DT), 0].min() > 3.9
    assert vel[t_change + int(3.0 / DT) + 1, 0] == pytest.approx(4.0, abs=1e-6)
    assert r["tilt"].max() <= TILT_BOUND_DEG


@pytest.mark.parametrize("radius", [2.0, 5.0, 30.0])
def test_a_loiter_after_a_fast_leg_stays_within_the_acceleration(radius: float) -> None:
    from fc.core.guidance import NAV_LOITER

    cfg = GuidanceConfig(traj=1)
    items = [NavItem(SET_SPEED, speed_mps=10.0), NavItem(NAV_WAYPOINT, (40.0, 0.0, 10.0)),
             NavItem(NAV_LOITER, (40.0 + radius, 0.0, 10.0), radius_m=radius, turns=2.0)]
    plan = plan_mission(items, np.array([0.0, 0.0, 10.0]), 0.0, 0.0, cfg)
    _within(_rows(plan.table, 0.0, plan.end_s + 0.5), 10.0, LIM)


def _climb_then(switch: Callable[[Flight], object]) -> Script:
    """An offboard attitude climb (thrust 0.7, level) to 10 m/s, then ``switch``."""
    state = {"switched": False}

    def script(f: Flight, t: float) -> None:
        if state["switched"]:
            return
        f.set_attitude_target((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.7, t)
        if t == 0.0:
            assert f.offboard(t) is None
        if f.x[X_DZ] >= 10.0:
            switch(f)
            state["switched"] = True
    return script


def _goto_then(switch: Callable[[Flight], object]) -> Script:
    """A shaped goto 300 m east at 10 m/s, then ``switch`` once at that speed."""
    state = {"switched": False}

    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            assert f.shaped_target(np.array([300.0, 0.0, 25.0]), 0.0, 10.0) is None
        elif not state["switched"] and f.ref[R_VEL] >= 10.0 - 1e-6:
            switch(f)
            state["switched"] = True
    return script


@pytest.mark.parametrize("switch", [Flight.hold, Flight.land, Flight.rtl],
                         ids=["hold", "land", "rtl"])
@pytest.mark.parametrize("before", [_climb_then, _goto_then], ids=["climb", "goto"])
def test_a_switch_from_any_source_continues_its_velocity(before, switch) -> None:  # type: ignore[no-untyped-def]
    r = flight_run(before(switch), 150.0)
    ref, pos = r["ref"], r["pos"]
    assert r["tilt"].max() <= TILT_BOUND_DEG
    vel = ref[:, R_VEL:R_VEL + 3]
    # The brake starts from the velocity in force: no step (a climb's reference is the
    # vehicle's own state, which changes by its acceleration in a tick).
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= 0.1
    if switch is not Flight.hold:
        assert not r["armed"] and pos[-1, 2] < 0.05
    if switch is Flight.rtl:
        assert np.linalg.norm(pos[-1, :2]) < 1.0


@settings(max_examples=25, deadline=None)
@given(wps=st.lists(st.tuples(_xy, _xy, st.floats(2.0, 30.0)), min_size=1, max_size=3),
       speed=st.floats(1.0, 12.0), heading=st.floats(-math.pi, math.pi),
       v_start=st.floats(0.0, 10.0), vz_start=st.floats(-1.5, 3.0))
# Found in CI: the join onto a steeper descent ended at 1.52 m/s down (limit 1.5).
@example(wps=[(0.0, 11.0, 2.0)], speed=1.0, heading=2.0, v_start=4.0, vz_start=0.0)
# And: a climb at 1 m/s onto a flatter line ended the join 1.014 m/s over the ground (1.0).
@example(wps=[(0.0, 3.0, 12.0)], speed=1.0, heading=1.0, v_start=1.0, vz_start=1.0)
def test_property_a_plan_from_a_velocity_continues_it_within_the_limits(  # type: ignore[no-untyped-def]
        wps, speed, heading, v_start, vz_start) -> None:
    cfg = GuidanceConfig(traj=1)
    v0 = np.array([v_start * math.cos(heading), v_start * math.sin(heading), vz_start])
    items = [NavItem(SET_SPEED, speed_mps=speed)] + [NavItem(NAV_WAYPOINT, w) for w in wps]
    plan = plan_mission(items, np.array([0.0, 0.0, 10.0]), 0.0, 0.0, cfg,
                        start_vel_enu_mps=v0)
    rows = _rows(plan.table, 0.0, plan.end_s + 0.5)
    np.testing.assert_allclose(rows[0, R_VEL:R_VEL + 3], v0, atol=2e-3)
    _within(rows, max(speed, v_start), LIM)
    np.testing.assert_allclose(rows[-1, R_POS:R_POS + 3], wps[-1], atol=1e-6)


# --- the last waypoint flown on into RTL or LAND (PX4 does not stop there) -------------------

RETURN_RUN = [NavItem(SET_SPEED, speed_mps=10.0), NavItem(NAV_WAYPOINT, (0.0, 0.0, 25.0), seq=0),
              NavItem(NAV_WAYPOINT, (100.0, 0.0, 25.0), seq=1),
              NavItem(NAV_WAYPOINT, (100.0, 100.0, 25.0), seq=2)]
"""A run east and north; then RTL home (a 135 deg turn) or LAND at (0, 100) (90 deg)."""


@pytest.mark.parametrize("last", [NavItem(NAV_RTL, seq=3),
                                  NavItem(NAV_LAND, (0.0, 100.0, 0.0), seq=3)],
                         ids=["rtl", "land"])
def test_the_last_waypoint_is_flown_on_into_rtl_or_land_without_a_stop(last: NavItem) -> None:
    # PX4: a LAND item is the triplet's next (its corner blended, the landing point reached
    # at the current altitude first); an RTL item hands the smoothed velocity to RTL, which
    # returns at the current altitude above RTL_RETURN_ALT. Before: a stop at (100, 100).
    cfg = GuidanceConfig(traj=1, xy_cruise_mps=10.0, acc_rad_m=NAV_ACC_RAD_M)
    plan = plan_mission([*RETURN_RUN, last], np.array([0.0, 0.0, 25.0]), 0.0, 0.0, cfg)
    rows = _rows(plan.table, 0.0, plan.end_s + 0.5)
    _within(rows, 10.0, LIM)
    vh = np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1])
    fast = int(np.argmax(vh > 5.0))
    stop = fast + int(np.argmax(vh[fast:] < 0.05))  # the first stop after the run is up
    end = (0.0, 0.0) if last.kind == NAV_RTL else (0.0, 100.0)
    np.testing.assert_allclose(rows[stop, R_POS:R_POS + 3], (*end, 25.0), atol=0.01)
    corner = np.linalg.norm(rows[:, R_POS:R_POS + 2] - (100.0, 100.0), axis=1).argmin()
    # Through the corner at its speed, v cos(turn / 2) mid-blend: measured 0.95 m/s (RTL, a
    # 135 deg turn), 2.74 (LAND, 90 deg); before, a stop there.
    assert vh[corner] > 0.9
    np.testing.assert_allclose(rows[-1, R_POS:R_POS + 3], (*end, 0.0), atol=1e-6)
    done = dict(plan.item_done_s)
    assert done[2] == pytest.approx(corner * DT, abs=0.05)  # reached mid-blend, not stopped
    assert done[2] < done[3]


def test_a_mission_ending_rtl_flies_on_from_its_last_waypoint_and_lands_home() -> None:
    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            f.fly_nav(MISSION, [*RETURN_RUN, NavItem(NAV_RTL, seq=3)])
    r = flight_run(script, 120.0)
    assert not r["armed"] and np.linalg.norm(r["pos"][-1, :2]) < 1.0
    assert r["tilt"].max() <= TILT_BOUND_DEG
    err = np.linalg.norm(r["pos"] - r["ref"][:, R_POS:R_POS + 3], axis=1)
    assert err.max() < 0.1
    vh = np.hypot(r["ref"][:, R_VEL], r["ref"][:, R_VEL + 1])
    corner = np.linalg.norm(r["pos"][:, :2] - (100.0, 100.0), axis=1).argmin()
    assert vh[corner] > 0.9  # (a stop before)
