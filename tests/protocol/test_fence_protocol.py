"""The geofence over the mission protocol (mission_type FENCE): MavClient and quad-gcs against
FcMavlinkServices over MemoryLinks; refusals leave the stored fence unchanged; the fence and
the mission are independent; the fence file survives a restart and a bad one is set aside."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from common import mavlink as ml
from common.errors import MissionRefused
from fc.vehicle.services.mission import FenceStore, MissionStore
from missions import fence_to_items, read_plan_fence, read_plan_file
from missions.model import Fence, FenceCircle, FencePolygon, MissionItem
from tests.protocol.test_fc_params import Vehicle
from tests.protocol.test_gcs_cli import Gcs, Sim
from tests.protocol.test_mission_protocol import MISSION, _same

LAT, LON = 47.397742, 8.545594
D = 4e-5  # about 4.4 m north, 3 m east
FENCE = Fence(
    (FencePolygon(True, ((LAT - D, LON - D), (LAT - D, LON + D), (LAT + D, LON + D),
                         (LAT + D, LON - D))),
     FencePolygon(False, ((LAT + D / 2, LON), (LAT + D / 2, LON + D / 4),
                          (LAT + 3 * D / 4, LON)))),
    (FenceCircle(False, (LAT - D / 2, LON - D / 2), 1.5),),
    (LAT, LON, 10.0))
ROOT = Path(__file__).resolve().parents[2]
FENCE_TYPE = ml.MAV_MISSION_TYPE_FENCE


def same_fence(a: Fence, b: Fence) -> bool:
    """Equal up to the 1e-7 deg of MISSION_ITEM_INT and the float32 of param1/z."""
    fa, fb = fence_to_items(a), fence_to_items(b)
    return len(fa) == len(fb) and all(
        x.command == y.command and x.param1 == pytest.approx(y.param1, rel=1e-6)
        and x.lat_deg == pytest.approx(y.lat_deg, abs=1.5e-7)
        and x.lon_deg == pytest.approx(y.lon_deg, abs=1.5e-7)
        and (x.command != 5000 or x.alt_m == pytest.approx(y.alt_m, abs=1e-3))
        for x, y in zip(fa, fb, strict=True))


def test_fence_upload_download_clear_and_independence_from_the_mission(tmp_path: Path) -> None:
    store = MissionStore(tmp_path / "mission.json")
    with Vehicle(store=store) as v:
        c = v.client()
        c.mission_upload(MISSION)
        c.fence_upload(FENCE)
        assert same_fence(store.fence.get(), FENCE) and _same(store.get(), MISSION)
        assert same_fence(FenceStore(tmp_path / "fence.json").get(), FENCE)  # persisted
        assert same_fence(c.fence_download(), FENCE)
        assert _same(c.mission_download(), MISSION)
        # Uploading or clearing the mission leaves the fence alone, and the other way round.
        c.mission_upload(MISSION[:2])
        c.mission_clear()
        assert store.get() == () and same_fence(store.fence.get(), FENCE)
        c.mission_upload(MISSION)
        c.fence_clear()
        assert store.fence.get().empty and _same(store.get(), MISSION)
        assert c.fence_download().empty and FenceStore(tmp_path / "fence.json").get().empty
        assert any("Geofence: cleared" in t for t in c.statustexts)


def _fence_items_upload(c, items):  # type: ignore[no-untyped-def]
    c.mission_upload(tuple(items), timeout_s=1.0, retries=1, mission_type=FENCE_TYPE)


def _poly(n: int, count: float | None = None, cmd: int = 5001) -> list[MissionItem]:
    pts = [(LAT + D * math.cos(2 * math.pi * k / n), LON + D * math.sin(2 * math.pi * k / n))
           for k in range(n)]
    return [MissionItem(cmd, 0, float(n if count is None else count), 0, 0, 0, lat, lon, 0.0)
            for lat, lon in pts]


BAD_UPLOADS = {
    "not a fence command": ([MissionItem(16, 3, 0, 0, 0, 0, LAT, LON, 2.0)],
                            ml.MAV_MISSION_UNSUPPORTED),
    "frame MISSION": ([dataclasses.replace(i, frame=2) for i in _poly(3)],
                      ml.MAV_MISSION_UNSUPPORTED_FRAME),
    "two vertices": (_poly(2), ml.MAV_MISSION_INVALID_PARAM1),
    "counts 3 but 4 items": (_poly(4, count=3)[:3] + _poly(4)[3:], ml.MAV_MISSION_INVALID_PARAM1),
    "counts 4 but only 3 items": (_poly(4)[:3], ml.MAV_MISSION_INVALID_PARAM1),
    "vertex count 3.5": (_poly(3, count=3.5), ml.MAV_MISSION_INVALID_PARAM1),
    "latitude 91": ([dataclasses.replace(i, lat_deg=91.0) if k == 1 else i
                     for k, i in enumerate(_poly(3))], ml.MAV_MISSION_INVALID_PARAM5_X),
    "longitude 181": ([dataclasses.replace(i, lon_deg=181.0) if k == 2 else i
                       for k, i in enumerate(_poly(3))], ml.MAV_MISSION_INVALID_PARAM6_Y),
    "no position": ([MissionItem(5003, 0, 5.0, 0, 0, 0, math.nan, math.nan, 0.0)],
                    ml.MAV_MISSION_INVALID_PARAM5_X),
    "radius nan": ([MissionItem(5003, 0, math.nan, 0, 0, 0, LAT, LON, 0.0)],
                   ml.MAV_MISSION_INVALID_PARAM1),
    "radius -5": ([MissionItem(5004, 5, -5.0, 0, 0, 0, LAT, LON, 0.0)],
                  ml.MAV_MISSION_INVALID_PARAM1),
    "bow tie": ([dataclasses.replace(_poly(4)[k], lat_deg=lat, lon_deg=lon)
                 for k, (lat, lon) in enumerate([(LAT, LON), (LAT + D, LON + D),
                                                 (LAT, LON + D), (LAT + D, LON)])],
                ml.MAV_MISSION_INVALID),
    "two return points": ([MissionItem(5000, 3, 0, 0, 0, 0, LAT, LON, 5.0)] * 2,
                          ml.MAV_MISSION_INVALID),
}


@pytest.mark.parametrize("name", sorted(BAD_UPLOADS))
def test_refused_fence_upload_leaves_the_fence_unchanged(name: str) -> None:
    items, result = BAD_UPLOADS[name]
    with Vehicle() as v:
        c = v.client()
        c.fence_upload(FENCE)
        version = v.store.fence.version
        with pytest.raises(MissionRefused) as err:
            _fence_items_upload(c, items)
        assert err.value.result == result, (name, err.value)
        assert "fence" in str(err.value)  # the vehicle's STATUSTEXT says what was wrong
        assert v.store.fence.version == version and same_fence(v.store.fence.get(), FENCE)
        assert v.store.get() == ()  # and the mission was never touched


def test_zero_radius_circle_is_stored_as_no_circle_and_said() -> None:
    """MAVSDK's geofence example sends its polygon with Circle(Point(0, 0), 0): "no circle"
    (PX4 takes it). As MAVSDK puts them on the wire (frame GLOBAL_INT, the circle's x = y =
    0): the polygon is kept, the circle is not, and a STATUSTEXT says so."""
    none = MissionItem(5003, 5, 0.0, 0, 0, 0, 0.0, 0.0, 0.0)  # centre 0, 0: no position
    with Vehicle() as v:
        c = v.client()
        _fence_items_upload(c, [dataclasses.replace(i, frame=5) for i in _poly(4)] + [none])
        kept = v.store.fence.get()
        assert len(kept.polygons) == 1 and kept.circles == ()
        downloaded = c.fence_download()
        assert len(downloaded.polygons) == 1 and downloaded.circles == ()
        assert len(v.store.fence.items()) == 4  # what a download sends: the polygon only
        assert any("circle(s) of radius 0: no circle" in t for t in c.statustexts), \
            c.statustexts


def _direct():  # type: ignore[no-untyped-def]
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.services import FcMavlinkServices

    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    store = MissionStore(None)
    return FcMavlinkServices(fc, ParamRegistry(None), store, item_timeout_s=1.0), gcs, store


def _recv(gcs):  # type: ignore[no-untyped-def]
    return [m for m, _ in gcs.recv(0.05)]


def test_fence_wire_details_nan_float_items_wrong_type_rally_partial() -> None:
    from tests.protocol.test_mission_protocol import _from

    svc, gcs, store = _direct()
    store.fence.set(FENCE)
    svc.handle(_from(gcs, ml.mission_count(1, 1, 3, FENCE_TYPE)), "gcs", 0.0)
    (req,) = _recv(gcs)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.mission_type == FENCE_TYPE
    # A float MISSION_ITEM can carry a NaN latitude: refused, nothing stored.
    item = ml.message("MISSION_ITEM", target_system=1, target_component=1, seq=0, frame=0,
                      command=5001, current=0, autocontinue=1, param1=3.0, param2=0.0,
                      param3=0.0, param4=0.0, x=math.nan, y=LON, z=0.0,
                      mission_type=FENCE_TYPE)
    svc.handle(_from(gcs, item), "gcs", 0.1)
    acks = [m for m in _recv(gcs) if m.get_type() == "MISSION_ACK"]
    assert acks[0].type == ml.MAV_MISSION_INVALID_PARAM5_X and acks[0].mission_type == FENCE_TYPE
    # An item of another mission type in the middle of a fence upload: refused.
    svc.handle(_from(gcs, ml.mission_count(1, 1, 3, FENCE_TYPE)), "gcs", 1.0)
    _recv(gcs)
    from fc.vehicle.services.mission import item_to_wire

    svc.handle(_from(gcs, item_to_wire(_poly(3)[0], 0, 1, 1)), "gcs", 1.1)  # type MISSION
    acks = [m for m in _recv(gcs) if m.get_type() == "MISSION_ACK"]
    assert acks[0].type == ml.MAV_MISSION_UNSUPPORTED and same_fence(store.fence.get(), FENCE)
    # Requests out of range; partial writes of the fence are not offered; a rally upload
    # is a transfer of its own.
    svc.handle(_from(gcs, ml.mission_request_int(1, 1, 99, FENCE_TYPE)), "gcs", 2.0)
    (ack,) = _recv(gcs)
    assert ack.type == ml.MAV_MISSION_INVALID_SEQUENCE and ack.mission_type == FENCE_TYPE
    svc.handle(_from(gcs, ml.mission_write_partial_list(1, 1, 0, 1, FENCE_TYPE)), "gcs", 2.0)
    assert _recv(gcs)[0].type == ml.MAV_MISSION_UNSUPPORTED
    # Rally points are their own type (test_rally.py): a rally upload starts a rally
    # transfer, and leaves the fence alone.
    svc.handle(_from(gcs, ml.mission_count(1, 1, 1, ml.MAV_MISSION_TYPE_RALLY)), "gcs", 3.0)
    (req,) = _recv(gcs)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.mission_type == 2
    svc.handle(_from(gcs, ml.mission_ack(1, 1, ml.MAV_MISSION_OPERATION_CANCELLED, 2)), "gcs",
               3.0)
    _recv(gcs)
    svc.handle(_from(gcs, ml.mission_request_list(1, 1, FENCE_TYPE)), "gcs", 3.0)
    (cnt,) = _recv(gcs)
    assert cnt.count == len(fence_to_items(FENCE)) and cnt.mission_type == FENCE_TYPE
    assert same_fence(store.fence.get(), FENCE) and store.get() == ()


def test_fence_file_survives_a_restart_and_a_bad_one_is_set_aside(tmp_path: Path) -> None:
    path = tmp_path / "fence.json"
    FenceStore(path).set(FENCE)
    assert same_fence(FenceStore(path).get(), FENCE)  # what a restarted FC reads
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left no temp file
    path.write_text("{not json")
    fresh = FenceStore(path)
    assert fresh.get().empty and "unreadable" in fresh.warnings[0]
    assert (tmp_path / "fence.json.bad").exists() and not path.exists()
    doc = {"version": 1, "items": [dataclasses.asdict(i) for i in _poly(2)]}
    path.write_text(json.dumps(doc))
    fresh = FenceStore(path)
    assert fresh.get().empty and "invalid" in fresh.warnings[0] and not path.exists()


# --- quad-gcs fence ---------------------------------------------------------------------------

def test_quad_gcs_fence_upload_download_clear(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    example = ROOT / "missions" / "fence_example.plan"
    with Sim() as sim:
        gcs = Gcs(sim)
        assert gcs("fence", "upload", example) == 0
        fence, _ = read_plan_fence(example)
        assert same_fence(sim.store.fence.get(), fence) and sim.store.get() == ()
        assert "1 polygons and 1 circles" in capsys.readouterr().out
        out = tmp_path / "down.plan"
        assert gcs("fence", "download", out) == 0
        back = read_plan_file(out, require_mission=False)
        assert same_fence(back.fence, fence) and back.mission == ()
        assert back.home == pytest.approx((47.397742, 8.545594, 488.0), abs=1e-6)
        assert gcs("mission", "upload", example) == 0  # the same file's mission part
        assert "also holds a geofence" in capsys.readouterr().out
        assert gcs("fence", "clear") == 0 and sim.store.fence.get().empty
        assert len(sim.store.get()) > 0  # the mission stays
        assert gcs("fence", "download", tmp_path / "none.plan") == 0
        assert not (tmp_path / "none.plan").exists()
        assert "holds no fence" in capsys.readouterr().out


def test_quad_gcs_fence_bad_input_sends_nothing(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    with Sim() as sim:
        gcs = Gcs(sim)
        broken = ROOT / "tests" / "data" / "broken" / "geofence.plan"
        assert gcs("fence", "upload", broken) == 2
        assert "geoFence.polygons[0].polygon" in capsys.readouterr().err
        assert gcs("fence", "upload", ROOT / "missions" / "circle_land.plan") == 2
        assert "no polygons or circles" in capsys.readouterr().err
        assert gcs("fence", "upload", ROOT / "missions" / "circle_land.waypoints") == 2
        assert gcs("fence", "download", tmp_path / "x.waypoints") == 2
        assert gcs.opened == 0 and sim.store.fence.get().empty


def test_quad_gcs_fence_refused_by_the_vehicle_exits_1(capsys) -> None:  # type: ignore[no-untyped-def]
    with Sim() as sim:
        sim.svc.mission.max_items = 3  # the example fence is 6 items
        assert Gcs(sim)("fence", "upload", ROOT / "missions" / "fence_example.plan") == 1
        assert sim.store.fence.get().empty
    err = capsys.readouterr().err
    assert "fence refused" in err and "MAV_MISSION_NO_SPACE" in err


@pytest.mark.parametrize(("x", "y", "words"), [
    (0x7FFFFFFF, 85455940, "no position (sent x 2147483647"),  # INT32_MAX: unused
    (473977420, 0x7FFFFFFF, "x 473977420, y 2147483647"),
    (0, 0, "no position (sent x 0, y 0)"),
    (950000000, 85455940, "latitude 95.0"),
])
def test_a_refused_fence_item_names_the_value_sent(x: int, y: int, words: str) -> None:
    """Never "latitude nan" for a value that was a number on the wire (issue 16)."""
    from tests.protocol.test_mission_protocol import _upload_raw

    svc, gcs, store = _direct()
    ack, texts = _upload_raw(svc, gcs, [(0, 5003, (5.0, 0.0, 0.0, 0.0), x, y, 0.0)], FENCE_TYPE)
    assert ack.type in (ml.MAV_MISSION_INVALID_PARAM5_X, ml.MAV_MISSION_INVALID_PARAM6_Y)
    assert words in texts[0] and "nan" not in texts[0], texts
    assert store.fence.get().empty
