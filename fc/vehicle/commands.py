"""The FC's command handlers (COMMAND_LONG / COMMAND_INT -> MAV_RESULT), behind
fc.vehicle.services.command.CommandService, which acks every command and UNSUPPORTED for the rest.

Goto (DO_REPOSITION), orbit (DO_ORBIT), a speed change (DO_CHANGE_SPEED) and loiter
(NAV_LOITER_UNLIM) are fc.vehicle.navigation's; each is answered ACCEPTED once the vehicle
flies it, as PX4 answers them (none of them IN_PROGRESS there), DENIED with the reason for
a value it cannot fly, TEMPORARILY_REJECTED when the vehicle cannot now (disarmed, on the
ground for an orbit), as PX4's commander answers a mode it cannot enter.

Modes follow PX4's DO_SET_MODE encoding: param1 base_mode with CUSTOM_MODE_ENABLED,
param2 main mode, param3 AUTO sub-mode (common.mavlink.modes). A refusal is DENIED with
the reason as a STATUSTEXT just before the ACK.

The handlers see the vehicle through :class:`CommandContext`: what they read and what
they may change, nothing of the process.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import (
    HOLD,
    LAND,
    MISSION,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    RTL,
    TAKEOFF,
)
from fc.vehicle import navigation
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.streams import Streams, stream_name

FORCE_DISARM_MAGIC = 21196.0
Params = tuple[float, ...]
MAX_MSG_ID = 2**24 - 1


def whole(v: float, lo: int, hi: int) -> int | None:
    """``v`` as an integer in [lo, hi], or None if it is not one (NaN, inf, 2.5, out of range):
    a command whose integer field is none of these is refused, never guessed at."""
    if not math.isfinite(v) or v != int(v) or not lo <= v <= hi:
        return None
    return int(v)


class CommandContext(Protocol):
    """What the command handlers read and may change of a vehicle (fc.vehicle.vehicle)."""

    flight: Flight
    registry: ParamRegistry
    streams: Streams
    home: Home
    wall_s: float  # wall time of the message being handled (offboard setpoints' clock)

    def text(self, severity: int, text: str) -> None: ...

    def send(self, msg: Any) -> None: ...

    def plant_alive(self) -> bool: ...

    def mission_start(self, first: int | None = None) -> str | None: ...


def handlers(p: CommandContext) -> dict[int, Any]:
    """command id -> handler(command, params, sender) for vehicle ``p``."""
    f = p.flight

    def result(reason: str | None) -> int:
        if reason is None:
            return int(ml.MAV_RESULT_ACCEPTED)
        p.text(4, reason)
        return int(ml.MAV_RESULT_DENIED)

    def not_now(reason: str) -> int:
        # The vehicle's state, not the command, is the obstacle: PX4 answers a mode it
        # cannot enter now TEMPORARILY_REJECTED.
        p.text(4, reason)
        return int(ml.MAV_RESULT_TEMPORARILY_REJECTED)

    def arm(cmd: int, a: Params, s: Any) -> int:
        want = whole(a[0], 0, 1)
        if want is None:
            return result(f"Arm/disarm: param1 {a[0]!r} is neither 1 (arm) nor 0 (disarm)")
        if want == 1:
            return result(f.arm(p.plant_alive()))
        return result(f.disarm(force=a[1] == FORCE_DISARM_MAGIC))

    def takeoff(cmd: int, a: Params, s: Any) -> int:
        # NaN means "default" (MAVLink); anything else must be a real altitude and place.
        spec = p.registry.spec("MIS_TAKEOFF_ALT")
        if not math.isnan(a[6]) and spec.check(a[6]) is not None:
            return result(f"Takeoff denied: {spec.check(a[6])}")
        lat, lon = a[4], a[5]
        if (math.isfinite(lat) and abs(lat) > 90) or (math.isfinite(lon) and abs(lon) > 180) \
                or math.isinf(lat) or math.isinf(lon):
            return result(f"Takeoff denied: position ({lat}, {lon}) is not a place")
        return result(f.takeoff(None if math.isnan(a[6]) else a[6]))

    def set_mode(cmd: int, a: Params, s: Any) -> int:
        base, main, sub = whole(a[0], 0, 255), whole(a[1], 0, 255), whole(a[2], 0, 255)
        if base is None or main is None or sub is None:
            return result(f"Mode: ({a[0]!r}, {a[1]!r}, {a[2]!r}) are not mode numbers")
        if not base & int(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            p.text(4, f"Mode: base_mode {base} without CUSTOM_MODE_ENABLED not supported")
            return int(ml.MAV_RESULT_UNSUPPORTED)
        if main == PX4_MAIN_OFFBOARD:
            return result(f.offboard(p.wall_s))
        if main == PX4_MAIN_AUTO:
            actions = {HOLD[1]: lambda: navigation.hold(f, p.registry), TAKEOFF[1]: f.takeoff,
                       MISSION[1]: p.mission_start,
                       RTL[1]: f.rtl, LAND[1]: f.land}
            if sub in actions:
                return result(actions[sub]())
        p.text(4, f"Mode main {main} sub {sub} not supported")
        return int(ml.MAV_RESULT_UNSUPPORTED)

    def mission_start(cmd: int, a: Params, s: Any) -> int:
        # param1 first_item (0: from the start, as the spec's default); a MISSION_SET_CURRENT
        # chooses the item a mode change to mission resumes from.
        first = whole(a[0], 0, 65535) if math.isfinite(a[0]) else 0
        if first is None:
            p.text(4, f"Mission start: first item {a[0]!r} is not an item number")
            return int(ml.MAV_RESULT_DENIED)
        return result(p.mission_start(first))

    def request_message(cmd: int, a: Params, s: Any) -> int:
        msg_id = whole(a[0], 0, MAX_MSG_ID)
        name = None if msg_id is None else stream_name(msg_id)
        if name is None:
            return int(ml.MAV_RESULT_UNSUPPORTED)
        p.streams.send(name)
        return int(ml.MAV_RESULT_ACCEPTED)

    def set_interval(cmd: int, a: Params, s: Any) -> int:
        msg_id = whole(a[0], 0, MAX_MSG_ID)
        name = None if msg_id is None else stream_name(msg_id)
        if name is None:
            return int(ml.MAV_RESULT_UNSUPPORTED)
        return int(ml.MAV_RESULT_ACCEPTED if p.streams.set_interval(name, a[1])
                   else ml.MAV_RESULT_DENIED)

    def get_interval(cmd: int, a: Params, s: Any) -> int:
        # MESSAGE_INTERVAL.message_id is a uint16: a larger id cannot be answered.
        msg_id = whole(a[0], 0, ml.UINT16_MAX)
        name = None if msg_id is None else stream_name(msg_id)
        if msg_id is None:
            return int(ml.MAV_RESULT_DENIED)
        if name is None or name not in p.streams.intervals:
            p.send(ml.message_interval(msg_id, 0))  # 0: not available
            return int(ml.MAV_RESULT_ACCEPTED)
        p.send(ml.message_interval(msg_id, p.streams.interval_us(name)))
        return int(ml.MAV_RESULT_ACCEPTED)

    def send(name: str) -> Any:
        def h(cmd: int, a: Params, s: Any) -> int:
            p.streams.send(name)
            return int(ml.MAV_RESULT_ACCEPTED)
        return h

    return {
        ml.MAV_CMD_COMPONENT_ARM_DISARM: arm,
        ml.MAV_CMD_NAV_TAKEOFF: takeoff,
        ml.MAV_CMD_NAV_LAND: lambda c, a, s: result(f.land()),
        ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, a, s: result(f.rtl()),
        ml.MAV_CMD_DO_SET_MODE: set_mode,
        ml.MAV_CMD_MISSION_START: mission_start,
        ml.MAV_CMD_REQUEST_MESSAGE: request_message,
        ml.MAV_CMD_SET_MESSAGE_INTERVAL: set_interval,
        ml.MAV_CMD_GET_MESSAGE_INTERVAL: get_interval,
        ml.MAV_CMD_GET_HOME_POSITION: send("HOME_POSITION"),
        ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: send("AUTOPILOT_VERSION"),
        ml.MAV_CMD_DO_REPOSITION: lambda c, a, s: not_now("Reposition denied: not armed")
        if not f.armed else result(navigation.reposition(f, p.registry, p.home, a, s.frame)),
        ml.MAV_CMD_DO_ORBIT: lambda c, a, s: not_now("Orbit denied: not flying")
        if not f.armed or f.on_ground else result(
            navigation.orbit(f, p.registry, p.home, a, s.frame)),
        ml.MAV_CMD_DO_CHANGE_SPEED: lambda c, a, s: result(
            navigation.change_speed(f, p.registry, a)),
        ml.MAV_CMD_NAV_LOITER_UNLIM: lambda c, a, s: result(
            navigation.hold(f, p.registry) if f.armed else "Loiter denied: not armed"),
    }
