"""The mission model every part shares: a mission is an ordered tuple of items, as MAVLink has them.

Positions are WGS84 latitude/longitude in degrees and altitude in metres relative to home
(MAV_FRAME_GLOBAL_RELATIVE_ALT), or none at all for items in MAV_FRAME_MISSION (DO_* and
CONDITION_* commands). The sequence number of an item is its index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from common.frames import Home, enu_to_geodetic, geodetic_to_enu

# MAV_CMD ids of the items the FC flies (MAVLink common.xml).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_CONDITION_YAW = 115
MAV_CMD_DO_CHANGE_SPEED = 178

SUPPORTED_COMMANDS: dict[int, str] = {
    MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT",
    MAV_CMD_NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
    MAV_CMD_NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
    MAV_CMD_NAV_LAND: "NAV_LAND",
    MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
    MAV_CMD_CONDITION_YAW: "CONDITION_YAW",
    MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
}
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TURNS,
                          MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF})

# MAV_FRAME ids used by missions.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3


class MissionError(ValueError):
    """A mission (or mission file) that cannot be flown; the message names the item or place."""


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item, MAVLink-shaped (MISSION_ITEM_INT with lat/lon in degrees).

    param1..param4 keep the meaning MAV_CMD gives them (e.g. NAV_LOITER_TURNS: param1 turns,
    param3 radius in m, negative for counter-clockwise; param4 of NAV_* is yaw in degrees,
    NaN for "keep"). lat_deg/lon_deg/alt_m are NaN where the command has no position.
    """

    command: int
    frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    autocontinue: bool = True

    @property
    def name(self) -> str:
        return SUPPORTED_COMMANDS.get(self.command, f"MAV_CMD({self.command})")


Mission = tuple[MissionItem, ...]


# --- geofence (mission_type FENCE; MAVLink common.xml MAV_CMD_NAV_FENCE_*) -----------------

MAV_CMD_NAV_FENCE_RETURN_POINT = 5000
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004

FENCE_COMMANDS: dict[int, str] = {
    MAV_CMD_NAV_FENCE_RETURN_POINT: "NAV_FENCE_RETURN_POINT",
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: "NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: "NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: "NAV_FENCE_CIRCLE_INCLUSION",
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: "NAV_FENCE_CIRCLE_EXCLUSION",
}

LatLon = tuple[float, float]
"""(latitude deg, longitude deg), WGS84."""


@dataclass(frozen=True, slots=True)
class FencePolygon:
    """A simple (not self-intersecting) polygon: the vehicle must stay inside it
    (``inclusion``) or outside it. Vertices in order, the last joined to the first."""

    inclusion: bool
    vertices: tuple[LatLon, ...]

    @property
    def kind(self) -> str:
        return f"{'inclusion' if self.inclusion else 'exclusion'} polygon"


@dataclass(frozen=True, slots=True)
class FenceCircle:
    """A circle of ``radius_m`` m about ``center`` (lat deg, lon deg)."""

    inclusion: bool
    center: LatLon
    radius_m: float

    @property
    def kind(self) -> str:
        return f"{'inclusion' if self.inclusion else 'exclusion'} circle"


@dataclass(frozen=True, slots=True)
class Fence:
    """A geofence as the mission protocol's FENCE type carries it: polygons and circles,
    and an optional breach return point (lat deg, lon deg, alt m relative to home; stored
    and reported, not flown: RTL returns home). Empty: no fence zones."""

    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    return_point: tuple[float, float, float] | None = None

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles and self.return_point is None

    def zone_names(self) -> list[str]:
        """'inclusion polygon 1', 'exclusion circle 1', ...: polygons and circles each
        numbered from 1 in their order (the order of the .plan file's lists)."""
        return [f"{p.kind} {i + 1}" for i, p in enumerate(self.polygons)] + \
            [f"{c.kind} {i + 1}" for i, c in enumerate(self.circles)]


def moved(mission: Mission, from_home: tuple[float, float, float],
          to_home: tuple[float, float, float]) -> Mission:
    """``mission`` flown about ``to_home`` as it was planned about ``from_home`` (lat, lon
    deg, alt m): each position kept at the same east and north metres from home (WGS84, by
    pymap3d), heights above home unchanged. For a plan made at one place and flown by a
    vehicle whose home is elsewhere (a simulator's reference point)."""
    src, dst = Home(*from_home), Home(*to_home)
    out = []
    for item in mission:
        if math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg):
            e, n, _ = geodetic_to_enu(item.lat_deg, item.lon_deg, src.alt_m, src)
            lat, lon, _ = enu_to_geodetic(e, n, 0.0, dst)
            item = replace(item, lat_deg=lat, lon_deg=lon)
        out.append(item)
    return tuple(out)
