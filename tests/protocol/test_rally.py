"""Rally points (mission_type RALLY) over the mission protocol: uploaded, kept across a
restart, downloaded, cleared, refused naming the value received, and used by RTL (the
nearest of home and the rally points, as PX4's RTL_TYPE 0)."""

import math
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home, LocalTangentPlane, enu_to_geodetic
from common.hil import state_messages
from common.mavlink.modes import RTL
from fc.core.guidance import reference_at
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import MissionStore
from fc.vehicle.vehicle import build_vehicle
from tests.protocol.test_mission_protocol import _direct, _from, _types, _upload_raw

RALLY = ml.MAV_MISSION_TYPE_RALLY
HOME = Home(47.397742, 8.545594, 488.0)


def _point(e_m, n_m, alt_m=10.0, frame=6):
    lat, lon, _ = enu_to_geodetic(e_m, n_m, 0.0, HOME)
    return (frame, 5100, (0.0, 0.0, 0.0, 0.0), int(round(lat * 1e7)), int(round(lon * 1e7)),
            alt_m)


def test_rally_upload_download_clear_and_persistence(tmp_path: Path) -> None:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    store = MissionStore(tmp_path / "mission.json")
    v = build_vehicle(ParamRegistry(None), store, HOME, 1, fc)
    svc = v.services

    def upload(items, now_s=0.0):
        svc.handle(_from(gcs, ml.mission_count(1, 1, len(items), RALLY)), "gcs", now_s)
        out = _types(gcs)
        for seq, (frame, cmd, params, x, y, z) in enumerate(items):
            svc.handle(_from(gcs, ml.mission_item_int(1, 1, seq, frame, cmd, params, x, y, z,
                                                      mission_type=RALLY)), "gcs", now_s)
            out = _types(gcs)
        return [m for m in out if m.get_type() == "MISSION_ACK"][-1]

    # One relative, one AMSL (converted with the home altitude on arrival).
    ack = upload([_point(0.0, 50.0), _point(40.0, 0.0, HOME.alt_m + 12.0, frame=5)])
    assert ack.type == ml.MAV_MISSION_ACCEPTED and ack.mission_type == RALLY
    points = store.rally.get()
    assert len(points) == 2 and points[1][2] == pytest.approx(12.0)
    assert v.flight.rally_enu_m[0] == pytest.approx((0.0, 50.0), abs=0.02)
    assert v.flight.rally_enu_m[1] == pytest.approx((40.0, 0.0), abs=0.02)
    # Kept: a new store of the same state dir has them; the mission and fence untouched.
    again = MissionStore(tmp_path / "mission.json")
    assert again.rally.get() == points and again.get() == () and again.fence.get().empty
    # Download.
    svc.handle(_from(gcs, ml.mission_request_list(1, 1, RALLY)), "gcs", 1.0)
    (count,) = _types(gcs)
    assert (count.count, count.mission_type) == (2, RALLY)
    svc.handle(_from(gcs, ml.mission_request_int(1, 1, 1, RALLY)), "gcs", 1.0)
    (item,) = _types(gcs)
    assert (item.command, item.mission_type, item.frame) == (5100, RALLY, 3)
    assert item.z == pytest.approx(12.0)
    # Clear of type RALLY, then of type ALL.
    svc.handle(_from(gcs, ml.mission_clear_all(1, 1, RALLY)), "gcs", 2.0)
    assert [m.type for m in _types(gcs) if m.get_type() == "MISSION_ACK"] == \
        [ml.MAV_MISSION_ACCEPTED]
    assert store.rally.get() == () and v.flight.rally_enu_m == ()
    assert upload([_point(0.0, 50.0)], 3.0).type == ml.MAV_MISSION_ACCEPTED
    svc.handle(_from(gcs, ml.mission_clear_all(1, 1, ml.MAV_MISSION_TYPE_ALL)), "gcs", 4.0)
    _types(gcs)
    assert store.rally.get() == () and MissionStore(tmp_path / "mission.json").rally.get() == ()


