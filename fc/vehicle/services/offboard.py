"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) as MAVSDK's
Offboard sends it, decoded into what fc.vehicle.flight.Flight.set_offboard_target flies.

A position (+ yaw), or a velocity (+ yaw or yaw rate), chosen by type_mask; accelerations
are not flown. NED on the wire, ENU inside. Pure: no link, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from common import mavlink as ml
from common.frames import yaw_ned_to_enu

FloatArray = npt.NDArray[np.float64]
# SET_POSITION_TARGET_LOCAL_NED type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_POS_IGNORE, _VEL_IGNORE = 0b111, 0b111 << 3


@dataclass(frozen=True, slots=True)
class Setpoint:
    """An offboard target: ``pos_enu_m`` or ``vel_enu_mps`` (one may be None), ``yaw_rad``
    (ENU, NaN: keep the yaw) and ``yaw_rate_radps`` (ENU, counter-clockwise)."""

    pos_enu_m: FloatArray | None
    vel_enu_mps: FloatArray | None
    yaw_rad: float
    yaw_rate_radps: float


def decode_setpoint(msg: Any, yaw_now_rad: float) -> Setpoint | str | None:
    """The setpoint of ``msg``; a str: why it cannot be flown (to tell the operator);
    None: a non-finite field (dropped silently, as before). ``yaw_now_rad`` is held for a
    position without a yaw."""
    mask = int(msg.type_mask)
    if int(msg.coordinate_frame) != int(ml.MAV_FRAME_LOCAL_NED):
        return (f"Offboard: frame {msg.coordinate_frame} not supported "
                f"(only LOCAL_NED {int(ml.MAV_FRAME_LOCAL_NED)})")
    use_pos = (mask & _POS_IGNORE) == 0
    use_vel = (mask & _VEL_IGNORE) == 0
    if not use_pos and not use_vel:
        return f"Offboard: need a position or a velocity setpoint (type_mask {mask:#x})"
    pos = vel = None
    if use_pos:
        if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
            return None
        pos = np.array([msg.y, msg.x, -msg.z])
    if use_vel:
        if not all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.vz)):
            return None
        vel = np.array([msg.vy, msg.vx, -msg.vz])
    yaw = math.nan
    if not mask & ml.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(msg.yaw):
        yaw = yaw_ned_to_enu(msg.yaw)
    elif pos is not None:
        yaw = yaw_now_rad
    rate = 0.0
    if not mask & ml.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and math.isfinite(msg.yaw_rate):
        rate = -float(msg.yaw_rate)  # NED yaw rate (clockwise) -> ENU (counter-clockwise)
    return Setpoint(pos, vel, yaw, rate)
