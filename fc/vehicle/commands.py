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

Each command has its own module-level handler, a function of :class:`CommandContext` (what
the handlers read of the vehicle and may change, nothing of the process), registered by
MAV_CMD in :data:`HANDLERS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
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
from fc.vehicle.services.command import Handler
from fc.vehicle.services.params import Sender
from fc.vehicle.standard_modes import mode_of_standard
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

    def arm(self, force: bool = False) -> str | None: ...

    def request_reboot(self) -> str | None: ...

    def mission_start(self, first: int | None = None) -> str | None: ...


CommandHandler = Callable[[CommandContext, Params, "int | None"], int]
"""A command's handler: (the vehicle, param1..param7, the COMMAND_INT frame or None) ->
MAV_RESULT."""


# --- answers -----------------------------------------------------------------------------

def accepted_or_denied(p: CommandContext, reason: str | None) -> int:
    """ACCEPTED if ``reason`` is None; else DENIED, the reason told just before the ACK."""
    if reason is None:
        return int(ml.MAV_RESULT_ACCEPTED)
    p.text(ml.MAV_SEVERITY_WARNING, reason)
    return int(ml.MAV_RESULT_DENIED)


def not_now(p: CommandContext, reason: str) -> int:
    """TEMPORARILY_REJECTED: the vehicle's state, not the command, is the obstacle (PX4
    answers a mode it cannot enter now so)."""
    p.text(ml.MAV_SEVERITY_WARNING, reason)
    return int(ml.MAV_RESULT_TEMPORARILY_REJECTED)


def unsupported(p: CommandContext, reason: str) -> int:
    p.text(ml.MAV_SEVERITY_WARNING, reason)
    return int(ml.MAV_RESULT_UNSUPPORTED)


# --- flight ------------------------------------------------------------------------------

def arm_disarm(p: CommandContext, a: Params, frame: int | None) -> int:
    """COMPONENT_ARM_DISARM: param1 1 arm, 0 disarm; param2 FORCE_DISARM_MAGIC disarms in
    the air, or arms past the checks a pilot may override (PX4's force arm)."""
    want = whole(a[0], 0, 1)
    if want is None:
        return accepted_or_denied(
            p, f"Arm/disarm: param1 {a[0]!r} is neither 1 (arm) nor 0 (disarm)")
    if want == 1:
        return accepted_or_denied(p, p.arm(force=a[1] == FORCE_DISARM_MAGIC))
    return accepted_or_denied(p, p.flight.disarm(force=a[1] == FORCE_DISARM_MAGIC))


def takeoff(p: CommandContext, a: Params, frame: int | None) -> int:
    """NAV_TAKEOFF: param7 the altitude above home (NaN: MIS_TAKEOFF_ALT); param5, param6
    must be a place or NaN (the take-off is straight up)."""
    # NaN means "default" (MAVLink); anything else must be a real altitude and place.
    spec = p.registry.spec("MIS_TAKEOFF_ALT")
    if not math.isnan(a[6]) and spec.check(a[6]) is not None:
        return accepted_or_denied(p, f"Takeoff denied: {spec.check(a[6])}")
    lat, lon = a[4], a[5]
    if (math.isfinite(lat) and abs(lat) > 90) or (math.isfinite(lon) and abs(lon) > 180) \
            or math.isinf(lat) or math.isinf(lon):
        return accepted_or_denied(p, f"Takeoff denied: position ({lat}, {lon}) is not a place")
    return accepted_or_denied(p, p.flight.takeoff(None if math.isnan(a[6]) else a[6]))


def land(p: CommandContext, a: Params, frame: int | None) -> int:
    """NAV_LAND: land where the vehicle is (the params are not used)."""
    return accepted_or_denied(p, p.flight.land())


def return_to_launch(p: CommandContext, a: Params, frame: int | None) -> int:
    """NAV_RETURN_TO_LAUNCH: home, or the nearest rally point (fc.vehicle.navigation)."""
    return accepted_or_denied(p, p.flight.rtl())


def _auto_hold(p: CommandContext) -> str | None:
    return navigation.hold(p.flight, p.registry)


def _auto_takeoff(p: CommandContext) -> str | None:
    return p.flight.takeoff()


def _auto_mission(p: CommandContext) -> str | None:
    return p.mission_start()


def _auto_rtl(p: CommandContext) -> str | None:
    return p.flight.rtl()


def _auto_land(p: CommandContext) -> str | None:
    return p.flight.land()


AUTO_SUB_MODES: dict[int, Callable[[CommandContext], str | None]] = {
    HOLD[1]: _auto_hold, TAKEOFF[1]: _auto_takeoff, MISSION[1]: _auto_mission,
    RTL[1]: _auto_rtl, LAND[1]: _auto_land}
"""PX4's AUTO sub-modes the FC flies, each entered by its function (None: entered)."""


def set_mode(p: CommandContext, a: Params, frame: int | None) -> int:
    """DO_SET_MODE: param1 base_mode (CUSTOM_MODE_ENABLED), param2 PX4 main mode, param3
    AUTO sub-mode (common.mavlink.modes)."""
    base, main, sub = whole(a[0], 0, 255), whole(a[1], 0, 255), whole(a[2], 0, 255)
    if base is None or main is None or sub is None:
        return accepted_or_denied(p, f"Mode: ({a[0]!r}, {a[1]!r}, {a[2]!r}) are not mode numbers")
    if not base & int(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
        return unsupported(p, f"Mode: base_mode {base} without CUSTOM_MODE_ENABLED not supported")
    if main == PX4_MAIN_OFFBOARD:
        return accepted_or_denied(p, p.flight.offboard(p.wall_s))
    if main == PX4_MAIN_AUTO and sub in AUTO_SUB_MODES:
        return accepted_or_denied(p, AUTO_SUB_MODES[sub](p))
    return unsupported(p, f"Mode main {main} sub {sub} not supported")


def set_standard_mode(p: CommandContext, a: Params, frame: int | None) -> int:
    """DO_SET_STANDARD_MODE: param1 a MAV_STANDARD_MODE, entered as DO_SET_MODE enters its
    PX4 mode (fc.vehicle.standard_modes has the table)."""
    standard = whole(a[0], 0, 255)
    mode = None if standard is None else mode_of_standard(standard)
    if mode is None:
        return unsupported(p, f"Standard mode {a[0]!r} not supported")
    main, sub = mode
    return set_mode(p, (float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub),
                        *a[3:]), frame)


def mission_start(p: CommandContext, a: Params, frame: int | None) -> int:
    """MISSION_START: param1 first_item (NaN or 0: from the start, as the spec's default);
    a MISSION_SET_CURRENT chooses the item a mode change to mission resumes from."""
    first = whole(a[0], 0, 65535) if math.isfinite(a[0]) else 0
    if first is None:
        p.text(ml.MAV_SEVERITY_WARNING, f"Mission start: first item {a[0]!r} is not an item number")
        return int(ml.MAV_RESULT_DENIED)
    return accepted_or_denied(p, p.mission_start(first))


# --- guided navigation (fc.vehicle.navigation) ---------------------------------------------

def reposition(p: CommandContext, a: Params, frame: int | None) -> int:
    """DO_REPOSITION: a goto (navigation.reposition); armed only."""
    if not p.flight.armed:
        return not_now(p, "Reposition denied: not armed")
    return accepted_or_denied(p, navigation.reposition(p.flight, p.registry, p.home, a, frame))


def orbit(p: CommandContext, a: Params, frame: int | None) -> int:
    """DO_ORBIT: an orbit (navigation.orbit); in the air only."""
    if not p.flight.armed or p.flight.on_ground:
        return not_now(p, "Orbit denied: not flying")
    return accepted_or_denied(p, navigation.orbit(p.flight, p.registry, p.home, a, frame))


def change_speed(p: CommandContext, a: Params, frame: int | None) -> int:
    """DO_CHANGE_SPEED: what is flown, replanned at the new speed (navigation.change_speed)."""
    return accepted_or_denied(p, navigation.change_speed(p.flight, p.registry, a))


def loiter_unlimited(p: CommandContext, a: Params, frame: int | None) -> int:
    """NAV_LOITER_UNLIM: hold (navigation.hold); armed only."""
    return accepted_or_denied(
        p, navigation.hold(p.flight, p.registry) if p.flight.armed else "Loiter denied: not armed")


def reboot_shutdown(p: CommandContext, a: Params, frame: int | None) -> int:
    """PREFLIGHT_REBOOT_SHUTDOWN: param1 1 reboots the autopilot (PX4 SITL restarts), on the
    ground only; 0 (do nothing to the autopilot) is accepted; shutdown and the bootloader
    are not supported. Parameters, mission, fence, rally points and logs are in the state
    directory and stay."""
    action = whole(a[0], 0, 3)
    if action == 0:
        return int(ml.MAV_RESULT_ACCEPTED)
    if action != 1:
        return unsupported(p, f"Reboot: param1 {a[0]!r} not supported (1: reboot)")
    return accepted_or_denied(p, p.request_reboot())


# --- messages and streams (fc.vehicle.streams) ---------------------------------------------

def _stream_of(msg_id: int | None) -> str | None:
    return None if msg_id is None else stream_name(msg_id)


def request_message(p: CommandContext, a: Params, frame: int | None) -> int:
    """REQUEST_MESSAGE: param1 the message id, sent now (param2 the AVAILABLE_MODES index,
    0 all); UNSUPPORTED for a message the FC does not send (COMPONENT_METADATA: QGC then
    moves on at once)."""
    name = _stream_of(whole(a[0], 0, MAX_MSG_ID))
    if name is None:
        return int(ml.MAV_RESULT_UNSUPPORTED)
    return accepted_or_denied(p, p.streams.request(name, a[1]))


def set_message_interval(p: CommandContext, a: Params, frame: int | None) -> int:
    """SET_MESSAGE_INTERVAL: param1 the message id, param2 the interval, us (-1 off, 0
    default); DENIED for an interval fc.vehicle.streams refuses."""
    name = _stream_of(whole(a[0], 0, MAX_MSG_ID))
    if name is None:
        return int(ml.MAV_RESULT_UNSUPPORTED)
    return int(ml.MAV_RESULT_ACCEPTED if p.streams.set_interval(name, a[1])
               else ml.MAV_RESULT_DENIED)


def get_message_interval(p: CommandContext, a: Params, frame: int | None) -> int:
    """GET_MESSAGE_INTERVAL: answered by a MESSAGE_INTERVAL (0: not available)."""
    # MESSAGE_INTERVAL.message_id is a uint16: a larger id cannot be answered.
    msg_id = whole(a[0], 0, ml.UINT16_MAX)
    if msg_id is None:
        return int(ml.MAV_RESULT_DENIED)
    name = stream_name(msg_id)
    if name is None or name not in p.streams.intervals:
        p.send(ml.message_interval(msg_id, 0))  # 0: not available
        return int(ml.MAV_RESULT_ACCEPTED)
    p.send(ml.message_interval(msg_id, p.streams.interval_us(name)))
    return int(ml.MAV_RESULT_ACCEPTED)


def get_home_position(p: CommandContext, a: Params, frame: int | None) -> int:
    """GET_HOME_POSITION: a HOME_POSITION now; DENIED until home is set."""
    return accepted_or_denied(p, p.streams.request("HOME_POSITION"))


def request_autopilot_capabilities(p: CommandContext, a: Params, frame: int | None) -> int:
    """REQUEST_AUTOPILOT_CAPABILITIES: an AUTOPILOT_VERSION now."""
    p.streams.send("AUTOPILOT_VERSION")
    return int(ml.MAV_RESULT_ACCEPTED)


HANDLERS: dict[int, CommandHandler] = {
    ml.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    ml.MAV_CMD_NAV_TAKEOFF: takeoff,
    ml.MAV_CMD_NAV_LAND: land,
    ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: return_to_launch,
    ml.MAV_CMD_DO_SET_MODE: set_mode,
    ml.MAV_CMD_DO_SET_STANDARD_MODE: set_standard_mode,
    ml.MAV_CMD_MISSION_START: mission_start,
    ml.MAV_CMD_REQUEST_MESSAGE: request_message,
    ml.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    ml.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    ml.MAV_CMD_GET_HOME_POSITION: get_home_position,
    ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_autopilot_capabilities,
    ml.MAV_CMD_DO_REPOSITION: reposition,
    ml.MAV_CMD_DO_ORBIT: orbit,
    ml.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    ml.MAV_CMD_NAV_LOITER_UNLIM: loiter_unlimited,
    ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: reboot_shutdown,
}
"""The commands the FC answers, by MAV_CMD; the rest are UNSUPPORTED (CommandService)."""


def handlers(p: CommandContext) -> dict[int, Handler]:
    """command id -> the CommandService's handler(command, params, sender) for vehicle ``p``."""
    return {command: _bind(p, handler) for command, handler in HANDLERS.items()}


def _bind(p: CommandContext, handler: CommandHandler) -> Handler:
    def bound(command: int, a: Params, sender: Sender) -> int:
        return handler(p, a, sender.frame)
    bound.__name__ = handler.__name__
    return bound
