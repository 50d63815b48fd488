"""Offboard setpoints, decoded into what fc.vehicle.flight.Flight flies: the three messages
MAVSDK's Offboard plugin and QGroundControl send.

- SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (1), LOCAL_OFFSET_NED (7), BODY_NED (8),
  BODY_OFFSET_NED (9) and BODY_FRD (12). As PX4 (``mavlink_receiver.cpp``): in LOCAL_NED the
  position is in the local frame; in LOCAL_OFFSET_NED it is an offset from the vehicle's
  position; in the three body frames the position (an offset from the vehicle), the velocity
  and the acceleration are in the vehicle's heading frame (forward, right, down: rotated by
  the current yaw, roll and pitch ignored) and the yaw is relative to the current heading.
- SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_INT (5, altitude AMSL) and
  GLOBAL_RELATIVE_ALT_INT (6, above home); the terrain frames are refused (no terrain data).
- SET_ATTITUDE_TARGET: a quaternion (NED to FRD) with thrust 0..1, or body rates (FRD) with
  thrust; rates given with an attitude are its feed-forward.

The type mask is honoured (POSITION_TARGET_TYPEMASK): position, velocity, acceleration
feed-forward, yaw and yaw rate in any combination; each group's three bits together. A
setpoint that cannot be flown gives the reason, with the value received, to tell the
operator; a non-finite field used by the mask drops the setpoint silently (MAVLink's "not
set"). NED/FRD on the wire, ENU/FLU inside (``common.frames``). Pure: no link, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from common.frames import Home, LocalTangentPlane, quat_ned_to_euler_enu, yaw_ned_to_enu

FloatArray = npt.NDArray[np.float64]
# SET_POSITION_TARGET_* type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_POS_BITS, _VEL_BITS, _ACC_BITS = 0b111, 0b111 << 3, 0b111 << 6
_FORCE_SET = 1 << 9
_YAW_IGNORE, _YAW_RATE_IGNORE = 1 << 10, 1 << 11
# SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK)
ATT_ROLL_RATE_IGNORE, ATT_PITCH_RATE_IGNORE, ATT_YAW_RATE_IGNORE = 1, 2, 4
ATT_THRUST_BODY_SET, ATT_THROTTLE_IGNORE, ATT_ATTITUDE_IGNORE = 32, 64, 128

FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED = 1, 7
FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD = 8, 9, 12
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT_INT = 5, 6, 11
LOCAL_FRAMES = {FRAME_LOCAL_NED: "LOCAL_NED", FRAME_LOCAL_OFFSET_NED: "LOCAL_OFFSET_NED",
                FRAME_BODY_NED: "BODY_NED", FRAME_BODY_OFFSET_NED: "BODY_OFFSET_NED",
                FRAME_BODY_FRD: "BODY_FRD"}
BODY_FRAMES = (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED, FRAME_BODY_FRD)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An offboard target, ENU: ``pos_enu_m`` (None: velocity or acceleration control),
    ``vel_enu_mps`` (with a position: its feed-forward), ``acc_enu_mps2`` (feed-forward; alone:
    acceleration control), ``yaw_rad`` (NaN: keep the yaw) and ``yaw_rate_radps``
    (counter-clockwise). Neither position, velocity nor acceleration: hold (zero velocity)."""

    pos_enu_m: FloatArray | None
    vel_enu_mps: FloatArray | None
    yaw_rad: float
    yaw_rate_radps: float
    acc_enu_mps2: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """SET_ATTITUDE_TARGET inside: ``euler_enu_rad`` (phi, theta, psi; None: rates only),
    ``rates_flu_radps`` (body p, q, r; ignored ones 0) and ``thrust`` (0..1)."""

    euler_enu_rad: tuple[float, float, float] | None
    rates_flu_radps: tuple[float, float, float]
    thrust: float


def _finite(*v: float) -> bool:
    return all(math.isfinite(x) for x in v)


