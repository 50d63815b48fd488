"""Mission items (WGS84, MAVLink commands) -> navigation items in local ENU for the planner."""

from __future__ import annotations

import math

from common.frames import Home, geodetic_to_enu
from fc.core.guidance import (
    NAV_LAND,
    NAV_LOITER,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SET_SPEED,
    SET_YAW,
    NavItem,
)
from missions.model import (
    MAV_CMD_CONDITION_YAW,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    Mission,
    MissionError,
    MissionItem,
)


def _yaw_enu(yaw_deg_ned: float) -> float:
    """MAVLink yaw (deg, clockwise from north) -> core yaw (rad, counter-clockwise from east).
    NaN stays NaN (keep the current yaw)."""
    if math.isnan(yaw_deg_ned):
        return math.nan
    return math.pi / 2.0 - math.radians(yaw_deg_ned)


def _pos(item: MissionItem, home: Home) -> tuple[float, float, float]:
    if math.isnan(item.lat_deg) or math.isnan(item.lon_deg):
        return (math.nan, math.nan, item.alt_m)
    e, n, _ = geodetic_to_enu(item.lat_deg, item.lon_deg, home.alt_m + item.alt_m, home)
    # Relative altitude: up is the item's altitude above home, not the ellipsoid's curvature.
    return (e, n, item.alt_m)


def nav_items(mission: Mission, home: Home) -> list[NavItem]:
    """The planner's items for ``mission`` (validated elsewhere); raises MissionError on a
    command the planner cannot fly."""
    out: list[NavItem] = []
    for seq, it in enumerate(mission):
        cmd = it.command
        if cmd == MAV_CMD_NAV_TAKEOFF:
            out.append(NavItem(NAV_TAKEOFF, (math.nan, math.nan, it.alt_m),
                               yaw_rad=_yaw_enu(it.param4), seq=seq))
        elif cmd == MAV_CMD_NAV_WAYPOINT:
            # param2: the item's acceptance radius (0: NAV_ACC_RAD, as PX4's navigator).
            out.append(NavItem(NAV_WAYPOINT, _pos(it, home), yaw_rad=_yaw_enu(it.param4),
                               hold_s=max(it.param1, 0.0), seq=seq,
                               acc_rad_m=it.param2 if it.param2 > 0.0 else 0.0))
        elif cmd == MAV_CMD_NAV_LOITER_TURNS:
            # param3 > 0: clockwise seen from above (MAVLink); param1 turns.
            out.append(NavItem(NAV_LOITER, _pos(it, home), radius_m=abs(it.param3),
                               turns=it.param1, clockwise=it.param3 > 0, seq=seq))
        elif cmd == MAV_CMD_NAV_LAND:
            out.append(NavItem(NAV_LAND, _pos(it, home), yaw_rad=_yaw_enu(it.param4), seq=seq))
        elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            out.append(NavItem(NAV_RTL, seq=seq))
        elif cmd == MAV_CMD_DO_CHANGE_SPEED:
            out.append(NavItem(SET_SPEED, speed_mps=it.param2, seq=seq))
        elif cmd == MAV_CMD_CONDITION_YAW:
            out.append(NavItem(SET_YAW, yaw_rad=_yaw_enu(it.param1), seq=seq))
        else:
            raise MissionError(f"item {seq}: command {it.name} cannot be flown")
    return out
