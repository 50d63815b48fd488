"""Mission validation: is every item something the FC can fly, with finite, in-range numbers?

Readers call :func:`normalise_item` on what a file says (so the frame aliases other tools
write end up as one spelling) and then :func:`item_error` to say what is wrong with one
item; :func:`validate_mission` does the same for a whole mission built in code.
Angles are degrees, positions WGS84 degrees, altitudes metres relative to home.
"""

from __future__ import annotations

import dataclasses
import math

from missions.model import (
    MAV_CMD_CONDITION_YAW,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    NAV_COMMANDS,
    SUPPORTED_COMMANDS,
    MissionError,
    MissionItem,
)

MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
"""Same meaning as GLOBAL_RELATIVE_ALT (lat/lon as 1e-7 deg integers on the wire)."""
MAV_FRAME_GLOBAL_INT = 5
_AMSL_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)

POSITIONLESS_NAV_FRAMES = (MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT)
"""Frames of NAV_RETURN_TO_LAUNCH and NAV_LAND: MISSION (2), as MAVSDK and QGC write RTL,
and a NAV_LAND there lands where the vehicle is; or GLOBAL_RELATIVE_ALT (3)."""

LAT_RANGE_DEG = (-90.0, 90.0)
LON_RANGE_DEG = (-180.0, 180.0)
ALT_RANGE_M = (-1000.0, 10000.0)
"""Relative (item) or AMSL (home) altitude bounds: below the Dead Sea shore, above any hill."""

MAX_ITEMS = 65535
"""MISSION_COUNT carries a uint16."""

# Commands whose lat/lon/alt MAVLink leaves unused: readers drop whatever a file put there.
_NO_POSITION = frozenset({MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_CONDITION_YAW,
                          MAV_CMD_DO_CHANGE_SPEED})


def supported_list() -> str:
    """'16 NAV_WAYPOINT, 18 NAV_LOITER_TURNS, ...' for error messages."""
    return ", ".join(f"{c} {n}" for c, n in sorted(SUPPORTED_COMMANDS.items()))


def normalise_item(item: MissionItem) -> MissionItem:
    """The canonical form of an item read from a file.

    GLOBAL_RELATIVE_ALT_INT becomes GLOBAL_RELATIVE_ALT on NAV items. DO_/CONDITION_ items
    carry no position, so any frame other tools write for them (GLOBAL, RELATIVE_ALT, MISSION)
    becomes MISSION; an RTL in an AMSL frame becomes MISSION too. Their lat/lon/alt, those of
    RTL and of a NAV_LAND in MISSION (land where the vehicle is, lat/lon 0 on the wire)
    become NaN ("no position", as the model says) whatever placeholder the file held.
    Anything else is left for :func:`item_error` to judge.
    """
    frame, cmd = item.frame, item.command
    if cmd in NAV_COMMANDS and frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        frame = MAV_FRAME_GLOBAL_RELATIVE_ALT
    elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH and frame in _AMSL_FRAMES:
        frame = MAV_FRAME_MISSION  # no position, so no altitude datum to convert
    elif (cmd in SUPPORTED_COMMANDS and cmd not in NAV_COMMANDS
          and frame in (*_AMSL_FRAMES, MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)):
        frame = MAV_FRAME_MISSION
    if cmd in _NO_POSITION or (cmd == MAV_CMD_NAV_LAND and frame == MAV_FRAME_MISSION):
        return dataclasses.replace(item, frame=frame, lat_deg=math.nan, lon_deg=math.nan,
                                   alt_m=math.nan)
    return dataclasses.replace(item, frame=frame)


def _finite(label: str, value: float) -> str | None:
    if not math.isfinite(value):
        return f"{label} {value} must be a finite number"
    return None


def _in_range(label: str, value: float, lo: float, hi: float, unit: str = "") -> str | None:
    if not math.isfinite(value):
        return f"{label} {value} must be a finite number in [{lo:g}, {hi:g}]{unit}"
    if not (lo <= value <= hi):
        return f"{label} {value!r} out of range [{lo:g}, {hi:g}]{unit}"
    return None


def _one_of(label: str, value: float, allowed: tuple[float, ...], meaning: str) -> str | None:
    if value not in allowed:
        choices = ", ".join(f"{a:g}" for a in allowed)
        return f"{label} {value!r} must be one of {choices} ({meaning})"
    return None


def _position_error(item: MissionItem) -> str | None:
    here_ok = item.command in (MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_RETURN_TO_LAUNCH)
    lat_nan, lon_nan = math.isnan(item.lat_deg), math.isnan(item.lon_deg)
    if here_ok and lat_nan and lon_nan:
        pass  # NaN lat/lon: "where the vehicle is"
    elif here_ok and lat_nan != lon_nan:
        return ("latitude and longitude must both be numbers or both be NaN (= here), got "
                f"{item.lat_deg}, {item.lon_deg}")
    else:
        problem = (_in_range("latitude", item.lat_deg, *LAT_RANGE_DEG, " deg")
                   or _in_range("longitude", item.lon_deg, *LON_RANGE_DEG, " deg"))
        if problem:
            return problem
    if item.command == MAV_CMD_NAV_RETURN_TO_LAUNCH and math.isnan(item.alt_m):
        return None  # RTL flies at RTL_RETURN_ALT; the item's altitude is unused
    return _in_range("altitude", item.alt_m, *ALT_RANGE_M, " m (relative to home)")


