"""The mission wire format, both sides of it: MISSION_ITEM_INT (or the float MISSION_ITEM)
<-> missions.model.MissionItem, used by the FC's mission service and by the ground
station's client.

No pymavlink here: :func:`item_fields` gives the field values of a MISSION_ITEM_INT by
name (the message factory of common.mavlink takes them as keywords), and
:func:`item_from_wire` reads any object with a message's attributes (duck-typed).

On the wire lat/lon are integers of 1e-7 degree; NaN lat/lon ("no position", "here")
travel as 0, and x = y = 0 (or INT32_MAX) comes back as NaN. Frame 6
(GLOBAL_RELATIVE_ALT_INT) is stored as 3; frames 0 and 5 (AMSL) become 3 when the home
altitude is known, as item 0 of a WPL 110 file (ArduPilot's home slot) arrives from
MAVProxy's ``wp load``.
"""

from __future__ import annotations

import math
from typing import Any

from missions.model import (
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from missions.validate import normalise_item

MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_INT = 5
AMSL_FRAMES = (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT)
"""Altitude above mean sea level: taken when the home altitude is known."""
ACCEPTED_FRAMES = (MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                   MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
INT32_MAX = 0x7FFFFFFF


def item_fields(item: MissionItem) -> dict[str, Any]:
    """The MISSION_ITEM_INT fields of ``item`` (frame, command, params (param1..4), x, y
    in 1e-7 deg, z in m, autocontinue); seq, targets, current and mission_type are the
    transfer's."""
    x = 0 if math.isnan(item.lat_deg) else int(round(item.lat_deg * 1e7))
    y = 0 if math.isnan(item.lon_deg) else int(round(item.lon_deg * 1e7))
    return {"frame": item.frame, "command": item.command,
            "params": (item.param1, item.param2, item.param3, item.param4),
            "x": x, "y": y, "z": item.alt_m, "autocontinue": int(item.autocontinue)}


def sent_position(msg: Any) -> str:
    """What a message's x, y said, as sent: 'x 0, y 0' (MISSION_ITEM_INT, 1e-7 deg) or
    'x nan, y 8.5' (float MISSION_ITEM, deg), for refusals that name the value received."""
    return f"x {msg.x}, y {msg.y}"


def position_unset(msg: Any) -> bool:
    """x = y = 0 (or INT32_MAX in either): the sender gave no position."""
    if msg.get_type() == "MISSION_ITEM":
        return float(msg.x) == 0.0 and float(msg.y) == 0.0
    return (msg.x == 0 and msg.y == 0) or INT32_MAX in (msg.x, msg.y)


def item_from_wire(msg: Any, home_alt_m: float | None = None,
                   raw_position: bool = False) -> MissionItem:
    """MISSION_ITEM_INT (or float MISSION_ITEM) -> MissionItem, frame 6 normalised to 3.

    x = y = 0 (or INT32_MAX) means "no position": lat/lon become NaN, unless
    ``raw_position`` (fence and rally items: every item is a place, and a refusal names the
    value sent). With ``home_alt_m``, frames GLOBAL and GLOBAL_INT (AMSL) become
    GLOBAL_RELATIVE_ALT (z - home_alt_m).
    """
    frame = int(msg.frame)
    z = float(msg.z)
    if frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        frame = MAV_FRAME_GLOBAL_RELATIVE_ALT
    elif frame in AMSL_FRAMES and home_alt_m is not None:
        frame, z = MAV_FRAME_GLOBAL_RELATIVE_ALT, z - home_alt_m
    if msg.get_type() == "MISSION_ITEM":
        lat, lon = float(msg.x), float(msg.y)
    else:
        lat, lon = msg.x / 1e7, msg.y / 1e7
    unset = not raw_position and position_unset(msg)
    if (frame == MAV_FRAME_MISSION and not raw_position) or unset:
        lat = lon = math.nan
    alt = math.nan if frame == MAV_FRAME_MISSION and not raw_position else z
    item = MissionItem(command=int(msg.command), frame=frame, param1=float(msg.param1),
                       param2=float(msg.param2), param3=float(msg.param3),
                       param4=float(msg.param4), lat_deg=lat, lon_deg=lon, alt_m=alt,
                       autocontinue=bool(msg.autocontinue))
    return item if raw_position else normalise_item(item)
