"""The MAVLink seam: UdpLink on loopback, MemoryLink, hostile bytes, tlogs, custom modes."""

import math
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import mavlink as ml
from common.clock import Deadline, FixedRateClock
from common.errors import LinkError
from common.mavlink import codec as mlcodec
from common.mavlink import transport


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


def test_recv_with_spin_polls_then_sleeps_until_the_deadline(monkeypatch):
    import threading
    import time

    real_select = transport.select.select
    selects = []

    def counted_select(*args):
        selects.append(args[-1])
        return real_select(*args)

    monkeypatch.setattr(transport.select, "select", counted_select)
    with ml.UdpLink(sysid=1, compid=1) as a, ml.UdpLink(sysid=255, compid=190) as b:
        # Waiting already: taken in the polling part (no select), one datagram of the two.
        for _ in range(2):
            b.send_to(ml.gcs_heartbeat(), ("127.0.0.1", a.port))
        time.sleep(0.05)
        assert len(a.recv(0.5, limit=1, spin_s=0.01)) == 1
        assert len(a.recv(0.5, limit=1, spin_s=0.01)) == 1
        assert selects == []
        # Arrives after the polling part (1 ms) but before the deadline: select takes it.
        timer = threading.Timer(0.05, b.send_to, (ml.gcs_heartbeat(), ("127.0.0.1", a.port)))
        timer.start()
        t0 = time.monotonic()
        got = a.recv(2.0, spin_s=0.001)
        timer.join()
        assert [m.get_type() for m, _ in got] == ["HEARTBEAT"]
        assert 0.04 < time.monotonic() - t0 < 1.5 and selects  # taken by select, not polling
        # Nothing comes: empty after the whole timeout, polling included.
        t0 = time.monotonic()
        assert a.recv(0.03, spin_s=0.01) == []
        assert time.monotonic() - t0 >= 0.03
        # A poll as long as the timeout never sleeps and ends at it.
        selects.clear()
        t0 = time.monotonic()
        assert a.recv(0.005, spin_s=0.005) == []
        assert time.monotonic() - t0 >= 0.005 and selects == []
        # A timeout that is not a number is refused, not waited for forever.
        with pytest.raises(ValueError, match="not finite"):
            a.recv(float("nan"), spin_s=0.001)


def test_multilink_recv_waits_up_to_its_timeout_on_every_link():
    import threading
    import time
    with ml.UdpLink(sysid=1, compid=1) as a, ml.UdpLink(sysid=1, compid=1) as b, \
            ml.UdpLink(sysid=255, compid=190) as gcs:
        multi = transport.MultiLink([a, b])
        assert (multi.src_system, multi.src_component) == (1, 1)
        # Nothing comes: empty, after the whole timeout.
        t0 = time.monotonic()
        assert multi.recv(0.1) == []
        assert time.monotonic() - t0 >= 0.1
        # Arrives on the second link while waiting: taken then, well before the deadline.
        timer = threading.Timer(0.05, gcs.send_to, (ml.gcs_heartbeat(), ("127.0.0.1", b.port)))
        timer.start()
        t0 = time.monotonic()
        got = multi.recv(2.0)
        timer.join()
        assert [(m.get_type(), addr) for m, addr in got] == [("HEARTBEAT",
                                                              ("127.0.0.1", gcs.port))]
        assert 0.04 < time.monotonic() - t0 < 1.5
        # Waiting already: returned at once, from every link.
        gcs.send_to(ml.gcs_heartbeat(), ("127.0.0.1", a.port))
        gcs.send_to(ml.gcs_heartbeat(), ("127.0.0.1", b.port))
        time.sleep(0.05)
        assert len(multi.recv(0.0)) == 2
        with pytest.raises(ValueError, match="not finite"):
            multi.recv(float("inf"))


