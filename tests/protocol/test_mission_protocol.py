"""Mission protocol: MavClient against FcMavlinkServices over MemoryLinks, and hostile input."""

import math

import pytest

from common import mavlink as ml
from common.errors import MissionRefused
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.services.mission import MAX_UPLOADS
from missions.model import MissionItem
from tests.protocol.test_fc_params import Vehicle

LAT, LON = 47.397742, 8.545594
MISSION = (
    MissionItem(22, alt_m=2.0),
    MissionItem(16, lat_deg=LAT + 1e-5, lon_deg=LON, alt_m=2.0),
    MissionItem(18, param1=1.0, param3=1.0, lat_deg=LAT, lon_deg=LON, alt_m=2.0),
    MissionItem(115, frame=2, param1=5.0, param2=0.0, param3=0.0, param4=0.0),
    MissionItem(21, alt_m=0.0),
)


def _same(a, b):
    def eq(x, y):
        return (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, abs=2e-7)
    return all(a.command == b.command and a.frame == b.frame and a.autocontinue == b.autocontinue
               and all(eq(getattr(a, f), getattr(b, f)) for f in
                       ("param1", "param2", "param3", "param4", "lat_deg", "lon_deg", "alt_m"))
               for a, b in zip(a, b, strict=True))


def test_upload_download_clear_round_trip(tmp_path):
    store = MissionStore(tmp_path / "mission.json")
    with Vehicle(store=store) as v:
        c = v.client()
        c.mission_upload(MISSION)
        assert _same(store.get(), MISSION)
        assert _same(MissionStore(tmp_path / "mission.json").get(), MISSION)  # persisted
        assert _same(c.mission_download(), MISSION)
        c.mission_clear()
        assert store.get() == () and c.mission_download() == ()


def test_lost_request_is_retried():
    with Vehicle(item_timeout_s=0.1) as v:
        dropped = []

        def lose_first_request_of_item_1(msg):
            if msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 1 and not dropped:
                dropped.append(msg)
                return False
            return True
        v.link.send_filter = lose_first_request_of_item_1
        c = v.client()
        c.mission_upload(MISSION, timeout_s=1.0)
        assert dropped and v.svc.mission.counters["retries"] >= 1
        assert _same(v.store.get(), MISSION)


def test_two_clients_upload_at_once_the_last_to_end_holds():
    with Vehicle(item_timeout_s=1.0) as v:
        first, second = v.client(255, 190), v.client(254, 190)
        # The first client drives its upload by hand, so it can pause mid-transfer.
        first.link.send(ml.mission_count(1, 1, len(MISSION)))
        for seq in range(len(MISSION)):
            req = first.wait_for(lambda m: m.get_type() == "MISSION_REQUEST_INT", 1.0, "req")
            assert req.seq == seq
            if seq == 1:  # mid-transfer: a second client's whole upload goes through
                second.mission_upload(MISSION[:1], timeout_s=0.5)
                assert _same(v.store.get(), MISSION[:1])
            first.link.send(_wire(MISSION[seq], seq))
        ack = first.wait_for(lambda m: m.get_type() == "MISSION_ACK", 1.0, "ack")
        assert ack.type == ml.MAV_MISSION_ACCEPTED and _same(v.store.get(), MISSION)
        assert v.svc.mission.counters["accepted"] == 2


def test_a_silent_stranger_blocks_no_upload():
    """A lone MISSION_COUNT from each of many strangers (the fuzzer's): the ground station's
    upload is answered at once, and at most MAX_UPLOADS transfers are held."""
    svc, gcs, store = _direct()
    for sysid in range(2, 2 + 3 * MAX_UPLOADS):
        stranger = ml.MemoryLink.pair(1, 1, sysid, 190)[1]
        svc.handle(_from(stranger, ml.mission_count(1, 1, 5)), f"s{sysid}", 0.01 * sysid)
    assert len(svc.mission.uploads) == MAX_UPLOADS
    assert svc.mission.counters["replaced"] == 2 * MAX_UPLOADS
    _types(gcs)
    svc.handle(_from(gcs, ml.mission_count(1, 1, 1)), "gcs", 1.0)
    (req,) = _types(gcs)
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    svc.handle(_from(gcs, _wire(MISSION[0], 0)), "gcs", 1.01)
    (ack,) = [m for m in _types(gcs) if m.get_type() == "MISSION_ACK"]
    assert ack.type == ml.MAV_MISSION_ACCEPTED and _same(store.get(), MISSION[:1])