def _groups(mask: int) -> tuple[bool, bool, bool] | str:
    """(position, velocity, acceleration) used, or why the mask cannot be flown."""
    if mask & _FORCE_SET:
        return f"Offboard: force setpoints not supported (type_mask {mask:#x}, bit FORCE_SET)"
    used = []
    for bits, what in ((_POS_BITS, "position"), (_VEL_BITS, "velocity"),
                       (_ACC_BITS, "acceleration")):
        part = mask & bits
        if part not in (0, bits):
            return (f"Offboard: type_mask {mask:#x} ignores part of the {what}: "
                    "x, y and z are given or ignored together")
        used.append(part == 0)
    return used[0], used[1], used[2]


def _heading_to_enu(f: float, r: float, d: float, yaw_enu_rad: float) -> FloatArray:
    """A forward-right-down vector in the heading frame (yaw ``yaw_enu_rad``) in ENU."""
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)  # forward = (c, s) in ENU, left = (-s, c)
    return np.array([f * c + r * s, f * s - r * c, -d])


def _ned_to_enu(n: float, e: float, d: float) -> FloatArray:
    return np.array([e, n, -d])


def _setpoint(mask: int, frame: int, p: tuple[float, float, float],
              v: tuple[float, float, float], a: tuple[float, float, float], yaw: float,
              yaw_rate: float, yaw_now: float, pos_now: FloatArray | None
              ) -> Setpoint | str | None:
    """The setpoint of local-frame (1, 7, 8, 9, 12) fields; NED/FRD in, ENU out."""
    groups = _groups(mask)
    if isinstance(groups, str):
        return groups
    use_pos, use_vel, use_acc = groups
    body = frame in BODY_FRAMES
    vec = (lambda x, y, z: _heading_to_enu(x, y, z, yaw_now)) if body else _ned_to_enu
    pos = vel = acc = None
    if use_pos:
        if not _finite(*p):
            return None
        pos = vec(*p)
        if frame != FRAME_LOCAL_NED:
            pos = pos + (pos_now if pos_now is not None else np.zeros(3))
    if use_vel:
        if not _finite(*v):
            return None
        vel = vec(*v)
    if use_acc:
        if not _finite(*a):
            return None
        acc = vec(*a)
    target_yaw = math.nan
    if not mask & _YAW_IGNORE and math.isfinite(yaw):
        target_yaw = yaw_now - yaw if body else yaw_ned_to_enu(yaw)
    elif pos is not None:
        target_yaw = yaw_now
    rate = 0.0
    if not mask & _YAW_RATE_IGNORE and math.isfinite(yaw_rate):
        rate = -float(yaw_rate)  # NED yaw rate (clockwise) -> ENU (counter-clockwise)
    return Setpoint(pos, vel, target_yaw, rate, acc)


