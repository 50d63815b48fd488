"""The plant <-> FC wire contract (docs/architecture.md section 8), both directions in one place.

Plant -> FC, every state step: LOCAL_POSITION_NED (float32 position and velocity: the
exact state, since HIL_STATE_QUATERNION's lat/lon carry 1e-7 deg ~ 1 cm and its velocity
cm/s) then HIL_STATE_QUATERNION (attitude quaternion NED/FRD w-first, FRD body rates, WGS84
position, sim ``time_usec``), which closes the step. FC -> plant: HIL_ACTUATOR_CONTROLS,
rotor commands normalised to omega / omega_max in controls[0..3], mode 128 when armed,
flags bit 0 = lockstep, ``time_usec`` echoing the state it answers.

Beside those standard messages the plant sends the exact float64 state in a
DEBUG_FLOAT_ARRAY named "STATE64" (each of the 12 states as a float32 pair hi + lo, which
restores a float64 to within 2^-48 of its value), ahead of the HIL message of the same step.
With it a SITL flight sees the same numbers as the offline rollout, so the two can be
compared to the last digit; without it (``exact=False`` on the plant) the FC flies on the
float32 fields of the standard messages alone, as it would behind PX4's simulator bridge.

On the FC's side :class:`StateAssembler` pairs the messages of one step: a
LOCAL_POSITION_NED and a STATE64 are kept and used by the next HIL_STATE_QUATERNION of the
same time stamp; :func:`step_state` decodes the step (STATE64 if it came, else the standard
messages) and raises one of ``DECODE_ERRORS`` for a sample the FC must refuse.

A crash: a step that leaves the model's validity (sim_plant.crash: a state not
finite, tilt past 90 deg, the ground hit too fast, a body rate or a speed past its bound)
ends the flight. The plant then holds the vehicle at rest and level on the ground below its
last state, ignores the rotor commands, and says so: a STATUSTEXT from its component
(:data:`PLANT_COMPID`), severity MAV_SEVERITY_EMERGENCY, text ``CRASH: <reason>`` within the
50-character field (:func:`crash_report`), in the datagram of each state step from the crash
until a HIL_ACTUATOR_CONTROLS without the armed flag comes back, ahead of the step's
HIL_STATE_QUATERNION. The FC takes it with its step (:class:`StateAssembler`, so a resent or
reordered copy is not taken twice), disarms and reports the crash. Once the FC has
disarmed, its next arm (the armed flag set again) ends the crash: the plant lets the vehicle
fly again from where it lies.

Inside the core the state is ENU/FLU with Euler ZYX (sim_plant.params X_* layout).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt

from common import mavlink as link
from common.frames import (
    GEO_ALT_M,
    GEO_DEG_PER_M_E,
    GEO_DEG_PER_M_N,
    GEO_LAT_DEG,
    GEO_LON_DEG,
    Home,
    LocalTangentPlane,
    body_rates_frd_to_flu,
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    euler_to_quat_tuple,
    quat_ned_to_euler_enu,
    wrap_pi,
)
from common.hil_sensors import sensor_values_into
from common.jit import exact_kernel, exact_twin
from common.mavlink import compiled
from common.measurements import new_measurement
from common.state_layout import (
    N_RIGID,
    N_ROTORS,
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_EULER,
    X_EULER_RATE,
    X_PHI,
    X_POS,
    X_PSI,
    X_THETA,
    X_VEL,
    X_X,
    X_Y,
    X_Z,
)

FloatArray = npt.NDArray[np.float64]
ARMED_MODE_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_N_CONTROLS = 16  # HIL_ACTUATOR_CONTROLS.controls: the rotors' first
LOCKSTEP_FLAG = 1
PLANT_COMPID = 250  # MAV_COMP_ID_SYSTEM_CONTROL: the simulator is not the autopilot
CRASH_PREFIX = "CRASH: "


_MG_PER_MPS2 = 1000.0 / 9.80665
_GRAVITY_FRD_MG = (0, 0, round(-9.80665 * _MG_PER_MPS2))  # at rest: -1 g on the z axis

# In a value vector of DEBUG_FLOAT_ARRAY (time_usec, array_id, name[10], data[58]): where
# the name's characters and the data start.
DFA_NAME_LEN = 10
DFA_NAME = 2
DFA_DATA = DFA_NAME + DFA_NAME_LEN
N_DFA_VALUES = compiled.n_values("DEBUG_FLOAT_ARRAY")


def dfa_name_codes(name: str) -> FloatArray:
    """DEBUG_FLOAT_ARRAY's name[10] as values of a value vector (common.mavlink.compiled)."""
    return np.frombuffer(name.encode("ascii").ljust(DFA_NAME_LEN, b"\0"),
                         np.uint8).astype(np.float64)