def test_partial_upload_refused_when_the_mission_changed_under_it():
    svc, gcs, store = _direct()
    store.set(MISSION)
    other = ml.MemoryLink.pair(1, 1, 254, 190)[1]
    svc.handle(_from(gcs, ml.mission_write_partial_list(1, 1, 1, 1)), "gcs", 0.0)
    svc.handle(_from(other, ml.mission_count(1, 1, 1)), "other", 0.1)
    svc.handle(_from(other, _wire(MISSION[0], 0)), "other", 0.2)
    assert _same(store.get(), MISSION[:1])
    _types(gcs)
    svc.handle(_from(gcs, _wire(MISSION[2], 1)), "gcs", 0.3)
    acks = [m for m in _types(gcs) if m.get_type() == "MISSION_ACK"]
    assert acks[-1].type == ml.MAV_MISSION_INVALID_SEQUENCE
    assert _same(store.get(), MISSION[:1])


def test_failed_uploads_leave_mission_unchanged():
    with Vehicle() as v:
        c = v.client()
        c.mission_upload(MISSION)
        bad_cmd = MISSION[:2] + (MissionItem(200, frame=2),)
        bad_frame = (MissionItem(16, frame=1, lat_deg=LAT, lon_deg=LON, alt_m=2.0),)
        bad_value = (MissionItem(16, lat_deg=LAT, lon_deg=LON, alt_m=math.inf),)
        for mission, result in ((bad_cmd, ml.MAV_MISSION_UNSUPPORTED),
                                (bad_frame, ml.MAV_MISSION_UNSUPPORTED_FRAME),
                                (bad_value, ml.MAV_MISSION_INVALID)):
            with pytest.raises(MissionRefused) as err:
                c.mission_upload(mission)
            assert err.value.result == result
            assert _same(v.store.get(), MISSION)
        with pytest.raises(MissionRefused) as err:
            c.mission_upload((MissionItem(22, alt_m=2.0),) * 1001)
        assert err.value.result == ml.MAV_MISSION_NO_SPACE and _same(v.store.get(), MISSION)


def _direct():
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    store = MissionStore(None)
    return FcMavlinkServices(fc, ParamRegistry(None), store, item_timeout_s=1.0,
                             max_retries=2), gcs, store


def _types(gcs):
    return [m for m, _ in gcs.recv(0.05)]


def test_partial_upload_cancel_timeout_and_sequence_errors():
    svc, gcs, store = _direct()
    store.set(MISSION)
    addr = "gcs"
    svc.handle(_from(gcs, ml.mission_count(1, 1, 3)), addr, 0.0)
    assert [m.get_type() for m in _types(gcs)] == ["MISSION_REQUEST_INT"]
    # Out-of-range / future seq: INVALID_SEQUENCE, nothing stored.
    item = _wire(MISSION[1], 2)
    svc.handle(_from(gcs, item), addr, 0.1)
    acks = [m for m in _types(gcs) if m.get_type() == "MISSION_ACK"]
    assert acks[0].type == ml.MAV_MISSION_INVALID_SEQUENCE and _same(store.get(), MISSION)
    # Client cancels mid-transfer.
    svc.handle(_from(gcs, ml.mission_count(1, 1, 3)), addr, 1.0)
    svc.handle(_from(gcs, _wire(MISSION[0], 0)), addr, 1.1)
    svc.handle(_from(gcs, ml.mission_ack(1, 1, ml.MAV_MISSION_OPERATION_CANCELLED)), addr, 1.2)
    assert not svc.mission.uploads and _same(store.get(), MISSION)
    # A silent client: retried, then given up.
    _types(gcs)
    svc.handle(_from(gcs, ml.mission_count(1, 1, 2)), addr, 10.0)
    for t in (11.1, 12.2, 13.3):
        svc.tick(t)
    out = _types(gcs)
    assert sum(m.get_type() == "MISSION_REQUEST_INT" for m in out) == 3
    assert out[-2].get_type() == "MISSION_ACK" or out[-1].get_type() == "STATUSTEXT"
    assert not svc.mission.uploads and _same(store.get(), MISSION)
    # An upload of type ALL is no transfer: unsupported. No rally points yet: a rally
    # download is empty (the fence: test_fence_protocol.py; rally: test_rally.py).
    svc.handle(_from(gcs, ml.mission_count(1, 1, 2, ml.MAV_MISSION_TYPE_ALL)), addr, 20.0)
    (ack,) = _types(gcs)
    assert ack.type == ml.MAV_MISSION_UNSUPPORTED and ack.mission_type == ml.MAV_MISSION_TYPE_ALL
    svc.handle(_from(gcs, ml.mission_request_list(1, 1, ml.MAV_MISSION_TYPE_RALLY)), addr, 20.0)
    assert _types(gcs)[0].count == 0