def test_multilink_replies_by_the_link_that_knows_the_client():
    with ml.UdpLink(sysid=1, compid=1) as a, ml.UdpLink(sysid=1, compid=1) as b, \
            ml.UdpLink(sysid=255, compid=190) as one, \
            ml.UdpLink(sysid=255, compid=190) as other:
        multi = transport.MultiLink([a, b], compid=7)
        tapped = []

        class Tap:
            def on_mavlink_out(self, buf):
                tapped.append(buf)

        multi.observers.append(Tap())
        one.send_to(ml.gcs_heartbeat(), ("127.0.0.1", a.port))
        other.send_to(ml.gcs_heartbeat(), ("127.0.0.1", b.port))
        assert len(_recv_all(multi, 2)) == 2
        multi.send_to(ml.mission_ack(255, 190, 0), ("127.0.0.1", other.port))
        assert [m.get_type() for m, _ in other.recv(1.0)] == ["MISSION_ACK"]
        assert one.recv(0.05) == [] and multi.src_component == 7 and len(tapped) == 1
        multi.send(ml.gcs_heartbeat())  # to every client of every link
        assert one.recv(1.0) and other.recv(1.0) and len(tapped) == 2


def _recv_all(link, n, timeout_s=2.0):
    d = Deadline(timeout_s)
    got = []
    while len(got) < n and not d.expired():
        got.extend(link.recv(d.remaining()))
    return got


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


def test_facade_re_exports_the_modules_own_objects():
    """``common.mavlink`` is a facade: every public name resolves, and what the per-tick
    path calls is the codec's own function, not a wrapper (no extra call per tick)."""
    for name in ml.__all__:
        assert getattr(ml, name) is not None, name
    assert ml.message_from_fields is mlcodec.message_from_fields
    assert ml.UdpLink is transport.UdpLink and ml.LinkStats is mlcodec.LinkStats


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


# --- the fast path of the per-tick messages (common.mavlink.codec.Codec) ------------------

_f32 = st.floats(-1e6, 1e6, width=32)
_hot_messages = st.one_of(
    st.builds(lambda t, q, r, ll, v: ml.hil_state_quaternion(t, q, r, ll[0], ll[1], ll[2], v),
              st.integers(0, 2**63), st.lists(_f32, min_size=4, max_size=4),
              st.lists(_f32, min_size=3, max_size=3),
              st.tuples(st.floats(-90, 90), st.floats(-180, 180), st.floats(-400, 9000)),
              st.lists(st.floats(-300, 300), min_size=3, max_size=3)),
    st.builds(ml.local_position_ned, st.integers(0, 2**32 - 1),
              st.lists(_f32, min_size=3, max_size=3), st.lists(_f32, min_size=3, max_size=3)),
    st.builds(ml.debug_float_array, st.integers(0, 2**63),
              st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_", min_size=0, max_size=10),
              st.integers(0, 65535), st.lists(_f32, max_size=58)),
    st.builds(ml.hil_actuator_controls, st.integers(0, 2**63),
              st.lists(_f32, max_size=16), st.integers(0, 255), st.integers(0, 2**63)),
    st.builds(lambda t, f, u: mlcodec.message_from_fields("HIL_SENSOR", (t, *f, u, 0)),
              st.integers(0, 2**63), st.lists(_f32, min_size=13, max_size=13),
              st.integers(0, 2**32 - 1)),
    st.builds(lambda t, ll, i16, u16, b: mlcodec.message_from_fields(
        "HIL_GPS", (t, *ll, u16[0], u16[1], u16[2], *i16, u16[3], *b, u16[4])),
              st.integers(0, 2**63), st.lists(st.integers(-2**31, 2**31 - 1), min_size=3,
                                               max_size=3),
              st.lists(st.integers(-32768, 32767), min_size=3, max_size=3),
              st.lists(st.integers(0, 65535), min_size=5, max_size=5),
              st.lists(st.integers(0, 255), min_size=3, max_size=3)),
)


def _pymavlink_codec():
    from pymavlink.dialects.v20 import common as mavlink
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.robust_parsing = True
    return mav