STATE64_NAME = "STATE64"
_STATE64_NAME_CODES = dfa_name_codes(STATE64_NAME)
# STATE64's floats: the (hi, lo) pair of rigid-body state i at 2 i and 2 i + 1, then zeros up
# to DEBUG_FLOAT_ARRAY's capacity.
_STATE64_HI = slice(0, 2 * N_RIGID, 2)
_STATE64_LO = slice(1, 2 * N_RIGID, 2)

# Where each message's values sit in a step's value vector (common.mavlink.compiled).
V_STATE64 = 0
V_LPOS = V_STATE64 + N_DFA_VALUES
V_HSQ = V_LPOS + compiled.n_values("LOCAL_POSITION_NED")
V_SENSOR = V_HSQ + compiled.n_values("HIL_STATE_QUATERNION")
V_GPS = V_SENSOR + compiled.n_values("HIL_SENSOR")
N_STEP_VALUES = V_GPS + compiled.n_values("HIL_GPS")
STEP_BUF_BYTES = 5 * compiled.PACKET_MAX  # room for the step's packets
_T_STATE64 = compiled.TYPE_INDEX["DEBUG_FLOAT_ARRAY"]
_T_LPOS = compiled.TYPE_INDEX["LOCAL_POSITION_NED"]
_T_HSQ = compiled.TYPE_INDEX["HIL_STATE_QUATERNION"]
_T_SENSOR = compiled.TYPE_INDEX["HIL_SENSOR"]
_T_GPS = compiled.TYPE_INDEX["HIL_GPS"]

_quat = exact_twin(euler_to_quat_tuple)
_body_rates = exact_twin(euler_rates_to_body_rates)
_wrap_pi = exact_twin(wrap_pi)


@exact_twin
def dfa_head_into(v: FloatArray, v0: int, t_us: int, name_codes: FloatArray) -> None:
    """A DEBUG_FLOAT_ARRAY's time, array_id 0 and name (:func:`dfa_name_codes`) at
    ``v[v0:]``, its data zeroed: what STATE64 and the FC's log record share."""
    v[v0] = float(t_us)
    v[v0 + 1] = 0.0
    for k in range(DFA_NAME_LEN):
        v[v0 + DFA_NAME + k] = name_codes[k]
    for k in range(v0 + DFA_DATA, v0 + N_DFA_VALUES):
        v[k] = 0.0


