"""The MAVLink seam: UdpLink on loopback, MemoryLink, hostile bytes, tlogs, custom modes."""

import math
import socket

import pytest

from common import link as ml
from common.clock import Deadline, FixedRateClock
from common.errors import LinkError


def _recv_until(link, pred, timeout_s=2.0):
    d = Deadline(timeout_s)
    while not d.expired():
        for m, addr in link.recv(d.remaining()):
            if pred(m):
                return m, addr
    raise AssertionError("nothing matching arrived")


def test_udp_heartbeat_exchange_and_peer_reply():
    with ml.UdpLink(sysid=1, compid=1) as fc, ml.UdpLink(sysid=255, compid=190,
                                                         remote=("127.0.0.1", 0)) as gcs:
        gcs.remote = ("127.0.0.1", fc.port)
        gcs.send(ml.gcs_heartbeat())
        m, addr = _recv_until(fc, lambda m: m.get_type() == "HEARTBEAT")
        assert m.get_srcSystem() == 255 and addr == ("127.0.0.1", gcs.port)
        fc.send(ml.heartbeat(0, ml.px4_custom_mode(4, 4), ml.MAV_STATE_STANDBY))  # to the peer
        m, _ = _recv_until(gcs, lambda m: m.get_type() == "HEARTBEAT")
        assert m.get_srcSystem() == 1 and ml.px4_decode_custom_mode(m.custom_mode) == (4, 4)


def test_udp_garbage_never_raises_and_is_counted():
    with ml.UdpLink(sysid=1, compid=1) as fc:
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        good = ml.MemoryLink(9, 9)._codec.pack(ml.gcs_heartbeat())
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        for data in (b"\x00" * 50, b"\xfd\xff\x00garbage", bytes(bad_crc), b"\xfe", good):
            raw.sendto(data, ("127.0.0.1", fc.port))
        m, _ = _recv_until(fc, lambda m: m.get_type() == "HEARTBEAT")
        assert fc.stats.bad_packets >= 3
        raw.close()


def test_udp_refuses_non_loopback():
    with pytest.raises(LinkError):
        ml.UdpLink(remote=("10.0.0.1", 14550))
    with ml.UdpLink() as link, pytest.raises(LinkError):
        link.send_to(ml.gcs_heartbeat(), ("8.8.8.8", 53))


def test_memory_link_wire_format_and_filter():
    a, b = ml.MemoryLink.pair(1, 1, 255, 190)
    a.send(ml.param_value("SMC_K_X", 1.5, 40, 3))
    (m, addr), = b.recv(0.1)
    assert m.param_id == "SMC_K_X" and m.param_value == 1.5 and addr == a.name
    a.send_filter = lambda msg: msg.get_type() != "HEARTBEAT"
    a.send(ml.gcs_heartbeat())
    assert b.recv(0.01) == [] and a.stats.dropped_by_filter == 1
    b.inject(b"\xfd\x09\x00\x00\x00" + bytes(30))
    assert b.recv(0.01) == [] and b.stats.bad_packets >= 1


def test_message_factory_checks():
    with pytest.raises(TypeError):
        ml.message("HEARTBEAT", nonsense=1)
    with pytest.raises(ValueError):
        ml.named_value_float(0, "much_too_long_name", 1.0)
    assert len(ml.statustext(6, "x" * 80).text) == 50
    assert ml.TYPE_MASK_POSITION_YAW == 2552
    assert ml.MAV_CMD_NAV_TAKEOFF == 22 and ml.MAV_RESULT_UNSUPPORTED == 3
    with pytest.raises(AttributeError):
        _ = ml.mavutil  # noqa: B018 (the seam does not leak pymavlink modules)


def test_px4_modes():
    assert ml.px4_custom_mode(ml.PX4_MAIN_AUTO, ml.PX4_AUTO_MISSION) == (4 << 16) | (4 << 24)
    for main, sub in ((3, 0), (4, 2), (4, 6), (6, 0)):
        assert ml.px4_decode_custom_mode(ml.px4_custom_mode(main, sub)) == (main, sub)


def test_tlog_round_trip(tmp_path):
    path = tmp_path / "flight.tlog"
    a, b = ml.MemoryLink.pair(1, 1, 255, 190)
    msgs = [ml.heartbeat(0, 0, 3), ml.attitude(10, 0.1, -0.2, 1.0, 0, 0, 0),
            ml.statustext(6, "hello"), ml.mission_item_int(1, 1, 0, 3, 16, (0, 0, 0, math.nan),
                                                          473977420, 85455940, 2.0)]
    with ml.TlogWriter(path, flush_interval_s=0.0) as tlog:
        for i, m in enumerate(msgs):
            a.send(m)
            (got, _), = b.recv(0.1)
            tlog.write(got, t_us=1_700_000_000_000_000 + i)
    back = list(ml.read_tlog(path))
    assert [m.get_type() for _, m in back] == [m.get_type() for m in msgs]
    assert [t for t, _ in back] == [1_700_000_000_000_000 + i for i in range(len(msgs))]
    assert back[2][1].text == "hello"
    # pymavlink's own reader (imported in the test only) reads the same file.
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    types = []
    while (m := conn.recv_msg()) is not None:
        types.append(m.get_type())
    conn.close()
    assert types == [m.get_type() for m in msgs]
    # A truncated tail is skipped, not fatal.
    path.write_bytes(path.read_bytes()[:-5])
    assert len(list(ml.read_tlog(path))) == len(msgs) - 1


def test_fixed_rate_clock_counts_overruns():
    now = [0.0]
    clock = FixedRateClock(0.01, now_fn=lambda: now[0],
                           sleep_fn=lambda s: now.__setitem__(0, now[0] + s))
    clock.start()
    for _ in range(10):
        clock.wait()
    assert abs(now[0] - 0.1) < 1e-12 and clock.overruns == 0
    now[0] += 0.05  # a long stall
    clock.wait()
    assert clock.overruns == 1 and clock.jitter.max_s > 0.03
    with pytest.raises(ValueError):
        FixedRateClock(0.0)