def _nav_params_error(item: MissionItem) -> str | None:
    c = item.command
    if c == MAV_CMD_NAV_WAYPOINT:
        problem = (_in_range("param1 hold time", item.param1, 0.0, 3600.0, " s")
                   or _in_range("param2 acceptance radius", item.param2, 0.0, 1000.0, " m")
                   or _finite("param3 pass radius", item.param3))
        if problem:
            return problem
    elif c == MAV_CMD_NAV_LOITER_TURNS:
        if not (math.isfinite(item.param1) and item.param1 > 0):
            return f"param1 turns {item.param1!r} must be a finite number > 0"
        if not (math.isfinite(item.param3) and item.param3 != 0):
            return (f"param3 radius {item.param3!r} m must be finite and non-zero "
                    "(> 0 clockwise, < 0 counter-clockwise seen from above)")
        problem = _finite("param2 heading-required flag", item.param2)
        if problem:
            return problem
    elif c == MAV_CMD_NAV_TAKEOFF:
        if not (math.isfinite(item.alt_m) and item.alt_m > 0):
            return f"take-off altitude {item.alt_m!r} m must be a finite number > 0"
    if not math.isnan(item.param4) and not math.isfinite(item.param4):
        return f"param4 yaw {item.param4} must be a finite angle in deg, or NaN to keep the yaw"
    for label, value in (("param1", item.param1), ("param2", item.param2),
                         ("param3", item.param3)):
        if math.isinf(value):
            return f"{label} {value} must be finite"
    return None


def _do_params_error(item: MissionItem) -> str | None:
    if item.command == MAV_CMD_DO_CHANGE_SPEED:
        return (_one_of("param1 speed type", item.param1, (0.0, 1.0, 2.0, 3.0),
                        "0 airspeed, 1 ground speed, 2 climb, 3 descent")
                or (None if math.isfinite(item.param2) and item.param2 > 0 else
                    f"param2 speed {item.param2!r} m/s must be a finite number > 0")
                or _finite("param3 throttle", item.param3)
                or (f"param4 {item.param4} must be finite or NaN" if math.isinf(item.param4)
                    else None))
    # CONDITION_YAW
    return (_finite("param1 angle", item.param1)
            or _in_range("param2 rate", item.param2, 0.0, 3600.0, " deg/s (0 = default)")
            or _one_of("param3 direction", item.param3, (-1.0, 0.0, 1.0),
                       "-1 counter-clockwise, 0 shortest, 1 clockwise")
            or _one_of("param4", item.param4, (0.0, 1.0), "0 absolute angle, 1 relative"))


def item_error(item: MissionItem) -> str | None:
    """None if the FC can fly ``item``, else what is wrong and what is allowed (no location)."""
    if item.command not in SUPPORTED_COMMANDS:
        return f"unsupported command {item.command}; supported: {supported_list()}"
    if not isinstance(item.autocontinue, bool):
        return f"autocontinue {item.autocontinue!r} must be true or false"
    if item.command in (MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_LAND) \
            and item.frame == MAV_FRAME_MISSION:
        return _nav_params_error(item)  # no position: RTL goes home, LAND lands here
    if item.command in NAV_COMMANDS:
        if item.frame != MAV_FRAME_GLOBAL_RELATIVE_ALT:
            also = " or 2 (MISSION: no position)" if item.command == MAV_CMD_NAV_LAND else ""
            return (f"frame {item.frame} not supported; {item.name} needs "
                    f"{MAV_FRAME_GLOBAL_RELATIVE_ALT} (GLOBAL_RELATIVE_ALT: altitude above "
                    f"home){also}")
        return _position_error(item) or _nav_params_error(item)
    if item.frame != MAV_FRAME_MISSION:
        return (f"frame {item.frame} not supported; {item.name} needs "
                f"{MAV_FRAME_MISSION} (MISSION)")
    for label, value in (("latitude", item.lat_deg), ("longitude", item.lon_deg),
                         ("altitude", item.alt_m)):
        if math.isinf(value):  # unused, but written to files: NaN or a number
            return f"{label} {value} must be NaN (unused by {item.name}) or finite"
    return _do_params_error(item)


def describe(index: int, item: MissionItem) -> str:
    """'item 3 (NAV_WAYPOINT)': how errors name an item (its index is its sequence number)."""
    return f"item {index} ({item.name})"


def validate_mission(mission: tuple[MissionItem, ...]) -> None:
    """Raise MissionError unless every item of ``mission`` can be flown.

    The message names the first bad item, e.g.
    "item 3 (NAV_WAYPOINT): latitude 123.0 out of range [-90, 90] deg".
    """
    if len(mission) == 0:
        raise MissionError("mission is empty; add at least one item (e.g. NAV_TAKEOFF)")
    if len(mission) > MAX_ITEMS:
        raise MissionError(f"mission has {len(mission)} items; at most {MAX_ITEMS} allowed")
    for index, item in enumerate(mission):
        if not isinstance(item, MissionItem):
            raise MissionError(f"item {index}: {item!r} is not a MissionItem")
        problem = item_error(item)
        if problem is not None:
            raise MissionError(f"{describe(index, item)}: {problem}")


def home_error(home: tuple[float, float, float]) -> str | None:
    """None if ``home`` (lat deg, lon deg, alt m AMSL) is usable, else why not."""
    if len(home) != 3:
        return f"home must be (latitude, longitude, altitude), got {home!r}"
    lat, lon, alt = home
    return (_in_range("home latitude", lat, *LAT_RANGE_DEG, " deg")
            or _in_range("home longitude", lon, *LON_RANGE_DEG, " deg")
            or _in_range("home altitude", alt, *ALT_RANGE_M, " m AMSL"))