def test_set_current_and_hooks():
    svc, gcs, store = _direct()
    store.set(MISSION)
    svc.handle(_from(gcs, ml.mission_set_current(1, 1, 2)), "gcs", 0.0)
    (m,) = _types(gcs)
    assert m.get_type() == "MISSION_CURRENT" and m.seq == 2 and m.total == len(MISSION)
    svc.handle(_from(gcs, ml.mission_set_current(1, 1, 99)), "gcs", 0.0)
    assert _types(gcs)[0].get_type() == "STATUSTEXT" and svc.mission.current_seq == 2
    svc.mission.send_item_reached(1)
    assert _types(gcs)[0].seq == 1


def test_hostile_messages_never_raise():
    svc, gcs, store = _direct()
    store.set(MISSION)
    hostile = [
        ml.mission_count(1, 1, 2**16 - 1), ml.mission_count(9, 0, 0),
        ml.mission_item_int(1, 1, 65535, 3, 16, (math.nan,) * 4, -(2**31), 2**31 - 1, math.nan),
        ml.mission_request_int(1, 1, 65535), ml.mission_request(1, 1, 9),
        ml.mission_set_current(1, 1, 65535), ml.mission_ack(1, 1, 255),
        ml.mission_clear_all(1, 1, 254), ml.mission_request_list(1, 1, 255),
        ml.param_set(1, 1, "", math.nan), ml.param_set(1, 1, "A" * 16, 1.0),
        ml.message("PARAM_SET", target_system=1, param_id=b"\xff\xfe", param_value=math.inf,
                   param_type=9),
        ml.param_request_read(1, 1, "SMC_K_X", 32767), ml.param_request_read(1, 1, "", -1),
        ml.command_long(1, 1, 65535, (math.nan,) * 7, 255),
        ml.command_int(1, 1, 0, 255, (math.inf,) * 4, -(2**31), 2**31 - 1, math.nan),
        ml.gcs_heartbeat(),
    ]
    svc.handle(_from(gcs, ml.mission_count(1, 1, 2)), "gcs", 0.0)
    for msg in hostile:
        m = _from(gcs, msg)
        svc.handle(m, "gcs", 0.0)
        svc.handle(m, None, math.nan)
        svc.tick(math.inf)
    assert svc.errors == 0 and _same(store.get(), MISSION)


def _wire(item, seq):
    from fc.vehicle.services import item_to_wire
    return item_to_wire(item, seq, 1, 1)


def _from(link, msg):
    """Pack ``msg`` as ``link`` would and parse it back (a received message object)."""
    peer = ml.MemoryLink(1, 1)
    link.connect(peer)
    link.send_to(msg, peer.name)
    link.peers.remove(peer)
    ((m, _),) = peer.recv(0.1)
    return m


def test_clear_all_of_type_all_clears_mission_and_fence():
    """MAV_MISSION_TYPE_ALL (255) clears every type the FC keeps, with one ACK of type ALL;
    an unknown type (254) clears nothing (test_hostile_messages_never_raise)."""
    from missions.model import Fence, FenceCircle
    svc, gcs, store = _direct()
    store.set(MISSION)
    fences = svc.mission.fences
    fences.set(Fence(circles=(FenceCircle(True, (47.3977, 8.5456), 50.0),)))
    assert fences.get() != Fence()
    svc.handle(_from(gcs, ml.mission_clear_all(1, 1, ml.MAV_MISSION_TYPE_ALL)), "gcs", 0.0)
    acks = [m for m in _types(gcs) if m.get_type() == "MISSION_ACK"]
    assert [(a.type, a.mission_type) for a in acks] == \
        [(ml.MAV_MISSION_ACCEPTED, ml.MAV_MISSION_TYPE_ALL)]
    assert store.get() == () and fences.get() == Fence()


# --- the frames MAVSDK and QGC write (issue 16) ------------------------------------------

