"""Fuzz target "hil": plant -> FC state decoding (common.hil exact_state,
state_from_messages and rotor_commands) on messages parsed from bytes by common.mavlink.

The messages reach the FC's own vehicle (fc.vehicle.vehicle.build_vehicle, the process's
wiring), whose on_plant pairs them (common.hil.StateAssembler): a LOCAL_POSITION_NED and
a STATE64 DEBUG_FLOAT_ARRAY are kept and used by the next HIL_STATE_QUATERNION of the same
time stamp. A state it takes
must be 12 finite floats, and every refusal is counted (bad_states) and leaves the flight
state as it was. The decoders are also called on every message alone (any
DEBUG_FLOAT_ARRAY, a HIL state with and without its position): each must return 12 finite
float64 states or raise what the vehicle catches (DECODE_ERRORS), nothing else; and
rotor_commands must give four finite speeds in [0, omega_max].

The compiled decoders (common.hil StepDecoder, ActuatorDecoder) are held against
pymavlink on every datagram: what they take parses to the same fields, and a vehicle fed
the decoded step ends in the same state, to the bit, as one fed its messages (a GPS fix
among them or not).

The bytes are also a differential test of common.mavlink's fast path for these per-tick
messages against pymavlink: every datagram must parse to the same messages (type and
fields) as pymavlink alone gives, and in structured mode every message must pack to the
same bytes as pymavlink's own packing.

Input: byte 0 chooses the mode (0/3 structured through a FuzzedDataProvider, 1 raw
MAVLink bytes, 2 raw with every frame's CRC recomputed) and the home; the rest is the body.
"""

from __future__ import annotations

import sys
from typing import Any

import atheris

from fuzz._support import F32_MAX, fix_crcs, hostile_float, hostile_int, instrumented

with instrumented(__name__ == "__main__"):
    import numpy as np

    from common import mavlink as ml
    from common.frames import Home
    from common.hil import (
        DECODE_ERRORS,
        STATE64_NAME,
        ActuatorDecoder,
        StepDecoder,
        exact_state,
        rotor_commands,
        state_from_messages,
    )
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.stores import MissionStore
    from fc.vehicle.vehicle import build_vehicle

HOMES = (Home(47.397742, 8.545594, 488.0), Home(90.0, 180.0, -1000.0), Home(-90.0, 0.0, 0.0),
         Home(0.0, -180.0, 1e6))
OMEGA_MAX = 400.0
MAX_MESSAGES = 32


def _decode(fn: Any, *args: Any) -> bool:
    """Call a decoder; True with a finite state, False with a documented refusal."""
    try:
        x = fn(*args)
    except DECODE_ERRORS:
        return False
    if not (isinstance(x, np.ndarray) and x.shape == (12,) and x.dtype == np.float64
            and np.isfinite(x).all()):
        shown = [a.to_dict() for a in args if hasattr(a, "to_dict")]
        raise AssertionError(f"{fn.__name__}{shown} returned {x!r}, not 12 finite floats")
    return True


class OnPlant:
    """The vehicle's plant side, with the decoders' contract asserted around it."""

    def __init__(self, home: Home) -> None:
        self.home = home
        self.vehicle = build_vehicle(ParamRegistry(None), MissionStore(None), home, 1,
                                     ml.MemoryLink(1, 1, name="gcs"))
        self.states = 0
        self.wall_s = 0.0

    def take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            w = rotor_commands(msg, OMEGA_MAX)
            assert w.shape == (4,) and np.isfinite(w).all() and (0 <= w).all() \
                and (w <= OMEGA_MAX).all(), f"rotor_commands {w} from {msg.to_dict()}"
            return
        if kind == "DEBUG_FLOAT_ARRAY":
            _decode(exact_state, msg)  # the contract holds whatever the name
        elif kind == "HIL_STATE_QUATERNION":
            _decode(state_from_messages, msg, None, self.home)
            v = self.vehicle
            lpos = v.assembler.lpos
            if lpos is not None and lpos.time_boot_ms == msg.time_usec // 1000:
                _decode(state_from_messages, msg, lpos, self.home)
        v = self.vehicle
        x0, bad0 = v.flight.x.copy(), v.bad_states
        self.wall_s += 0.002
        if v.on_plant(msg, self.wall_s):
            self.states += 1
            x = v.flight.x[:12]
            assert x.dtype == np.float64 and np.isfinite(x).all(), \
                f"state {x!r} taken from {msg.to_dict()}"
        elif v.bad_states != bad0:
            assert np.array_equal(v.flight.x, x0), "a refused state changed the flight state"


def _floats(fdp: atheris.FuzzedDataProvider, n: int, extra: tuple[float, ...] = ()) -> list[float]:
    return [hostile_float(fdp, extra) for _ in range(n)]


def _messages(fdp: atheris.FuzzedDataProvider, t_us: int) -> list[Any]:
    """One message, or our plant's whole step (HIL_SENSOR, a HIL_GPS or not, STATE64,
    LOCAL_POSITION_NED, HIL_STATE_QUATERNION of one time: what the FC's compiled decoder
    takes)."""
    if fdp.ConsumeIntInRange(0, 5):
        return [_message(fdp, t_us, fdp.ConsumeIntInRange(0, 5))]
    ops = (4, 5, 0, 1, 2) if fdp.ConsumeBool() else (4, 0, 1, 2)
    return [_message(fdp, t_us, op) for op in ops]


