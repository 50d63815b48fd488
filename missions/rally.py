"""Rally points (mission_type RALLY): safe places RTL may return to instead of home.

On the wire (MAVLink's mission protocol, as PX4 takes it) each rally point is one
MAV_CMD_NAV_RALLY_POINT item with x/y = latitude/longitude and z = altitude, in
GLOBAL_RELATIVE_ALT(_INT) (or an AMSL frame, converted with the home altitude on arrival).
PX4's RTL (RTL_TYPE 0) returns to the nearest of home and the rally points; so does ours.
The altitude is kept and reported; the FC's world is flat at home level, so the landing is
on the ground below the point. In a QGC `.plan` they are ``rallyPoints.points``:
``[[lat, lon, alt m relative to home], ...]``.
"""

from __future__ import annotations

import math

from missions.fence import latlon_error
from missions.model import MAV_FRAME_GLOBAL_RELATIVE_ALT, MissionItem
from missions.validate import ALT_RANGE_M

MAV_CMD_NAV_RALLY_POINT = 5100
RALLY_FRAMES = (MAV_FRAME_GLOBAL_RELATIVE_ALT, 6)
"""GLOBAL_RELATIVE_ALT and its _INT twin (AMSL frames arrive converted to these)."""
MAX_RALLY_POINTS = 100

RallyPoint = tuple[float, float, float]
"""(latitude deg, longitude deg, altitude m relative to home)."""


class RallyError(ValueError):
    """Rally points that cannot be used; ``field`` as missions.fence.FenceError's."""

    def __init__(self, message: str, index: int | None = None, field: str = "") -> None:
        super().__init__(message)
        self.index = index
        self.field = field


def rally_point_error(point: RallyPoint) -> tuple[str, str] | None:
    """(field, why) if ``point`` is not a usable rally point, else None."""
    lat, lon, alt = point
    bad = latlon_error("rally point", lat, lon)
    if bad is not None:
        return bad
    if not (math.isfinite(alt) and ALT_RANGE_M[0] <= alt <= ALT_RANGE_M[1]):
        return "z", (f"rally point altitude {alt} m must be finite and in "
                     f"[{ALT_RANGE_M[0]:g}, {ALT_RANGE_M[1]:g}] m")
    return None


def rally_item_error(item: MissionItem) -> tuple[str, str] | None:
    """(field, why) if one RALLY item cannot be taken, else None; the values named are the
    values received."""
    if item.command != MAV_CMD_NAV_RALLY_POINT:
        return "command", (f"command {item.command} is not a rally point (use "
                           f"{MAV_CMD_NAV_RALLY_POINT} NAV_RALLY_POINT)")
    if item.frame not in RALLY_FRAMES:
        return "frame", (f"frame {item.frame} not supported for a rally point (GLOBAL, "
                         "GLOBAL_INT, GLOBAL_RELATIVE_ALT or its _INT form)")
    return rally_point_error((item.lat_deg, item.lon_deg, item.alt_m))


def rally_from_items(items: tuple[MissionItem, ...] | list[MissionItem]
                     ) -> tuple[RallyPoint, ...]:
    """The rally points of RALLY ``items``; RallyError names the item at fault."""
    if len(items) > MAX_RALLY_POINTS:
        raise RallyError(f"{len(items)} rally points: at most {MAX_RALLY_POINTS}")
    points = []
    for i, item in enumerate(items):
        bad = rally_item_error(item)
        if bad is not None:
            raise RallyError(f"item {i}: {bad[1]}", i, bad[0])
        points.append((item.lat_deg, item.lon_deg, item.alt_m))
    return tuple(points)


def rally_to_items(points: tuple[RallyPoint, ...]) -> tuple[MissionItem, ...]:
    """The RALLY mission items of ``points`` (what a download sends)."""
    return tuple(MissionItem(MAV_CMD_NAV_RALLY_POINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0,
                             0.0, 0.0, lat, lon, alt) for lat, lon, alt in points)


def validate_rally(points: tuple[RallyPoint, ...]) -> None:
    """Raise RallyError naming the point ('rally point 2: ...') unless all are usable."""
    if len(points) > MAX_RALLY_POINTS:
        raise RallyError(f"{len(points)} rally points: at most {MAX_RALLY_POINTS}")
    for i, p in enumerate(points):
        bad = rally_point_error(p)
        if bad is not None:
            raise RallyError(f"rally point {i + 1}: {bad[1]}", i, bad[0])