@settings(max_examples=200, deadline=None)
@given(st.lists(_hot_messages, min_size=1, max_size=4), st.integers(0, 255))
def test_fast_path_is_pymavlink_byte_for_byte(msgs, seq0):
    """The per-tick messages are packed and parsed without pymavlink's generic framing;
    the bytes and the decoded fields must be exactly pymavlink's."""
    fast = mlcodec.Codec(7, 1, ml.LinkStats())
    ref = _pymavlink_codec()
    fast.mav.seq = ref.seq = seq0
    bufs = []
    for m in msgs:
        a = fast.pack(m)
        b = m.pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert a == b, m.get_type()
        assert bytes(m.get_msgbuf()) == a
        bufs.append(a)
    got = fast.parse_datagram(b"".join(bufs))
    want = ref.parse_buffer(b"".join(bufs))
    assert [g.to_dict() for g in got] == [w.to_dict() for w in want]
    assert [bytes(g.get_msgbuf()) for g in got] == bufs
    assert [(g.get_srcSystem(), g.get_srcComponent(), g.get_seq()) for g in got] == \
        [(w.get_srcSystem(), w.get_srcComponent(), w.get_seq()) for w in want]


def test_fast_path_hands_anything_else_to_pymavlink():
    codec = mlcodec.Codec(7, 1, ml.LinkStats())
    hil = codec.pack(ml.hil_actuator_controls(5, [0.5] * 4, 128, 1))
    hb = codec.pack(ml.heartbeat(2, 12, 4))
    # A datagram mixing a per-tick and another message: both parsed (by pymavlink).
    assert [m.get_type() for m in codec.parse_datagram(hil + hb)] == \
        ["HIL_ACTUATOR_CONTROLS", "HEARTBEAT"]
    # A corrupted CRC: refused by both paths and counted.
    bad = hil[:-1] + bytes([hil[-1] ^ 0xFF])
    before = codec.stats.bad_packets
    assert codec.parse_datagram(bad) == []
    assert codec.stats.bad_packets > before
    # Truncated: garbage, counted, nothing raised.
    assert codec.parse_datagram(hil[:20]) == []
    # With signing on, every packet is signed (pymavlink's packer) and checked.
    codec.enable_signing(bytes(range(32)), 0, None)
    signed = codec.pack(ml.hil_actuator_controls(6, [0.5] * 4, 128, 1))
    assert signed[2] & 1 and len(signed) == len(hil) + 13
    assert [m.get_type() for m in codec.parse_datagram(signed)] == ["HIL_ACTUATOR_CONTROLS"]
    assert codec.parse_datagram(hil) == []  # unsigned refused once a key is set


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_fallback_equals_fastcrc(buf, crc):
    assert mlcodec._crc16_pymavlink(buf, crc) == mlcodec._CRC16(buf, crc)


def test_prepare_realtime_freezes_gc_and_checks_the_priority():
    import gc

    from common.clock import prepare_realtime
    with pytest.raises(ValueError, match="1..99"):
        prepare_realtime(100)
    with pytest.raises(ValueError, match="priority -1"):
        prepare_realtime(0, others=-1)
    text = prepare_realtime(0)
    assert "gc frozen" in text and gc.get_freeze_count() > 0
    gc.unfreeze()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       st.lists(st.floats(-500.0, 500.0), min_size=3, max_size=3),
       st.lists(st.floats(-20.0, 20.0), min_size=6, max_size=6),
       st.integers(0, 2**40), st.booleans())
