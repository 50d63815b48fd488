"""Geofence validation and its mission-protocol form (mission_type FENCE items).

On the wire (MAVLink's mission protocol, as PX4 takes it) a fence is a list of items:
each polygon vertex is one MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION/_EXCLUSION item with
param1 = the vertex count of its polygon and x/y = lat/lon; a circle is one
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION/_EXCLUSION item with param1 = radius (m); an optional
MAV_CMD_NAV_FENCE_RETURN_POINT gives the breach return point. Altitudes of zone items are
not used (the ceiling is GF_MAX_VER_DIST). Frames: GLOBAL, GLOBAL_INT, GLOBAL_RELATIVE_ALT
or GLOBAL_RELATIVE_ALT_INT, as PX4 accepts.
"""

from __future__ import annotations

import math

from missions.model import (
    FENCE_COMMANDS,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_FENCE_RETURN_POINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    Fence,
    FenceCircle,
    FencePolygon,
    LatLon,
    MissionError,
    MissionItem,
)
from missions.validate import ALT_RANGE_M, LAT_RANGE_DEG, LON_RANGE_DEG

MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FENCE_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
                MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
POLYGON_COMMANDS = (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
CIRCLE_COMMANDS = (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
MAX_RADIUS_M = 100_000.0
MAX_VERTICES = 1000


class FenceError(MissionError):
    """A fence that cannot be used. ``index`` is the wire item at fault (None: the fence as a
    whole) and ``field`` what is wrong with it ("command", "frame", "param1", "x" (latitude),
    "y" (longitude), "z" or ""), so the FC can answer with the matching MAV_MISSION_RESULT."""

    def __init__(self, message: str, index: int | None = None, field: str = "") -> None:
        super().__init__(message)
        self.index = index
        self.field = field


def latlon_error(label: str, lat: float, lon: float) -> tuple[str, str] | None:
    """("x" or "y", why) if (lat, lon) deg is not a place, else None."""
    if not (math.isfinite(lat) and LAT_RANGE_DEG[0] <= lat <= LAT_RANGE_DEG[1]):
        return "x", f"{label} latitude {lat} must be finite and in [-90, 90] deg"
    if not (math.isfinite(lon) and LON_RANGE_DEG[0] <= lon <= LON_RANGE_DEG[1]):
        return "y", f"{label} longitude {lon} must be finite and in [-180, 180] deg"
    return None


def _segments_cross(a: LatLon, b: LatLon, c: LatLon, d: LatLon) -> bool:
    """Do segments ab and cd properly cross (or touch/overlap)? Orientation test."""
    def orient(p: LatLon, q: LatLon, r: LatLon) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on(p: LatLon, q: LatLon, r: LatLon) -> bool:  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and \
            min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return (d1 == 0 and on(c, d, a)) or (d2 == 0 and on(c, d, b)) or \
        (d3 == 0 and on(a, b, c)) or (d4 == 0 and on(a, b, d))


def polygon_error(vertices: tuple[LatLon, ...]) -> str | None:
    """Why ``vertices`` (lat, lon deg) is not a usable fence polygon, else None."""
    n = len(vertices)
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    if n > MAX_VERTICES:
        return f"a polygon has at most {MAX_VERTICES} vertices, got {n}"
    for i, (lat, lon) in enumerate(vertices):
        bad = latlon_error(f"vertex {i + 1}", lat, lon)
        if bad is not None:
            return bad[1]
    if len(set(vertices)) != n:
        return "two vertices are the same point"
    # Not self-intersecting (the point-in-polygon test assumes it): no two edges that are
    # not neighbours meet. Degrees are a fine plane for this at fence sizes.
    edges = [(vertices[i], vertices[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_cross(*edges[i], *edges[j]):
                return f"edges {i + 1} and {j + 1} cross: the polygon intersects itself"
    return None


def circle_error(circle: FenceCircle) -> tuple[str, str] | None:
    """(field, why) if ``circle`` cannot be used, else None."""
    bad = latlon_error("centre", *circle.center)
    if bad is not None:
        return bad
    r = circle.radius_m
    if not (math.isfinite(r) and 0.0 < r <= MAX_RADIUS_M):
        return "param1", f"radius {r} m must be > 0 and at most {MAX_RADIUS_M:g} m"
    return None


def validate_fence(fence: Fence) -> None:
    """Raise FenceError naming the zone ('inclusion polygon 2: ...') unless usable."""
    for i, poly in enumerate(fence.polygons):
        problem = polygon_error(tuple(poly.vertices))
        if problem is not None:
            raise FenceError(f"{poly.kind} {i + 1}: {problem}")
    for i, circle in enumerate(fence.circles):
        bad = circle_error(circle)
        if bad is not None:
            raise FenceError(f"{circle.kind} {i + 1}: {bad[1]}")
    if fence.return_point is not None:
        lat, lon, alt = fence.return_point
        bad = latlon_error("return point", lat, lon)
        if bad is not None:
            raise FenceError(bad[1])
        if not (math.isfinite(alt) and ALT_RANGE_M[0] <= alt <= ALT_RANGE_M[1]):
            raise FenceError(f"return point altitude {alt} m must be finite and in "
                             f"[{ALT_RANGE_M[0]:g}, {ALT_RANGE_M[1]:g}] m")


# --- wire items ----------------------------------------------------------------------------

def fence_to_items(fence: Fence) -> tuple[MissionItem, ...]:
    """The FENCE mission items of ``fence``: polygons, then circles, then the return point."""
    items: list[MissionItem] = []
    for poly in fence.polygons:
        cmd = POLYGON_COMMANDS[0 if poly.inclusion else 1]
        items.extend(MissionItem(cmd, MAV_FRAME_GLOBAL, float(len(poly.vertices)), 0.0, 0.0,
                                 0.0, lat, lon, 0.0) for lat, lon in poly.vertices)
    for c in fence.circles:
        cmd = CIRCLE_COMMANDS[0 if c.inclusion else 1]
        items.append(MissionItem(cmd, MAV_FRAME_GLOBAL, c.radius_m, 0.0, 0.0, 0.0,
                                 c.center[0], c.center[1], 0.0))
    if fence.return_point is not None:
        lat, lon, alt = fence.return_point
        items.append(MissionItem(MAV_CMD_NAV_FENCE_RETURN_POINT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 0.0, 0.0, 0.0, 0.0, lat, lon, alt))
    return tuple(items)


def is_no_circle(item: MissionItem) -> bool:
    """A circle item of radius 0: "no circle" (MAVSDK's way to send none)."""
    return item.command in CIRCLE_COMMANDS and item.param1 == 0.0


def no_circles(items: tuple[MissionItem, ...] | list[MissionItem]) -> int:
    """How many of ``items`` are zero-radius circles (left out of the fence kept)."""
    return sum(is_no_circle(item) for item in items)


def fence_item_error(item: MissionItem) -> tuple[str, str] | None:
    """(field, why) if one FENCE item cannot be taken on its own, else None."""
    if item.command in FENCE_COMMANDS and item.frame in FENCE_FRAMES and is_no_circle(item):
        return None
    if item.command not in FENCE_COMMANDS:
        names = ", ".join(f"{c} {n}" for c, n in sorted(FENCE_COMMANDS.items()))
        return "command", f"command {item.command} is not a fence item (use {names})"
    if item.frame not in FENCE_FRAMES:
        return "frame", f"frame {item.frame} not supported (GLOBAL, GLOBAL_INT or RELATIVE_ALT)"
    bad = latlon_error("position", item.lat_deg, item.lon_deg)
    if bad is not None:
        return bad
    if item.command in POLYGON_COMMANDS:
        n = item.param1
        if not (math.isfinite(n) and n == int(n) and 3 <= n <= MAX_VERTICES):
            return "param1", (f"vertex count (param1) {n} must be a whole number in "
                              f"[3, {MAX_VERTICES}]")
    elif item.command in CIRCLE_COMMANDS:
        r = item.param1
        if not (math.isfinite(r) and 0.0 < r <= MAX_RADIUS_M):
            return "param1", (f"radius (param1) {r} m must be > 0 and at most "
                              f"{MAX_RADIUS_M:g} m (0: no circle)")
    elif not (math.isfinite(item.alt_m) and ALT_RANGE_M[0] <= item.alt_m <= ALT_RANGE_M[1]):
        return "z", f"return point altitude {item.alt_m} m must be finite"
    return None


def fence_from_items(items: tuple[MissionItem, ...] | list[MissionItem]) -> Fence:
    """The Fence that FENCE ``items`` describe; FenceError names the item at fault."""
    polygons: list[FencePolygon] = []
    circles: list[FenceCircle] = []
    ret: tuple[float, float, float] | None = None
    i = 0
    while i < len(items):
        item = items[i]
        bad = fence_item_error(item)
        if bad is not None:
            raise FenceError(f"item {i}: {bad[1]}", i, bad[0])
        if item.command in POLYGON_COMMANDS:
            n = int(item.param1)
            group = items[i:i + n]
            for k, v in enumerate(group):
                if v.command != item.command or v.param1 != item.param1:
                    raise FenceError(f"item {i + k}: polygon of {n} vertices starting at item "
                                     f"{i} ends after {k} (command {v.command}, vertex count "
                                     f"{v.param1:g})", i + k, "param1")
                bad = fence_item_error(v)
                if bad is not None:
                    raise FenceError(f"item {i + k}: {bad[1]}", i + k, bad[0])
            if len(group) < n:
                raise FenceError(f"item {i}: polygon of {n} vertices has only {len(group)}",
                                 i, "param1")
            vertices = tuple((v.lat_deg, v.lon_deg) for v in group)
            poly = FencePolygon(item.command == POLYGON_COMMANDS[0], vertices)
            problem = polygon_error(vertices)
            if problem is not None:
                raise FenceError(f"items {i}..{i + n - 1} ({poly.kind}): {problem}", i)
            polygons.append(poly)
            i += n
            continue
        if is_no_circle(item):
            pass
        elif item.command in CIRCLE_COMMANDS:
            circles.append(FenceCircle(item.command == CIRCLE_COMMANDS[0],
                                       (item.lat_deg, item.lon_deg), item.param1))
        else:
            if ret is not None:
                raise FenceError(f"item {i}: a second return point", i)
            ret = (item.lat_deg, item.lon_deg, item.alt_m)
        i += 1
    return Fence(tuple(polygons), tuple(circles), ret)