def _message(fdp: atheris.FuzzedDataProvider, t_us: int, op: int) -> Any:
    if op == 0:
        # STATE64: hi/lo float32 pairs; a lo that is not small, a hi at the float32 edge
        data = _floats(fdp, fdp.ConsumeIntInRange(0, 58), (1e-8, -1e-8, F32_MAX / 2))
        name = STATE64_NAME if fdp.ConsumeBool() else fdp.ConsumeBytes(10)
        return ml.message("DEBUG_FLOAT_ARRAY", time_usec=t_us, name=name,
                          array_id=hostile_int(fdp, 0, 65535, (0,)), data=data)
    if op == 1:
        x, y, z, vx, vy, vz = _floats(fdp, 6)
        return ml.message("LOCAL_POSITION_NED", time_boot_ms=(t_us // 1000) % 2**32, x=x, y=y, z=z,
                          vx=vx, vy=vy, vz=vz)
    if op == 2:
        i32, i16 = (-(2**31), 2**31 - 1), (-32768, 32767)
        q = _floats(fdp, 4, (0.7071067811865476, -0.7071067811865476, 1e-20, 1e20))
        rates = _floats(fdp, 3)
        ints = {f: hostile_int(fdp, *i32, (0, 473977420, 85455940, 488000, 900000001))
                for f in ("lat", "lon", "alt")}
        ints.update({f: hostile_int(fdp, *i16, (0, 100, -100))
                     for f in ("vx", "vy", "vz", "xacc", "yacc", "zacc")})
        return ml.message("HIL_STATE_QUATERNION", time_usec=t_us, attitude_quaternion=q,
                          rollspeed=rates[0], pitchspeed=rates[1], yawspeed=rates[2],
                          ind_airspeed=hostile_int(fdp, 0, 65535), true_airspeed=0, **ints)
    if op == 4:
        f = _floats(fdp, 13)
        return ml.message("HIL_SENSOR", time_usec=t_us, xacc=f[0], yacc=f[1], zacc=f[2],
                          xgyro=f[3], ygyro=f[4], zgyro=f[5], xmag=f[6], ymag=f[7], zmag=f[8],
                          abs_pressure=f[9], diff_pressure=f[10], pressure_alt=f[11],
                          temperature=f[12],
                          fields_updated=hostile_int(fdp, 0, 2**32 - 1, (0x1FFF, 0x3F, 0)),
                          id=hostile_int(fdp, 0, 255, (0,)))
    if op == 5:
        return _fix(fdp)
    return ml.message("HIL_ACTUATOR_CONTROLS", time_usec=t_us, controls=_floats(fdp, 16),
                      mode=hostile_int(fdp, 0, 255, (0, 128, 129)),
                      flags=hostile_int(fdp, 0, 2**64 - 1, (0, 1)))


def _fix(fdp: atheris.FuzzedDataProvider) -> Any:
    """A HIL_GPS of any values: positions at and past the Earth's bounds, every fix type."""
    i32, i16, u16 = (-(2**31), 2**31 - 1), (-32768, 32767), (0, 65535)
    return ml.message(
        "HIL_GPS", time_usec=hostile_int(fdp, 0, 2**64 - 1, (0, 2**53, 2**53 + 1)),
        fix_type=hostile_int(fdp, 0, 255, (0, 1, 2, 3)),
        lat=hostile_int(fdp, *i32, (473977420, 900000000, 900000001, -900000001)),
        lon=hostile_int(fdp, *i32, (85455940, 1800000000, 1800000001, -1800000001)),
        alt=hostile_int(fdp, *i32, (488000,)), eph=hostile_int(fdp, *u16),
        epv=hostile_int(fdp, *u16), vel=hostile_int(fdp, *u16), vn=hostile_int(fdp, *i16, (0,)),
        ve=hostile_int(fdp, *i16, (0,)), vd=hostile_int(fdp, *i16, (0,)),
        cog=hostile_int(fdp, *u16), satellites_visible=hostile_int(fdp, 0, 255),
        id=hostile_int(fdp, 0, 255, (0,)), yaw=hostile_int(fdp, *u16, (0,)))


_STEP_TYPES = ["HIL_SENSOR", "DEBUG_FLOAT_ARRAY", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"]
_STEP_TYPES_WITH_FIX = [*_STEP_TYPES[:1], "HIL_GPS", *_STEP_TYPES[1:]]


def _check_compiled(datagram: bytes, alone: list[Any] | None, home: Home) -> None:
    """The compiled decoders (common.hil) against pymavlink: a datagram they take parses to
    the same fields, and a vehicle fed the PlantStep ends as one fed its messages."""
    step = StepDecoder()(datagram)
    if step is not None:
        kinds = [m.get_type() for m in alone or []]
        assert alone is not None and kinds in (_STEP_TYPES, _STEP_TYPES_WITH_FIX), \
            f"StepDecoder took {_signature(alone or [])}"
        sensor, s64, hil = alone[0], alone[-3], alone[-1]
        assert step.t_us == hil.time_usec == sensor.time_usec == s64.time_usec
        assert (step.gps_at >= 0) == (len(alone) == len(_STEP_TYPES_WITH_FIX))
        for msg, at in ((sensor, step.sensor_at), (alone[1], step.gps_at)):
            if at < 0 or msg.get_type() not in ("HIL_SENSOR", "HIL_GPS"):
                continue
            values = step.values[at:at + len(msg.ordered_fieldnames)]
            assert repr(tuple(values.tolist())) == repr(tuple(
                float(getattr(msg, f)) for f in msg.ordered_fieldnames))
        assert np.array_equal(step.x12, exact_state(s64))
        fast, slow = OnPlant(home), OnPlant(home)
        closed = [slow.vehicle.on_plant(m, 1.0) for m in alone]
        assert fast.vehicle.on_plant(step, 1.0) == any(closed)
        if fast.vehicle.sample_after_send is not None:  # its tick's send would take it
            fast.vehicle.take_sample_after_send()
        for a, b in ((fast.vehicle.flight.x, slow.vehicle.flight.x),
                     (fast.vehicle.estimation.meas, slow.vehicle.estimation.meas),
                     (fast.vehicle.estimation.est, slow.vehicle.estimation.est),
                     (fast.vehicle.estimation.book, slow.vehicle.estimation.book)):
            assert np.array_equal(a, b, equal_nan=True)
        assert tuple(fast.vehicle.state_bufs) == tuple(bytes(b) for b in slow.vehicle.state_bufs)
    act = ActuatorDecoder()(datagram)
    if act is not None:
        assert alone is not None and [m.get_type() for m in alone] == ["HIL_ACTUATOR_CONTROLS"]
        m = alone[0]
        assert (act.time_usec, act.flags, act.mode) == (m.time_usec, m.flags, m.mode)
        assert repr(act.controls) == repr(list(m.controls))


def _signature(msgs: list[Any]) -> list[str]:
    """Type and fields of each message, NaN-safe (compared through repr)."""
    return [f"{m.get_type()} {sorted(m.to_dict().items())!r}" for m in msgs]


def _pymavlink_alone(data: bytes) -> list[Any] | None:
    """What pymavlink's own parser makes of ``data`` (None if it raises)."""
    mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:  # pymavlink's own trouble; common.mavlink counts it as a bad packet
        return None
    bad = (ml.mavlink.MAVLink_bad_data, ml.mavlink.MAVLink_unknown)
    return [m for m in msgs if not isinstance(m, bad)]


class _Packer:
    """Packs as the plant's link does (common.mavlink) and checks it against pymavlink."""

    def __init__(self) -> None:
        self.link = ml.MemoryLink(1, 51, name="plant")
        self.sink = ml.MemoryLink(1, 1, name="sink")
        self.link.connect(self.sink)
        self.reference = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
        self.bufs: list[bytes] = []

    def pack(self, msg: Any) -> bytes:
        self.sink.send_filter = None
        self.link.send_filter = None
        self.link.send(msg)
        buf = bytes(msg.get_msgbuf())
        self.sink.recv(0.0)
        self.reference.seq = buf[4] if buf[0] == 0xFD else buf[2]
        want = bytes(msg.pack(self.reference))
        # The fast path packs char fields from their raw bytes, as pymavlink does (it once
        # packed the decoded text: names with NULs or non-ASCII bytes differed; found here).
        assert buf == want, f"{msg.get_type()} packs to {buf.hex()}, pymavlink {want.hex()}"
        return buf


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    if not data:
        return
    head, body = data[0], data[1:]
    fc = ml.MemoryLink(1, 1, name="fc")
    side = OnPlant(HOMES[(head >> 2) % len(HOMES)])
    mode = head & 3
    if mode in (1, 2):
        datagram = fix_crcs(body, ml.crc_extra) if mode == 2 else body
    else:
        packer = _Packer()
        fdp = atheris.FuzzedDataProvider(body)
        t_us, bufs = 0, []
        for _ in range(MAX_MESSAGES):
            if fdp.remaining_bytes() == 0:
                break
            # mostly the same step (so the messages pair up), sometimes a jump
            t_us = t_us if fdp.ConsumeIntInRange(0, 3) else hostile_int(
                fdp, 0, 2**64 - 1, (t_us + 2000, 1000, 999))
            bufs.extend(packer.pack(msg) for msg in _messages(fdp, t_us))
        datagram = b"".join(bufs)
    fc.inject(datagram, "plant")
    msgs = [m for m, _ in fc.recv(0.0)]
    alone = _pymavlink_alone(datagram)
    if alone is not None:
        assert _signature(msgs) == _signature(alone), \
            f"common.mavlink parsed {_signature(msgs)}, pymavlink {_signature(alone)}"
    _check_compiled(datagram, alone, side.home)
    for msg in msgs:
        side.take(msg)


def main() -> None:
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