def _upload_raw(svc, gcs, items, mission_type=0, now_s=0.0):
    """Upload MISSION_ITEM_INT ``items`` (frame, command, params, x, y, z) as a client
    would: COUNT, then each item when asked. Returns the final MISSION_ACK and the texts."""
    svc.handle(_from(gcs, ml.mission_count(1, 1, len(items), mission_type)), "gcs", now_s)
    out = _types(gcs)
    for seq, (frame, command, params, x, y, z) in enumerate(items):
        if not out or out[-1].get_type() != "MISSION_REQUEST_INT":
            break
        assert out[-1].seq == seq
        svc.handle(_from(gcs, ml.mission_item_int(1, 1, seq, frame, command, params, x, y, z,
                                                  mission_type=mission_type)), "gcs", now_s)
        out = _types(gcs)
    acks = [m for m in out if m.get_type() == "MISSION_ACK"]
    # A long text arrives as several STATUSTEXT chunks: joined, it is one line.
    return acks[-1], ["".join(str(m.text) for m in out if m.get_type() == "STATUSTEXT")]


NAN = math.nan
X, Y = int(LAT * 1e7), int(LON * 1e7)
# What MAVSDK's mission.upload_mission sends for two waypoints with a speed and
# return-to-launch after the mission: NAV items in GLOBAL_RELATIVE_ALT_INT (6), the speed and
# the RTL in MISSION (2) with x = y = 0.
MAVSDK_MISSION = [
    (6, 16, (0.0, 0.5, 0.0, NAN), X + 200, Y, 3.0),
    (2, 178, (1.0, 2.0, -1.0, 0.0), 0, 0, NAN),
    (6, 16, (0.0, 0.5, 0.0, NAN), X + 200, Y + 200, 3.0),
    (2, 20, (0.0, 0.0, 0.0, 0.0), 0, 0, 0.0),
]


def test_rtl_and_do_items_in_frame_mission_upload_as_mavsdk_sends_them():
    svc, gcs, store = _direct()
    ack, texts = _upload_raw(svc, gcs, MAVSDK_MISSION)
    assert ack.type == ml.MAV_MISSION_ACCEPTED, texts
    rtl = store.get()[-1]
    assert (rtl.command, rtl.frame) == (20, 2) and math.isnan(rtl.lat_deg)
    assert [i.frame for i in store.get()] == [3, 2, 3, 2]
    # A QGC-style land "here" (frame MISSION, 0, 0) and CONDITION_YAW in frame 3 (QGC's
    # older files): taken, the yaw stored in MISSION.
    ack, texts = _upload_raw(svc, gcs, [(3, 22, (0.0, 0.0, 0.0, NAN), 0, 0, 3.0),
                                        (3, 115, (90.0, 0.0, 0.0, 0.0), 0, 0, 0.0),
                                        (2, 21, (0.0, 0.0, 0.0, NAN), 0, 0, 0.0)], now_s=1.0)
    assert ack.type == ml.MAV_MISSION_ACCEPTED, texts
    assert [(i.command, i.frame) for i in store.get()] == [(22, 3), (115, 2), (21, 2)]
    # Download gives the frames back as stored (RTL and LAND in MISSION, as QGC reads them).
    svc.handle(_from(gcs, ml.mission_request_int(1, 1, 2)), "gcs", 2.0)
    (item,) = _types(gcs)
    assert (item.command, item.frame, item.x, item.y) == (21, 2, 0, 0)


def test_refusals_name_what_was_sent_and_change_nothing():
    svc, gcs, store = _direct()
    assert _upload_raw(svc, gcs, MAVSDK_MISSION)[0].type == ml.MAV_MISSION_ACCEPTED
    before = store.get()
    # A waypoint with x = y = 0 has no position: said so with the values received.
    ack, texts = _upload_raw(svc, gcs, [(6, 16, (0.0, 0.5, 0.0, NAN), 0, 0, 3.0)], now_s=1.0)
    assert ack.type == ml.MAV_MISSION_INVALID
    assert any("x 0, y 0" in t and "NAV_WAYPOINT" in t for t in texts), texts
    # A waypoint in MISSION (no position) and a take-off there (no altitude): unsupported frame.
    for item in [(2, 16, (0.0, 0.5, 0.0, NAN), X, Y, 3.0), (2, 22, (0.0,) * 4, 0, 0, 3.0)]:
        ack, texts = _upload_raw(svc, gcs, [item], now_s=2.0)
        assert ack.type == ml.MAV_MISSION_INVALID and any("frame 2" in t for t in texts), texts
    # A latitude out of range names the value received.
    ack, texts = _upload_raw(svc, gcs, [(6, 16, (0.0,) * 4, 950000000, Y, 3.0)], now_s=3.0)
    assert ack.type == ml.MAV_MISSION_INVALID and any("95.0" in t for t in texts), texts
    assert store.get() == before