@pytest.mark.parametrize(("item", "result", "words"), [
    ((6, 5100, (0.0,) * 4, 0, 0, 10.0), ml.MAV_MISSION_INVALID_PARAM5_X, "x 0, y 0"),
    ((6, 5100, (0.0,) * 4, 950000000, 85455940, 10.0), ml.MAV_MISSION_INVALID_PARAM5_X,
     "latitude 95.0"),
    ((6, 5100, (0.0,) * 4, 473977420, 1850000000, 10.0), ml.MAV_MISSION_INVALID_PARAM6_Y,
     "longitude 185.0"),
    ((6, 16, (0.0,) * 4, 473977420, 85455940, 10.0), ml.MAV_MISSION_UNSUPPORTED,
     "command 16 is not a rally point"),
    ((2, 5100, (0.0,) * 4, 473977420, 85455940, 10.0), ml.MAV_MISSION_UNSUPPORTED_FRAME,
     "frame 2"),
])
def test_refused_rally_item_names_the_value_and_changes_nothing(item, result, words) -> None:
    svc, gcs, store = _direct()
    good = (6, 5100, (0.0,) * 4, 473980000, 85455940, 10.0)
    assert _upload_raw(svc, gcs, [good], RALLY)[0].type == ml.MAV_MISSION_ACCEPTED
    before = store.rally.get()
    ack, texts = _upload_raw(svc, gcs, [item], RALLY, now_s=1.0)
    assert ack.type == result and ack.mission_type == RALLY
    assert words in texts[0] and "latitude nan" not in texts[0], texts
    assert store.rally.get() == before


def _fly_at(v, e_m, n_m, t_us, now_s):
    x = np.zeros(12)
    x[3], x[4], x[5] = e_m, n_m, 5.0
    for m in state_messages(x, t_us, LocalTangentPlane(v.home)):
        if v.on_plant(m, now_s):
            v.control_tick(now_s)


@pytest.mark.parametrize(("where", "expect"), [
    ((10.0, 45.0), (0.0, 50.0)),  # nearer the first rally point than home
    ((35.0, 5.0), (40.0, 0.0)),  # nearer the second
    ((2.0, 3.0), (0.0, 0.0)),  # nearer home
])
def test_rtl_returns_to_the_nearest_of_home_and_the_rally_points(where, expect) -> None:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), HOME, 1, fc)
    svc = v.services
    ack, _ = _upload_raw(svc, gcs, [_point(0.0, 50.0), _point(40.0, 0.0)], RALLY)
    assert ack.type == ml.MAV_MISSION_ACCEPTED
    _fly_at(v, *where, 2000, 100.0)
    assert v.flight.arm(True) is None
    assert v.flight.rtl() is None and v.flight.mode == RTL
    table = v.flight.table
    ref = np.zeros(12)
    reference_at(table, float(table[-1, 2]) + 1.0, ref)  # the end of the plan: landed there
    assert ref[:2] == pytest.approx(expect, abs=0.05) and ref[2] == pytest.approx(0.0)
    # A mission's RTL item returns to the same place.
    _, _ = _upload_raw(svc, gcs, [(2, 20, (0.0,) * 4, 0, 0, 0.0)], now_s=1.0)
    assert v.flight.start_mission(v.store.get()) is None
    reference_at(v.flight.table, float(v.flight.table[-1, 2]) + 1.0, ref)
    assert ref[:2] == pytest.approx(expect, abs=0.05) and not math.isnan(ref[0])


def test_quad_gcs_rally_upload_download_clear(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from missions import read_mission_file, read_plan_file, write_plan
    from tests.protocol.test_gcs_cli import Gcs, Sim
    mission, _ = read_mission_file(Path(__file__).parents[2] / "missions" / "circle_rtl.plan")
    plan = tmp_path / "with_rally.plan"
    rally = ((47.3979, 8.5457, 10.0), (47.3975, 8.5452, 12.5))
    write_plan(plan, mission, (47.397742, 8.545594, 488.0), rally=rally)
    with Sim() as sim:
        gcs = Gcs(sim)
        assert gcs("mission", "upload", plan) == 0
        assert "also holds 2 rally points, not sent" in capsys.readouterr().out
        assert sim.store.rally.get() == ()
        assert gcs("rally", "upload", plan) == 0
        assert _close(sim.store.rally.get(), rally)
        assert len(sim.store.get()) == len(mission)  # the mission stays as it was
        out = tmp_path / "down.plan"
        assert gcs("rally", "download", out) == 0
        assert _close(read_plan_file(out, require_mission=False).rally, rally)
        assert gcs("rally", "clear") == 0 and sim.store.rally.get() == ()
        assert gcs("rally", "upload", ROOT_PLAN) == 2  # no rally points: nothing sent
        assert "rallyPoints has no points" in capsys.readouterr().err


ROOT_PLAN = Path(__file__).parents[2] / "missions" / "circle_land.plan"


def _close(a, b) -> bool:  # type: ignore[no-untyped-def]
    """Rally points equal up to the wire's 1e-7 deg and float32 altitude."""
    return len(a) == len(b) and all(
        p == pytest.approx(q, abs=2e-7) for p, q in zip(a, b, strict=True))