def test_plant_state_packets_are_the_factories_messages(angles, pos, rates, t_us, exact):
    """The plant packs its state step from field values (common.hil.state_packets); the
    bytes must be those of the messages the link's factories build from the same state, and
    the FC must read the state back (float64 to 2^-46 through STATE64)."""
    import numpy as np

    from common.frames import (
        Home,
        LocalTangentPlane,
        body_rates_flu_to_frd,
        euler_enu_to_quat_ned,
        euler_rates_to_body_rates,
    )
    from common.hil import STATE64_NAME, exact_state, state_packets
    x = np.zeros(16)
    x[0:3], x[3:6], x[6:12] = angles, pos, rates
    plane = LocalTangentPlane(Home())
    sock = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=51)
    try:
        sock._codec.mav.seq = 17
        got = state_packets(sock, x, t_us, plane, exact)
    finally:
        sock.close()
    e, n, u = pos
    ve, vn, vu = rates[3:6]
    q = euler_enu_to_quat_ned(*angles)
    p, qq, r = body_rates_flu_to_frd(*euler_rates_to_body_rates(*angles[:2], *rates[:3]))
    lat, lon, alt = plane.to_geodetic(e, n, u)
    want_msgs = [ml.local_position_ned(t_us // 1000, (n, e, -u), (vn, ve, -vu)),
                 ml.hil_state_quaternion(t_us, q.tolist(), (p, qq, r), lat, lon, alt,
                                         (vn, ve, -vu))]
    if exact:
        hi = x[:12].astype(np.float32)
        lo = (x[:12] - hi.astype(np.float64)).astype(np.float32)
        data = np.empty(24, dtype=np.float32)
        data[0::2], data[1::2] = hi, lo
        want_msgs.insert(0, ml.debug_float_array(t_us, STATE64_NAME, 0, data.tolist()))
    ref = mlcodec.Codec(1, 51, ml.LinkStats())
    ref.mav.seq = 17
    assert got == b"".join(ref.pack(m) for m in want_msgs)
    msgs = mlcodec.Codec(9, 9, ml.LinkStats()).parse_datagram(got)
    assert [m.get_type() for m in msgs][-1] == "HIL_STATE_QUATERNION"
    if exact:
        assert msgs[0].name == STATE64_NAME
        np.testing.assert_allclose(exact_state(msgs[0]), x[:12], rtol=2**-46, atol=1e-35)


@given(st.lists(st.floats(0.0, 500.0), min_size=4, max_size=4), st.booleans(), st.booleans(),
       st.integers(0, 2**50))
def test_fc_actuator_fields_are_the_factory_message(omega, armed, lockstep, t_us):
    import numpy as np

    from common.hil import actuator_fields, rotor_commands
    w = np.array(omega)
    a, b = mlcodec.Codec(1, 1, ml.LinkStats()), mlcodec.Codec(1, 1, ml.LinkStats())
    got = a.pack_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(t_us, w, 400.0, armed,
                                                                  lockstep))
    controls = [v / 400.0 for v in omega] if armed else [0.0] * 4
    want = b.pack(ml.hil_actuator_controls(t_us, controls, 128 if armed else 0,
                                           1 if lockstep else 0))
    assert got == want
    (m,) = mlcodec.Codec(2, 1, ml.LinkStats()).parse_datagram(got)
    back = rotor_commands(m, 400.0)
    expect = np.clip(w, 0.0, 400.0) if armed else np.zeros(4)
    np.testing.assert_allclose(back, expect, rtol=1e-6, atol=1e-4)


def test_fast_path_packs_a_name_from_its_raw_bytes():
    """A received name with a NUL or a non-ASCII byte is re-packed as pymavlink does (from
    its raw bytes, not the decoded text); found by fuzz/fuzz_hil.py."""
    from pymavlink.dialects.v20 import common as mavlink
    msg = mavlink.MAVLink_debug_float_array_message(5, b"\xffab\x00c", 1, [0.5] * 58)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    assert mlcodec.Codec(1, 1, ml.LinkStats()).pack(msg) == msg.pack(ref)


def test_a_free_port_is_below_the_ephemeral_range_and_never_one_in_use(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """ml.free_udp_port: below the kernel's ephemeral range (where no bind to port 0 lands
    while the child starts), bindable, and a port in use is passed over."""
    low = transport._ephemeral_low()
    for _ in range(20):
        port = ml.free_udp_port()
        assert low - transport.FREE_PORT_SPAN <= port < low
    with ml.UdpLink(bind=("127.0.0.1", ml.free_udp_port())) as taken:
        picks = iter([taken.port, taken.port, taken.port + 1 if taken.port + 1 < low
                      else taken.port - 1])

        class Pick:
            def randrange(self, a: int, b: int) -> int:
                return next(picks)

        monkeypatch.setattr(transport.random, "SystemRandom", Pick)
        got = ml.free_udp_port()
        assert got != taken.port and abs(got - taken.port) == 1


def test_a_free_tcp_port_is_below_the_ephemeral_range_and_listenable() -> None:
    """ml.free_tcp_port: the same rule for a TCP listener started later (a simulator's port,
    a Zenoh endpoint)."""
    low = transport._ephemeral_low()
    for _ in range(20):
        port = ml.free_tcp_port()
        assert low - transport.FREE_PORT_SPAN <= port < low
        with socket.socket() as s:
            s.bind(("127.0.0.1", port))
            s.listen()
