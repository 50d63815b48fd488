"""The compiled framing of the per-tick packets (common.mavlink.compiled, common.hil) against
pymavlink: the same bytes for every value a field takes, the general path for every value
it cannot take, and the plant's and the FC's per-tick packets as their field-by-field
packing."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from common import mavlink as ml
from common import measurements as ms
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil import (
    N_ACTUATOR_VALUES,
    N_STEP_VALUES,
    NO_FIX,
    PLANT_COMPID,
    STEP_BUF_BYTES,
    ActuatorDecoder,
    StepDecoder,
    actuator_fields,
    actuator_packet_into,
    rotor_commands,
    state_fields,
    step_packet_count,
    step_packets_into,
)
from common.hil_sensors import gps_wire, sensor_fields
from common.mavlink import codec as mlcodec
from common.mavlink import compiled
from common.state_layout import N_STATE
from fc.core.control import N_OUT, N_REF
from fc.core.ekf_math import ES_GPS_AIDED
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer, record_fields
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import Vehicle, build_vehicle
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensor_profile import load_profile

PLANE = LocalTangentPlane(Home())
_INT_RANGE = {"B": (0, 255), "b": (-128, 127), "H": (0, 65535), "h": (-32768, 32767),
              "I": (0, 2**32 - 1), "i": (-2**31, 2**31 - 1), "Q": (0, 2**53),
              "q": (-2**53, 2**53)}


def _codec(seq: int) -> mlcodec.Codec:
    c = mlcodec.Codec(7, 51, ml.LinkStats())
    c.mav.seq = seq
    return c


def _value(kind: str) -> st.SearchStrategy[float]:
    if kind == "f":
        return st.floats(width=32, allow_nan=True) | st.floats(-3.4e38, 3.4e38)
    if kind == "d":
        return st.floats(allow_nan=True)
    lo, hi = _INT_RANGE[kind]
    return st.integers(lo, hi).map(float)


@st.composite
def _message(draw: st.DrawFn) -> tuple[str, np.ndarray]:
    name = draw(st.sampled_from(sorted(compiled.TYPE_INDEX)))
    row = compiled.LAYOUT[compiled.TYPE_INDEX[name]]
    kinds = [compiled.KINDS[int(k)] for k in
             row[compiled.L_SLOTS:compiled.L_SLOTS + 2 * compiled.n_values(name):2]]
    sparse = draw(st.booleans())  # mostly zeros: the payload's trailing zeros are trimmed
    vals = [0.0 if sparse and draw(st.integers(0, 3)) else draw(_value(k)) for k in kinds]
    return name, np.array(vals, dtype=np.float64)


@settings(max_examples=400, deadline=None)
@given(_message(), st.integers(0, 255))
def test_a_framed_packet_is_pymavlinks_packet_of_the_same_fields(msg, seq) -> None:
    name, vals = msg
    out = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
    end = compiled.frame_one(out, compiled.LAYOUT, compiled.TYPE_INDEX[name], vals, seq, 7, 51)
    want = _codec(seq).pack_fields(name, compiled.fields_from_values(name, vals))
    assert bytes(out[:end]) == want
    parsed = mlcodec.mavlink.MAVLink(None).parse_buffer(bytes(out[:end]))
    assert parsed is not None and parsed[0].get_type() == name and parsed[0].get_seq() == seq


@settings(max_examples=300, deadline=None)
@given(_message(), st.integers(0, 255), st.integers(0, 3))
def test_a_parsed_packet_has_pymavlinks_field_values(msg, seq, cut) -> None:
    """unframe_one reads back what pymavlink packed (floats as their float32, a trimmed
    payload as zeros past its end); a packet cut short, or with one payload bit flipped,
    is refused (the length or the CRC)."""
    name, vals = msg
    data = _codec(seq).pack_fields(name, compiled.fields_from_values(name, vals))
    t = compiled.TYPE_INDEX[name]
    got = np.full(compiled.n_values(name), -7.0)
    buf = np.frombuffer(data, dtype=np.uint8)
    scratch = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
    assert compiled.unframe_one(buf, len(data), compiled.LAYOUT, t, scratch, got) == len(data)
    want = np.array(vals, dtype=np.float64)
    kinds = compiled.LAYOUT[t, compiled.L_SLOTS:compiled.L_SLOTS + 2 * len(vals):2]
    floats = kinds == compiled.K_F32
    want[floats] = want[floats].astype(np.float32)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(want))
    assert compiled.unframe_one(buf, len(data) - 1 - cut, compiled.LAYOUT, t, scratch,
                                got) == -1
    flipped = bytearray(data)
    flipped[10 + cut % data[1]] ^= 0x10
    assert compiled.unframe_one(np.frombuffer(bytes(flipped), dtype=np.uint8), len(data),
                                compiled.LAYOUT, t, scratch, got) == -1


@pytest.mark.parametrize("name, slot, value, refused", [
    ("HIL_STATE_QUATERNION", 1, 1e39, True),  # past float32: struct's OverflowError
    ("HIL_STATE_QUATERNION", 8, 2.0**31, True),  # lat: int32 overflow
    ("HIL_STATE_QUATERNION", 11, 0.5, True),  # vx: not a whole number
    ("HIL_SENSOR", 14, 2.0**32, True),  # fields_updated: uint32
    ("HIL_ACTUATOR_CONTROLS", 0, -1.0, True),  # unsigned
    # past what a float64 holds exactly: declined, and the general path packs it
    ("HIL_ACTUATOR_CONTROLS", 0, 2.0**54, False),
])
def test_a_value_the_kernel_cannot_frame_is_left_to_the_general_path(name, slot, value,
                                                                    refused) -> None:
    vals = np.zeros(compiled.n_values(name))
    out = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
    t = compiled.TYPE_INDEX[name]
    assert compiled.frame_one(out, compiled.LAYOUT, t, vals, 0, 1, 1) > 0
    vals[slot] = value
    assert compiled.frame_one(out, compiled.LAYOUT, t, vals, 0, 1, 1) == -1
    flat = list(compiled.fields_from_values(name, np.zeros(len(vals))))
    flat[slot] = value if isinstance(flat[slot], float) or value != int(value) else int(value)
    if refused:
        with pytest.raises((struct.error, OverflowError)):
            _codec(0).pack_fields(name, tuple(flat))
    else:
        assert _codec(0).pack_fields(name, tuple(flat))[0] == 253


_FLOATS = st.floats(-50.0, 50.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(
           lambda a: [a[0], max(-1.5, min(1.5, a[1])), a[2]]),
       st.lists(st.floats(-2000.0, 2000.0), min_size=3, max_size=3),
       st.lists(_FLOATS, min_size=6, max_size=6),
       st.lists(st.floats(-1e3, 1e3) | st.just(math.nan), min_size=ms.N_MEAS,
                max_size=ms.N_MEAS),
       st.integers(0, 2**13 - 1), st.integers(0, 2**40), st.booleans(), st.booleans(),
       st.integers(0, 255))
@example([0.1, 0.2, 0.3], [1.0, 2.0, 3.0], [0.0] * 6, [0.0] * ms.N_MEAS, 0, 0, True, False,
         255)
def test_the_plants_compiled_step_is_its_field_by_field_packing(
        angles, pos, rates, meas, flags, t_us, exact, sensor_last, seq) -> None:
    x = np.zeros(16)
    x[0:3], x[3:6], x[6:12] = angles, pos, rates
    m = np.array(meas)
    m[ms.M_UPDATED] = float(flags)
    gps = bool(flags & ms.UPD_GPS)
    if gps:  # a fix as a receiver gives it (sim_plant.sensors)
        m[ms.M_GPS_T_S], m[ms.M_GPS_FIX], m[ms.M_GPS_SATS] = t_us * 1e-6, 3.0, 10.0
        m[ms.M_GPS_EPH_M], m[ms.M_GPS_EPV_M] = abs(m[ms.M_GPS_EPH_M]) % 50, 1.5
        m[ms.M_GPS_POS:ms.M_GPS_POS + 3] = np.nan_to_num(m[ms.M_GPS_POS:ms.M_GPS_POS + 3])
    c = _codec(seq)
    state = state_fields(x, t_us, PLANE, exact)
    sensors = sensor_fields(m, t_us, PLANE)
    assert [name for name, _ in sensors] == ["HIL_SENSOR"] + ["HIL_GPS"] * gps
    order = (*state, *sensors) if sensor_last else (*sensors, *state)
    want = b"".join(c.pack_fields(name, flat) for name, flat in order)
    fix = np.array(gps_wire(m.tolist(), PLANE), dtype=np.float64) if gps else NO_FIX
    out = np.zeros(STEP_BUF_BYTES, dtype=np.uint8)
    end = step_packets_into(out, compiled.LAYOUT, x, t_us, PLANE.geo, m, fix, gps, exact,
                            sensor_last, seq, 7, 51, np.empty(N_STEP_VALUES))
    assert bytes(out[:end]) == want
    assert step_packet_count(exact, gps) == len(order)


def test_a_state_that_is_not_finite_is_declined_by_the_step_and_refused_by_the_fields() -> None:
    x = np.zeros(16)
    x[1] = math.inf
    out = np.zeros(STEP_BUF_BYTES, dtype=np.uint8)
    assert step_packets_into(out, compiled.LAYOUT, x, 0, PLANE.geo, ms.new_measurement(),
                             NO_FIX, False, True, False, 0, 1, 1, np.empty(N_STEP_VALUES)) == -1
    with pytest.raises(ValueError, match="not finite"):
        state_fields(x, 0, PLANE)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 2000.0), min_size=4, max_size=4), st.floats(100.0, 2000.0),
       st.booleans(), st.booleans(), st.integers(0, 2**45), st.integers(0, 255))
def test_the_fcs_compiled_actuator_packet_is_its_field_by_field_packing(
        omega, omega_max, armed, lockstep, t_us, seq) -> None:
    w = np.array(omega)
    out = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
    end = actuator_packet_into(out, compiled.LAYOUT, t_us, w, omega_max, armed, lockstep, seq,
                               7, 51, np.empty(N_ACTUATOR_VALUES))
    want = _codec(seq).pack_fields("HIL_ACTUATOR_CONTROLS",
                                   actuator_fields(t_us, w, omega_max, armed, lockstep))
    assert bytes(out[:end]) == want


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3.4e38, 3.4e38) | st.floats(width=32, allow_nan=True),
                min_size=N_STATE + N_REF + N_OUT, max_size=N_STATE + N_REF + N_OUT),
       st.booleans(), st.sampled_from([(4, 3), (4, 6), (6, 0), (3, 0)]),
       st.integers(0, 2**45), st.integers(0, 255))
@example([0.0] * (N_STATE + N_REF + N_OUT), False, (4, 3), 0, 0)
def test_the_fcs_compiled_log_record_is_its_field_by_field_packing(
        values, armed, mode, t_us, seq) -> None:
    a = np.array(values)
    x, ref, out = a[:N_STATE], a[N_STATE:N_STATE + N_REF], a[N_STATE + N_REF:]
    got = RecordFramer().frame(t_us, armed, mode, x, ref, out, seq, 7, 51)
    want = _codec(seq).pack_fields("DEBUG_FLOAT_ARRAY",
                                   record_fields(t_us, armed, mode, x, ref, out))
    assert got == (want, 1)


def test_a_log_record_past_float32_is_declined_and_pymavlink_refuses_it_too() -> None:
    x, ref, out = np.zeros(N_STATE), np.zeros(N_REF), np.zeros(N_OUT)
    x[3] = 1e39  # past float32's range: struct refuses it, and the kernel leaves it to it
    assert RecordFramer().frame(0, True, (4, 3), x, ref, out, 0, 7, 51) is None
    with pytest.raises(OverflowError):
        _codec(0).pack_fields("DEBUG_FLOAT_ARRAY", record_fields(0, True, (4, 3), x, ref, out))


def test_a_signed_link_packs_field_by_field_and_the_sequence_runs_on() -> None:
    """pack_compiled on a signed link: None (the caller packs, and signs, by fields); on an
    unsigned one the sequence number moves on by the packets the kernel framed."""
    with ml.UdpLink(bind=("127.0.0.1", 0)) as sock:
        sock._codec.mav.seq = 254
        assert sock.pack_compiled(lambda seq, sysid, compid: (bytes([seq]), 3)) == b"\xfe"
        assert sock._codec.mav.seq == 1
        assert sock.pack_compiled(lambda seq, sysid, compid: None) is None
        assert sock._codec.mav.seq == 1
        sock.enable_signing(bytes(range(32)))
        assert sock.pack_compiled(lambda seq, sysid, compid: (b"x", 1)) is None


# --- the FC's side: our plant's step decoded at once, as its messages are taken ------------

class _KeepLog:
    """A FlightLog that keeps what the vehicle writes."""

    error: OSError | None = None
    dropped = 0
    path = None

    def __init__(self) -> None:
        self.records: list[tuple[int, list[bytes]]] = []

    def write(self, msg: object, t_us: int | None = None) -> None:
        pass

    def write_packets(self, bufs: list[bytes | bytearray], t_us: int) -> None:
        self.records.append((t_us, [bytes(b) for b in bufs]))

    def healthy(self) -> bool:
        return True


def _pair() -> tuple[Vehicle, _KeepLog]:
    log = _KeepLog()
    fc, _gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    return build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc, log=log), log


def _same_vehicle(a: Vehicle, b: Vehicle) -> None:
    assert np.array_equal(a.flight.x, b.flight.x) and np.array_equal(a.flight.out, b.flight.out)
    assert a.state_t_us == b.state_t_us and np.array_equal(a.truth_x12, b.truth_x12)
    assert np.array_equal(a.estimation.meas, b.estimation.meas, equal_nan=True)
    assert np.array_equal(a.estimation.est, b.estimation.est, equal_nan=True)
    assert (a.ticks, a.bad_states, a.stale_states, a.estimation.bad_messages) == \
        (b.ticks, b.bad_states, b.stale_states, b.estimation.bad_messages)
    assert a.last_actuator == b.last_actuator


def _take(v: Vehicle, codec: mlcodec.Codec, data: bytes, now_s: float) -> list[str]:
    kinds = []
    for msg in codec.parse_datagram(data):
        kinds.append(msg.get_type())
        if v.on_plant(msg, now_s):
            v.control_tick(now_s)
    return kinds


def test_the_fc_takes_our_plants_compiled_step_as_it_takes_its_messages() -> None:
    """A vehicle fed the plant's datagrams through the compiled decoder (PlantStep) and one
    fed their pymavlink messages stay the same to the bit over an armed flight on noisy
    sensors and the EKF: state, estimator, rotor commands, counters, the log's packets;
    the steps with a GPS fix decoded at once too; resends, an old step and a step behind a
    kept part take their own ways."""
    plant = Plant(QuadParams(), Disturbance("paper"), 1000.0, 500.0, Home(),
                  sensors=load_profile("px4-gazebo", 500.0))
    fast, slow = mlcodec.Codec(1, 1, ml.LinkStats()), mlcodec.Codec(1, 1, ml.LinkStats())
    fast.step_decoder = StepDecoder()
    (va, log_a), (vb, log_b) = _pair(), _pair()
    seen: set[str] = set()
    old = fix = b""
    fixes_at_once = 0
    with ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=PLANT_COMPID) as packer:
        for k in range(1500):
            data, now_s = plant.packets(packer), 10.0 + 0.002 * k
            if k == 300:
                for v in (va, vb):
                    assert v.flight.arm(True) is None and v.flight.takeoff(2.0) is None
            if k in (400, 401):
                data = old if k == 401 else data  # the last step again, then an old one
            if k == 500:  # a fix kept from before: the step goes the messages' way
                for v, c in ((va, fast), (vb, slow)):
                    assert _take(v, c, fix, now_s) == ["HIL_GPS"]
            kinds = _take(va, fast, data, now_s)
            assert _take(vb, slow, data, now_s) != kinds or "HIL_GPS" in kinds or k == 401
            seen.update(kinds)
            fixes_at_once += kinds == ["PLANT_STEP"] and any(
                m.get_type() == "HIL_GPS" for m in ml.parse_unsigned(data))
            _same_vehicle(va, vb)
            old = old or (data if k == 350 else b"")
            fix = fix or b"".join(bytes(m.get_msgbuf()) for m in ml.parse_unsigned(data)
                                  if m.get_type() == "HIL_GPS")
            reply = ml.parse_unsigned(vb.last_actuator)[0]
            plant.command(reply)
            plant.advance()
    assert log_a.records == log_b.records and len(log_a.records) > 1400
    assert seen == {"PLANT_STEP"} and fixes_at_once >= 25  # px4-gazebo: 10 Hz, 30 in 3 s
    assert va.estimation.est[ES_GPS_AIDED] > 0.5
    assert va.stale_states == 1 and vb.flight.x[5] > 1.0  # it flew, and the old step was dropped
    assert fast.stats.packets_in == slow.stats.packets_in


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0) | st.just(math.nan), min_size=4, max_size=4),
       st.booleans(), st.booleans(), st.integers(0, 2**45))
def test_the_plant_decodes_the_rotor_commands_as_pymavlink_does(controls, armed, lockstep,
                                                                t_us) -> None:
    """ActuatorDecoder's HIL_ACTUATOR_CONTROLS has pymavlink's field values, and the plant
    turns both into the same rotor speeds; any other datagram is left to pymavlink."""
    data = _codec(3).pack_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(
        t_us, np.array(controls) * 800.0, 800.0, armed, lockstep))
    got, want = ActuatorDecoder()(data), mlcodec.mavlink.MAVLink(None).parse_buffer(data)[0]
    assert got is not None and got.get_type() == want.get_type()
    assert (got.time_usec, got.flags, got.mode) == (want.time_usec, want.flags, want.mode)
    assert np.array_equal(got.controls, want.controls, equal_nan=True)
    assert np.array_equal(rotor_commands(got, 800.0), rotor_commands(want, 800.0))
    assert ActuatorDecoder()(data + b"\0") is None and ActuatorDecoder()(data[:-1]) is None
    assert ActuatorDecoder()(_codec(0).pack(ml.heartbeat(0, 0, 0))) is None