@exact_twin
def _state_values_into(x: FloatArray, t_us: int, geo: FloatArray, v: FloatArray) -> None:
    """The values of a step's STATE64, LOCAL_POSITION_NED and HIL_STATE_QUATERNION at
    ``v[V_STATE64:]``, ``v[V_LPOS:]``, ``v[V_HSQ:]``: geodetic from ``geo``
    (LocalTangentPlane.geo), units on the wire 1e-7 deg, mm, cm/s, mG; integers rounded
    half to even, as Python's round."""
    phi, theta, psi = x[X_PHI], x[X_THETA], x[X_PSI]
    # euler_enu_to_euler_ned, then FLU -> FRD body rates (common.frames)
    qw, qx, qy, qz = _quat(phi, -theta, _wrap_pi(math.pi / 2.0 - psi))
    p, q, r = _body_rates(phi, theta, x[X_DPHI], x[X_DTHETA], x[X_DPSI])
    e, n, u = x[X_X], x[X_Y], x[X_Z]
    ve, vn, vd = x[X_DX], x[X_DY], -x[X_DZ]
    t = float(t_us)
    dfa_head_into(v, V_STATE64, t_us, _STATE64_NAME_CODES)
    data = V_STATE64 + DFA_DATA
    for i in range(N_RIGID):
        hi = float(np.float32(x[i]))  # beyond float32: inf, and the remainder nan or inf
        v[data + 2 * i] = hi
        v[data + 2 * i + 1] = x[i] - hi
    lpos = (float(t_us // 1000), n, e, -u, vn, ve, vd)
    for k in range(len(lpos)):
        v[V_LPOS + k] = lpos[k]
    speed = np.rint(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
    hsq = (t, qw, qx, qy, qz, p, -q, -r,
           np.rint((geo[GEO_LAT_DEG] + n * geo[GEO_DEG_PER_M_N]) * 1e7),
           np.rint((geo[GEO_LON_DEG] + e * geo[GEO_DEG_PER_M_E]) * 1e7),
           np.rint((geo[GEO_ALT_M] + u) * 1000.0),
           np.rint(vn * 100.0), np.rint(ve * 100.0), np.rint(vd * 100.0), speed, speed,
           float(_GRAVITY_FRD_MG[0]), float(_GRAVITY_FRD_MG[1]), float(_GRAVITY_FRD_MG[2]))
    for k in range(len(hsq)):
        v[V_HSQ + k] = hsq[k]


@exact_kernel
def _state_values(x: FloatArray, t_us: int, geo: FloatArray, v: FloatArray) -> None:
    _state_values_into(x, t_us, geo, v)


def state_fields(x: FloatArray, t_us: int, plane: LocalTangentPlane,
                 exact: bool = True) -> list[tuple[str, tuple[Any, ...]]]:
    """The messages of one state step for core state ``x`` at sim time ``t_us``, as (name,
    field values in wire order): STATE64 (if ``exact``), LOCAL_POSITION_NED,
    HIL_STATE_QUATERNION (which closes the step). WGS84 positions come from ``plane``
    (exact near home, and cheap). The numbers are the compiled step's
    (:func:`step_packets_into`), so both paths send the same. ValueError for a state that
    is not finite (the plant's crash check never lets one out)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if not np.isfinite(x[:N_RIGID]).all():
        raise ValueError("state_fields: a state that is not finite cannot be sent")
    v = np.empty(N_STEP_VALUES)
    _state_values(x, int(t_us), plane.geo, v)
    out = [("LOCAL_POSITION_NED", compiled.fields_from_values("LOCAL_POSITION_NED", v[V_LPOS:])),
           ("HIL_STATE_QUATERNION", compiled.fields_from_values("HIL_STATE_QUATERNION",
                                                                v[V_HSQ:]))]
    if exact:
        out.insert(0, ("DEBUG_FLOAT_ARRAY", compiled.fields_from_values("DEBUG_FLOAT_ARRAY",
                                                                        v[V_STATE64:])))
    return out


def state_messages(x: FloatArray, t_us: int, plane: LocalTangentPlane,
                   exact: bool = True) -> tuple[Any, ...]:
    """:func:`state_fields` as message objects."""
    return tuple(link.message_from_fields(name, flat)
                 for name, flat in state_fields(x, t_us, plane, exact))


def state_packets(sock: Any, x: FloatArray, t_us: int, plane: LocalTangentPlane,
                  exact: bool = True) -> bytes:
    """:func:`state_fields` packed by ``sock`` (a UdpLink) into one datagram, field by
    field (the plant frames its whole step at once: :func:`step_packets_into`)."""
    return b"".join(sock.pack_fields(name, flat)
                    for name, flat in state_fields(x, t_us, plane, exact))


@exact_twin
def _frame_state(out: Any, at: int, layout: Any, v: FloatArray, exact: bool, seq: int,
                 sysid: int, compid: int) -> int:
    if exact:
        at = compiled.frame_into(out, at, layout, _T_STATE64, v, V_STATE64, seq, sysid, compid)
        seq += 1
    if at >= 0:
        at = compiled.frame_into(out, at, layout, _T_LPOS, v, V_LPOS, seq, sysid, compid)
    if at >= 0:
        at = compiled.frame_into(out, at, layout, _T_HSQ, v, V_HSQ, seq + 1, sysid, compid)
    return at


@exact_twin
def _frame_sensors(out: Any, at: int, layout: Any, v: FloatArray, gps: FloatArray,
                   with_gps: bool, seq: int, sysid: int, compid: int) -> int:
    at = compiled.frame_into(out, at, layout, _T_SENSOR, v, V_SENSOR, seq, sysid, compid)
    if with_gps and at >= 0:
        at = compiled.frame_into(out, at, layout, _T_GPS, gps, 0, seq + 1, sysid, compid)
    return int(at)


@exact_kernel
def step_packets_into(out: Any, layout: Any, x: FloatArray, t_us: int, geo: FloatArray,
                      meas: FloatArray, gps: FloatArray, with_gps: bool, exact: bool,
                      sensor_last: bool, seq: int, sysid: int, compid: int,
                      v: FloatArray) -> int:
    """The plant's datagram of one state step, framed at ``out[0:]`` by
    :func:`common.mavlink.compiled.frame_into` (``v``: scratch of N_STEP_VALUES):
    HIL_SENSOR, the fix if ``with_gps`` (HIL_GPS values ``gps``, from
    :func:`common.hil_sensors.gps_values_into`), then the
    state messages (``sensor_last``: the state first), sequence numbers from ``seq`` on. The
    end offset, or -1 where a value does not fit its field (the caller packs field by field,
    which raises as pymavlink does) or a state that is not finite."""
    for i in range(N_RIGID):
        if not math.isfinite(x[i]):
            return -1
    _state_values_into(x, t_us, geo, v)
    sensor_values_into(meas, t_us, v, V_SENSOR)
    n_sensor = 2 if with_gps else 1
    n_state = 3 if exact else 2
    if sensor_last:
        at = _frame_state(out, 0, layout, v, exact, seq, sysid, compid)
        if at >= 0:
            at = _frame_sensors(out, at, layout, v, gps, with_gps, seq + n_state, sysid, compid)
        return int(at)
    at = _frame_sensors(out, 0, layout, v, gps, with_gps, seq, sysid, compid)
    if at >= 0:
        at = _frame_state(out, at, layout, v, exact, seq + n_sensor, sysid, compid)
    return int(at)


@exact_twin
def step_packets_framed(exact: bool, with_gps: bool) -> int:
    """How many packets :func:`step_packets_into` frames (kernels call it compiled; Python,
    as :func:`step_packet_count`)."""
    return (3 if exact else 2) + (2 if with_gps else 1)


step_packet_count = step_packets_framed.py_func


NO_FIX = np.zeros(compiled.n_values("HIL_GPS"))
"""The fix argument of a step without one."""


def exact_state(msg: Any) -> FloatArray:
    """The float64 state of a STATE64 record; ValueError if a value is not finite."""
    d = msg.data
    # Python floats: no numpy per element
    xs = [hi + lo for hi, lo in zip(d[_STATE64_HI], d[_STATE64_LO], strict=True)]
    if not all(map(math.isfinite, xs)):
        raise ValueError("STATE64 with a non-finite value")
    return np.array(xs)


def state_from_messages(hil: Any, lpos: Any | None, home: Home,
                        gyro: Any | None = None) -> FloatArray:
    """The 12 rigid-body states (ENU, Euler ZYX) from a HIL_STATE_QUATERNION and, when it
    belongs to the same step, its LOCAL_POSITION_NED; raises ValueError on a non-finite or
    degenerate field (the FC refuses such a sample rather than fly on it).

    ``gyro``: the step's HIL_SENSOR, whose gyro (FRD) gives the body rates instead of the
    state message's. PX4 never flies on HIL_STATE_QUATERNION's rates, and simulators differ
    in them: RotorPy 3.0 sends its FLU rates there unchanged (pitch and yaw rate of the
    wrong sign), while its HIL_SENSOR gyro is FRD as the interface says."""
    rates = (hil.rollspeed, hil.pitchspeed, hil.yawspeed) if gyro is None else \
        (gyro.xgyro, gyro.ygyro, gyro.zgyro)
    vals = [*hil.attitude_quaternion, *rates]
    if not all(math.isfinite(v) for v in vals):
        raise ValueError("HIL_STATE_QUATERNION with a non-finite attitude or rate")
    phi, theta, psi = quat_ned_to_euler_enu(hil.attitude_quaternion)
    if abs(math.cos(theta)) < 1e-6:
        raise ValueError("attitude at pitch +-90 deg: Euler rates undefined")
    p, q, r = body_rates_frd_to_flu(*rates)
    dphi, dtheta, dpsi = body_rates_to_euler_rates(phi, theta, p, q, r)
    x = np.zeros(N_RIGID)
    x[X_EULER] = phi, theta, psi
    x[X_EULER_RATE] = dphi, dtheta, dpsi
    if lpos is not None:
        pos = (lpos.x, lpos.y, lpos.z, lpos.vx, lpos.vy, lpos.vz)
        if not all(math.isfinite(v) for v in pos):
            raise ValueError("LOCAL_POSITION_NED with a non-finite field")
        x[X_POS] = lpos.y, lpos.x, -lpos.z
        x[X_VEL] = lpos.vy, lpos.vx, -lpos.vz
    else:
        from common.frames import geodetic_to_enu

        e, n, u = geodetic_to_enu(hil.lat * 1e-7, hil.lon * 1e-7, hil.alt * 1e-3, home)
        x[X_POS] = e, n, u
        x[X_VEL] = hil.vy * 0.01, hil.vx * 0.01, -hil.vz * 0.01
    return x


def crash_report(reason: str) -> Any:
    """The plant's crash report: STATUSTEXT, MAV_SEVERITY_EMERGENCY, ``CRASH: <reason>``."""
    return link.statustext(link.MAV_SEVERITY_EMERGENCY, CRASH_PREFIX + reason)


def crash_reason(msg: Any) -> str | None:
    """The reason a plant crash report gives (a STATUSTEXT from PLANT_COMPID, severity
    EMERGENCY, text starting ``CRASH: ``); None for any other message."""
    if msg.get_type() != "STATUSTEXT" or msg.get_srcComponent() != PLANT_COMPID or \
            msg.severity != link.MAV_SEVERITY_EMERGENCY:
        return None
    text = str(msg.text)
    return text[len(CRASH_PREFIX):] if text.startswith(CRASH_PREFIX) else None


DECODE_ERRORS = (ValueError, ZeroDivisionError)
"""What the state decoders raise for a sample the FC refuses."""


class StateAssembler:
    """The messages of one plant state step, paired by time stamp; and the plant's crash
    report, which belongs to the next step closed.

    Our plant's step ends with its HIL_STATE_QUATERNION. A simulator behind PX4's interface
    (``sensor_closes``) steps on HIL_SENSOR, as PX4's lockstep does: its sample closes the
    step, with the HIL_STATE_QUATERNION of the same time stamp (RotorPy sends it just
    before) as the truth; a sample without one (a simulator that sends the truth less often,
    or not at all) closes the step by itself, counted in ``unpaired``: the EKF flies it."""

    __slots__ = ("lpos", "state64", "crash", "sensor", "gps", "sensor_closes", "truth",
                 "unpaired")

    def __init__(self, sensor_closes: bool = False) -> None:
        self.lpos: Any = None
        self.state64: Any = None
        self.crash: str | None = None
        self.sensor: Any = None  # the step's HIL_SENSOR (common.hil_sensors)
        self.gps: list[Any] = []  # HIL_GPS fixes since the last step closed
        self.sensor_closes = sensor_closes
        self.truth: Any = None  # sensor_closes: the last HIL_STATE_QUATERNION
        self.unpaired = 0  # sensor_closes: samples without a state of their time stamp

    def take(self, msg: Any) -> Any | None:
        """Keep a step's LOCAL_POSITION_NED, STATE64, HIL_SENSOR, HIL_GPS or crash report;
        return the HIL_STATE_QUATERNION of a step that closes (then :meth:`parts`,
        :meth:`sensors` and :meth:`take_crash`; with ``sensor_closes``, the HIL_SENSOR itself
        when no state of its time came), None for anything else."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            if not self.sensor_closes:
                return msg
            self.truth = msg
            return None
        if kind == "LOCAL_POSITION_NED":
            self.lpos = msg
        elif kind == "HIL_SENSOR":
            self.sensor = msg
            if self.sensor_closes:
                truth = self.truth
                if truth is not None and truth.time_usec == msg.time_usec:
                    return truth
                self.unpaired += 1
                return msg  # a step without the truth: flown on the estimate only
        elif kind == "HIL_GPS":
            if len(self.gps) < 4:  # one per step is what a plant sends; more are dropped
                self.gps.append(msg)
        elif kind == "DEBUG_FLOAT_ARRAY" and msg.name == STATE64_NAME:
            self.state64 = msg
        elif kind == "STATUSTEXT":
            reason = crash_reason(msg)
            if reason is not None:
                self.crash = reason
        return None

    def take_crash(self) -> str | None:
        """The reason of the crash report kept for the step just closed (None: none came);
        forgotten."""
        reason, self.crash = self.crash, None
        return reason

    def parts(self, hil: Any) -> tuple[Any | None, Any | None]:
        """(STATE64, LOCAL_POSITION_NED) kept for the step ``hil`` closes (None: not of
        its time stamp); both are forgotten."""
        lpos = self.lpos if (self.lpos is not None
                             and self.lpos.time_boot_ms == hil.time_usec // 1000) else None
        exact = self.state64 if (self.state64 is not None
                                 and self.state64.time_usec == hil.time_usec) else None
        self.lpos = self.state64 = None
        return exact, lpos

    def sensors(self, hil: Any) -> tuple[Any | None, list[Any]]:
        """(HIL_SENSOR, HIL_GPS fixes) kept for the step ``hil`` closes (the HIL_SENSOR only
        if of its time stamp; the fixes carry their own validity time); both forgotten."""
        sensor = self.sensor if (self.sensor is not None
                                 and self.sensor.time_usec == hil.time_usec) else None
        gps, self.gps = self.gps, []
        self.sensor = None
        return sensor, gps

    def forget(self) -> None:
        self.lpos = self.state64 = None
        self.crash = None
        self.sensor = None
        self.gps = []

    def empty(self) -> bool:
        """Nothing of a step is kept (a whole step can be taken at once: :class:`PlantStep`)."""
        return self.lpos is None and self.state64 is None and self.crash is None and \
            self.sensor is None and not self.gps and self.truth is None


# --- our plant's step, decoded by one compiled call ------------------------------------------

# The plant's order (sensor_last off); a step without a fix has no HIL_GPS (its end is
# the HIL_SENSOR's).
_STEP_TYPES = (_T_SENSOR, _T_GPS, _T_STATE64, _T_LPOS, _T_HSQ)
_STEP_AT = (V_SENSOR, V_GPS, V_STATE64, V_LPOS, V_HSQ)
E_SENSOR, E_GPS, E_STATE64, E_LPOS, E_HSQ = range(5)  # each packet's end, in ``ends``
N_STEP_PACKETS = len(_STEP_TYPES)  # at most
LOG_ORDER = (E_STATE64, E_LPOS, E_SENSOR, E_GPS, E_HSQ)
"""The step's packets in the log's order (fc.vehicle.vehicle.Vehicle.on_plant's)."""


@exact_twin
def step_has_fix(ends: Any) -> bool:
    """The step whose packet ends :func:`parse_step_into` left in ``ends`` carried a HIL_GPS
    (without one, its end is the HIL_SENSOR's)."""
    return bool(ends[E_GPS] > ends[E_SENSOR])


@exact_kernel
def parse_step_into(data: Any, n: int, layout: Any, scratch: Any, v: FloatArray,
                    ends: Any, x12: FloatArray) -> int:
    """Our plant's datagram of a step without a crash report (HIL_SENSOR, HIL_GPS if a fix
    came, STATE64, LOCAL_POSITION_NED, HIL_STATE_QUATERNION, nothing else), parsed at once:
    the values at the V_* offsets of ``v``, each packet's end in ``ends`` (E_*), the state
    (STATE64's hi + lo, as :func:`exact_state`) in ``x12``; the step's time (us), or -1 for
    any other datagram, one whose messages are not of one time stamp (as
    :class:`StateAssembler` pairs them; a fix carries its own), or a state that is not
    finite. Those take the message path."""
    at = 0
    for i in range(N_STEP_PACKETS):
        end = compiled.unframe_into(data, at, n, layout, _STEP_TYPES[i], scratch, v, _STEP_AT[i])
        if end < 0 and i == E_GPS:
            end = at  # no fix (or no HIL_GPS: the next packet's type decides)
        if end < 0:
            return -1
        at = ends[i] = end
    if at != n:
        return -1
    for k in range(_STATE64_NAME_CODES.size):
        if v[V_STATE64 + DFA_NAME + k] != _STATE64_NAME_CODES[k]:
            return -1
    t = v[V_HSQ]
    if v[V_SENSOR] != t or v[V_STATE64] != t or v[V_LPOS] != float(np.int64(t) // 1000):
        return -1
    data = V_STATE64 + DFA_DATA
    for i in range(N_RIGID):
        x12[i] = v[data + 2 * i] + v[data + 2 * i + 1]
        if not math.isfinite(x12[i]):
            return -1
    return int(np.int64(t))


class PlantStep:
    """One state step of our plant, decoded by :func:`parse_step_into` instead of as its
    pymavlink messages: what the FC takes of them (fc.vehicle.vehicle.Vehicle.on_step).
    A receiver that wants the messages gets them (:meth:`messages`)."""

    __slots__ = ("data", "t_us", "x12", "values", "gps_at", "count")
    sensor_at = V_SENSOR  # where HIL_SENSOR's field values begin in ``values``

    def __init__(self, data: bytes, t_us: int, x12: FloatArray, values: FloatArray,
                 with_gps: bool) -> None:
        self.data = data
        self.t_us = t_us
        self.x12 = x12  # the exact state (STATE64)
        self.values = values  # the step's value vector (V_* offsets)
        self.gps_at = V_GPS if with_gps else -1  # HIL_GPS's values in ``values``; -1: none
        self.count = N_STEP_PACKETS - (0 if with_gps else 1)  # packets (the link's counters)

    def get_type(self) -> str:
        return "PLANT_STEP"  # not a MAVLink message: loops that look for one pass it by

    def messages(self) -> list[Any]:
        """The datagram's messages, as pymavlink parses them."""
        return link.parse_unsigned(self.data)

    @property
    def packets(self) -> StepPackets:
        """Its packets in the log's order (LOG_ORDER), cut when they are read: the FC logs
        them after its send."""
        return StepPackets(self.data)


class StepPackets:
    """A step datagram's packets in the log's order (LOG_ORDER), cut from it when iterated:
    each unsigned MAVLink 2 packet is its payload's length and PACKET_OVERHEAD bytes, and
    the last ends the datagram (parse_step_into has checked both)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def __iter__(self) -> Iterator[bytes]:
        d, over = self.data, compiled.PACKET_OVERHEAD
        cuts = [0]
        while cuts[-1] < len(d):
            cuts.append(cuts[-1] + d[cuts[-1] + 1] + over)
        packets = [d[a:b] for a, b in zip(cuts, cuts[1:], strict=False)]
        if len(packets) < N_STEP_PACKETS:
            packets.insert(E_GPS, b"")  # no fix
        return (packets[i] for i in LOG_ORDER if packets[i])


@exact_kernel
def parse_actuator_into(data: Any, n: int, layout: Any, scratch: Any, v: FloatArray) -> int:
    """A datagram of one HIL_ACTUATOR_CONTROLS, its values into ``v``: 1, or -1 for any
    other datagram (which the message path takes)."""
    end = compiled.unframe_into(data, 0, n, layout, _T_ACTUATOR, scratch, v, 0)
    return 1 if end == n else -1


class ActuatorControls:
    """The FC's HIL_ACTUATOR_CONTROLS as one compiled call decodes it for the plant
    (:class:`ActuatorDecoder`): the message's fields, not a pymavlink message."""

    __slots__ = ("time_usec", "flags", "controls", "mode")
    count = 1  # the packets it stands for (the link's counters)

    def __init__(self, values: list[float]) -> None:
        self.time_usec = int(values[0])
        self.flags = int(values[1])
        self.controls = values[2:2 + _N_CONTROLS]
        self.mode = int(values[2 + _N_CONTROLS])

    def get_type(self) -> str:
        return "HIL_ACTUATOR_CONTROLS"


class ActuatorDecoder:
    """Decodes a datagram of the FC's rotor commands into :class:`ActuatorControls` (None:
    not one), for the plant's link (common.mavlink's Codec calls it first)."""

    def __init__(self) -> None:
        self.scratch = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
        self.values = np.empty(N_ACTUATOR_VALUES)

    def __call__(self, data: bytes) -> ActuatorControls | None:
        if parse_actuator_into(np.frombuffer(data, dtype=np.uint8), len(data),
                               compiled.LAYOUT, self.scratch, self.values) < 0:
            return None
        return ActuatorControls(self.values.tolist())


def _zero_packet(name: str) -> bytes:
    """A packet of ``name`` with every field 0 (STATE64's name set), framed by the codec
    kernel: what the warm-ups decode."""
    v = np.zeros(compiled.n_values(name))
    if name == "DEBUG_FLOAT_ARRAY":
        v[DFA_NAME:DFA_DATA] = _STATE64_NAME_CODES
    out = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
    end = compiled.frame_one(out, compiled.LAYOUT, compiled.TYPE_INDEX[name], v, 0, 1,
                             PLANT_COMPID)
    return out[:end].tobytes()


def warm_plant_kernels() -> None:
    """Load (or compile) the plant's compiled step, both ways, as it calls them: a
    first-call JIT pause in its loop would look like a dead plant."""
    out = np.zeros(STEP_BUF_BYTES, dtype=np.uint8)
    step_packets_into(out, compiled.LAYOUT, np.zeros(16), 2000, LocalTangentPlane().geo,
                      new_measurement(), NO_FIX, False, True, False, 0, 1, PLANT_COMPID,
                      np.empty(N_STEP_VALUES))
    if ActuatorDecoder()(_zero_packet("HIL_ACTUATOR_CONTROLS")) is None:
        raise RuntimeError("warm_plant_kernels: the rotor commands do not read back")


def warm_fc_kernels() -> None:
    """Load (or compile) the FC's compiled step, both ways, as it calls them (only its
    own: the plant's kernels are the plant's)."""
    actuator_packet_into(np.zeros(compiled.PACKET_MAX, dtype=np.uint8), compiled.LAYOUT, 2000,
                         np.zeros(N_ROTORS), 1.0, True, True, 0, 1, 1,
                         np.empty(N_ACTUATOR_VALUES))
    step = b"".join(_zero_packet(name) for name in (
        "HIL_SENSOR", "DEBUG_FLOAT_ARRAY", "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"))
    if StepDecoder()(step) is None:
        raise RuntimeError("warm_fc_kernels: the plant's step does not read back")


class StepDecoder:
    """Decodes a datagram of our plant into a :class:`PlantStep` (None: not one), with its
    buffers kept from call to call (common.mavlink's Codec calls it first)."""

    def __init__(self) -> None:
        self.scratch = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
        self.ends = np.zeros(N_STEP_PACKETS, dtype=np.int64)

    def __call__(self, data: bytes) -> PlantStep | None:
        x12 = np.empty(N_RIGID)
        values = np.empty(N_STEP_VALUES)  # the step's own: a batch of steps is read at once
        ends = self.ends
        t_us = parse_step_into(np.frombuffer(data, dtype=np.uint8), len(data), compiled.LAYOUT,
                               self.scratch, values, ends, x12)
        return None if t_us < 0 else PlantStep(data, t_us, x12, values,
                                               step_has_fix.py_func(ends))


def step_state(hil: Any, exact: Any | None, lpos: Any | None, home: Home,
               gyro: Any | None = None) -> FloatArray:
    """The 12 states of one step: STATE64's exact values when it came, else the standard
    messages' (the body rates from ``gyro``'s HIL_SENSOR if given); raises one of
    DECODE_ERRORS for a sample to refuse."""
    if exact is not None:
        return exact_state(exact)
    return state_from_messages(hil, lpos, home, gyro)


_T_ACTUATOR = compiled.TYPE_INDEX["HIL_ACTUATOR_CONTROLS"]
N_ACTUATOR_VALUES = compiled.n_values("HIL_ACTUATOR_CONTROLS")


@exact_twin
def _actuator_values_into(t_us: int, omega_cmd_radps: FloatArray, omega_max_radps: float,
                          armed: bool, lockstep: bool, v: FloatArray) -> None:
    """HIL_ACTUATOR_CONTROLS' values in wire order (time_usec, flags, controls[16], mode):
    rotor commands normalised to omega / omega_max in controls[0..3]."""
    v[0] = float(t_us)
    v[1] = float(LOCKSTEP_FLAG) if lockstep else 0.0
    for k in range(_N_CONTROLS):
        v[2 + k] = omega_cmd_radps[k] / omega_max_radps if armed and k < N_ROTORS else 0.0
    v[2 + _N_CONTROLS] = float(ARMED_MODE_FLAG) if armed else 0.0


@exact_kernel
def _actuator_values(t_us: int, omega_cmd_radps: FloatArray, omega_max_radps: float,
                     armed: bool, lockstep: bool, v: FloatArray) -> None:
    _actuator_values_into(t_us, omega_cmd_radps, omega_max_radps, armed, lockstep, v)


@exact_kernel
def actuator_packet_into(out: Any, layout: Any, t_us: int, omega_cmd_radps: FloatArray,
                         omega_max_radps: float, armed: bool, lockstep: bool, seq: int,
                         sysid: int, compid: int, v: FloatArray) -> int:
    """The FC's HIL_ACTUATOR_CONTROLS framed at ``out[0:]`` (``v``: scratch of
    N_ACTUATOR_VALUES): the end offset, or -1 (a value that does not fit its field)."""
    _actuator_values_into(t_us, omega_cmd_radps, omega_max_radps, armed, lockstep, v)
    return int(compiled.frame_into(out, 0, layout, _T_ACTUATOR, v, 0, seq, sysid, compid))


def actuator_fields(t_us: int, omega_cmd_radps: FloatArray, omega_max_radps: float,
                    armed: bool, lockstep: bool) -> tuple[Any, ...]:
    """HIL_ACTUATOR_CONTROLS field values in wire order (time_usec, flags, controls[16],
    mode): rotor commands normalised to omega / omega_max in controls[0..3]; the numbers
    of the compiled packet (:func:`actuator_packet_into`)."""
    v = np.empty(N_ACTUATOR_VALUES)
    _actuator_values(int(t_us), np.ascontiguousarray(omega_cmd_radps, dtype=np.float64),
                     float(omega_max_radps), bool(armed), bool(lockstep), v)
    return compiled.fields_from_values("HIL_ACTUATOR_CONTROLS", v)


def actuator_message(t_us: int, omega_cmd_radps: FloatArray, omega_max_radps: float,
                     armed: bool, lockstep: bool) -> Any:
    """:func:`actuator_fields` as a message object."""
    return link.message_from_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(
        t_us, np.asarray(omega_cmd_radps, dtype=np.float64), omega_max_radps, armed, lockstep))


def rotor_commands(msg: Any, omega_max_radps: float) -> FloatArray:
    """Rotor speed commands (rad/s) from HIL_ACTUATOR_CONTROLS; disarmed or non-finite: 0."""
    if not (msg.mode & ARMED_MODE_FLAG):
        return np.zeros(N_ROTORS)
    return np.array([min(max(c, 0.0), 1.0) * omega_max_radps if math.isfinite(c) else 0.0
                     for c in msg.controls[:N_ROTORS]])