def decode_setpoint(msg: Any, yaw_now_rad: float,
                    pos_now_enu_m: FloatArray | None = None) -> Setpoint | str | None:
    """The setpoint of a SET_POSITION_TARGET_LOCAL_NED ``msg``; a str: why it cannot be
    flown; None: a non-finite field the mask uses (dropped silently). ``yaw_now_rad`` and
    ``pos_now_enu_m``: the vehicle's (ENU), for the offset and body frames and for a
    position without a yaw (held)."""
    frame = int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES:
        names = ", ".join(f"{n} {k}" for k, n in LOCAL_FRAMES.items())
        return f"Offboard: frame {frame} not supported by SET_POSITION_TARGET_LOCAL_NED ({names})"
    return _setpoint(int(msg.type_mask), frame, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
                     (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate, yaw_now_rad,
                     pos_now_enu_m)


def decode_global_setpoint(msg: Any, yaw_now_rad: float, home: Home) -> Setpoint | str | None:
    """The setpoint of a SET_POSITION_TARGET_GLOBAL_INT ``msg`` (as :func:`decode_setpoint`):
    latitude and longitude in 1e-7 deg, altitude AMSL (frame 5) or above home (frame 6)."""
    frame = int(msg.coordinate_frame)
    mask = int(msg.type_mask)
    if frame == FRAME_GLOBAL_TERRAIN_ALT_INT:
        return (f"Offboard: frame {frame} (GLOBAL_TERRAIN_ALT_INT) not supported: "
                "no terrain data; use GLOBAL_INT 5 or GLOBAL_RELATIVE_ALT_INT 6")
    if frame not in (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT):
        return (f"Offboard: frame {frame} not supported by SET_POSITION_TARGET_GLOBAL_INT "
                "(GLOBAL_INT 5, GLOBAL_RELATIVE_ALT_INT 6)")
    pos_ned = (0.0, 0.0, 0.0)
    if not mask & _POS_BITS:
        lat, lon, alt = msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt)
        if not _finite(alt):
            return None
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return f"Offboard: latitude {lat:.7f} / longitude {lon:.7f} deg out of range"
        if frame == FRAME_GLOBAL_RELATIVE_ALT_INT:
            alt += home.alt_m
        e, n, u = LocalTangentPlane(home).to_enu(lat, lon, alt)
        if math.hypot(e, n) > 100_000.0:
            return (f"Offboard: position {lat:.7f}, {lon:.7f} is {math.hypot(e, n) / 1e3:.0f} km "
                    "from home (at most 100 km)")
        pos_ned = (n, e, -u)
    return _setpoint(mask, FRAME_LOCAL_NED, pos_ned, (msg.vx, msg.vy, msg.vz),
                     (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate, yaw_now_rad, None)


def decode_attitude_target(msg: Any) -> AttitudeSetpoint | str | None:
    """The setpoint of a SET_ATTITUDE_TARGET ``msg``; a str: why it cannot be flown; None: a
    non-finite field the mask uses (dropped silently)."""
    mask = int(msg.type_mask)
    if mask & ATT_THRUST_BODY_SET:
        return f"Offboard: thrust_body setpoints not supported (type_mask {mask:#x})"
    if mask & ATT_THROTTLE_IGNORE:
        return f"Offboard: SET_ATTITUDE_TARGET needs a thrust 0..1 (type_mask {mask:#x} ignores it)"
    thrust = float(msg.thrust)
    if not math.isfinite(thrust):
        return None
    if not 0.0 <= thrust <= 1.0:
        return f"Offboard: thrust {thrust:g} out of range 0..1"
    rates = []
    for bit, v in ((ATT_ROLL_RATE_IGNORE, msg.body_roll_rate),
                   (ATT_PITCH_RATE_IGNORE, msg.body_pitch_rate),
                   (ATT_YAW_RATE_IGNORE, msg.body_yaw_rate)):
        if mask & bit:
            rates.append(0.0)
        elif not math.isfinite(v):
            return None
        else:
            rates.append(float(v))
    p, q, r = rates[0], -rates[1], -rates[2]  # FRD -> FLU
    if mask & ATT_ATTITUDE_IGNORE:
        if mask & 0b111 == 0b111:
            return (f"Offboard: SET_ATTITUDE_TARGET type_mask {mask:#x} ignores the attitude "
                    "and every body rate")
        return AttitudeSetpoint(None, (p, q, r), thrust)
    qv = [float(c) for c in msg.q]
    if not _finite(*qv):
        return None
    norm = math.sqrt(sum(c * c for c in qv))
    if not 0.9 < norm < 1.1:
        return f"Offboard: attitude quaternion {qv} is not a unit quaternion (norm {norm:.3g})"
    euler = quat_ned_to_euler_enu([c / norm for c in qv])
    return AttitudeSetpoint((float(euler[0]), float(euler[1]), float(euler[2])), (p, q, r),
                            thrust)


def is_offboard_message(msg_type: str) -> bool:
    """Whether ``msg_type`` is one of the setpoints this module decodes."""
    return msg_type in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                        "SET_ATTITUDE_TARGET")


__all__ = ["AttitudeSetpoint", "Setpoint", "decode_attitude_target", "decode_global_setpoint",
           "decode_setpoint", "is_offboard_message"]
