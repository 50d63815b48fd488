"""The FC's command handlers (fc.vehicle.commands), each on its own: a handler is a function of
a CommandContext, so a small fake vehicle (a real Flight and ParamRegistry, recorded texts,
messages, streams and mission starts) shows what it accepts, what it refuses with which
MAV_RESULT and reason, and what it changes. The wire (COMMAND_ACK to the sender, the
duplicate window) is tests/protocol/test_command_protocol.py's."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import (
    HOLD,
    LAND,
    MISSION,
    OFFBOARD,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    RTL,
    TAKEOFF,
)
from common.state_layout import N_STATE, X_Z
from fc.vehicle import commands
from fc.vehicle.flight import Flight, Source
from fc.vehicle.navigation import ORBIT
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services.params import Sender
from fc.vehicle.streams import DEFAULT_STREAMS

ACCEPTED = int(ml.MAV_RESULT_ACCEPTED)
DENIED = int(ml.MAV_RESULT_DENIED)
NOT_NOW = int(ml.MAV_RESULT_TEMPORARILY_REJECTED)
UNSUPPORTED = int(ml.MAV_RESULT_UNSUPPORTED)
WARNING = int(ml.MAV_SEVERITY_WARNING)
CUSTOM = float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
NAN7 = (math.nan,) * 7
HOME = Home()


@dataclass
class FakeStreams:
    """The streams a handler reaches: messages sent now, intervals set."""

    intervals: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_STREAMS))
    sent: list[str] = field(default_factory=list)

    def send(self, name: str) -> None:
        self.sent.append(name)

    def request(self, name: str, param2: float = 0.0) -> str | None:
        self.sent.append(name)
        return None

    def set_interval(self, name: str, interval_us: float) -> bool:
        if name not in self.intervals or not math.isfinite(interval_us):
            return False
        self.intervals[name] = interval_us * 1e-6
        return True

    def interval_us(self, name: str) -> float:
        return self.intervals[name] * 1e6


@dataclass
class FakeVehicle:
    """A CommandContext with a real Flight; what the handlers tell and send is kept."""

    registry: ParamRegistry = field(default_factory=ParamRegistry)
    streams: Any = field(default_factory=FakeStreams)
    home: Home = HOME
    wall_s: float = 10.0
    alive: bool = True
    texts: list[tuple[int, str]] = field(default_factory=list)
    sent: list[Any] = field(default_factory=list)
    starts: list[int | None] = field(default_factory=list)
    start_refusal: str | None = None
    flight: Flight = field(init=False)

    def __post_init__(self) -> None:
        self.flight = Flight(self.registry, self.home)
        self.flight.set_state(np.zeros(12), 1.0)

    def text(self, severity: int, text: str) -> None:
        self.texts.append((int(severity), text))

    def send(self, msg: Any) -> None:
        self.sent.append(msg)

    def plant_alive(self) -> bool:
        return self.alive

    def mission_start(self, first: int | None = None) -> str | None:
        self.starts.append(first)
        return self.start_refusal

    def arm(self, force: bool = False) -> str | None:
        return self.flight.arm(self.alive)

    def request_reboot(self) -> str | None:
        return "Reboot denied: armed" if self.flight.armed else None


def params(*given: float) -> tuple[float, ...]:
    """param1..param7: the ones given, then NaN."""
    return tuple(float(x) for x in given) + NAN7[len(given):]


def armed(alt_m: float | None = None) -> FakeVehicle:
    """A vehicle armed on the ground, or (``alt_m``) hovering at that height."""
    v = FakeVehicle()
    assert v.flight.arm(True) is None
    if alt_m is not None:
        x = np.zeros(N_STATE)
        x[X_Z] = alt_m
        v.flight.set_state(x[:12], 2.0)
        v.flight.tick()
        assert not v.flight.on_ground
    return v


def run(v: FakeVehicle, command: int, a: tuple[float, ...], frame: int | None = None) -> int:
    return commands.HANDLERS[command](v, a, frame)


def test_every_handler_is_a_named_module_function_in_the_one_table() -> None:
    for command, handler in commands.HANDLERS.items():
        assert getattr(commands, handler.__name__) is handler, command
    bound = commands.handlers(FakeVehicle())
    assert set(bound) == set(commands.HANDLERS)
    # Bound for the CommandService: (command, params, sender), the frame from the sender.
    v = armed(alt_m=5.0)
    sender = Sender(255, 190, None, 99)
    assert commands.handlers(v)[ml.MAV_CMD_DO_REPOSITION](
        ml.MAV_CMD_DO_REPOSITION, params(-1, 0, 0, math.nan, math.nan, math.nan, 10.0),
        sender) == DENIED
    assert "frame 99 not supported" in v.texts[-1][1]


# --- arm / disarm ----------------------------------------------------------------------------

def test_arm_disarm() -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM, params(1, 0)) == ACCEPTED
    assert v.flight.armed and v.texts == []
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM, params(0, 0)) == ACCEPTED
    assert not v.flight.armed


@pytest.mark.parametrize("p1", [0.5, 2.0, math.nan, math.inf])
def test_arm_disarm_refuses_a_param1_that_is_neither(p1: float) -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM, params(p1)) == DENIED
    assert v.texts == [(WARNING, f"Arm/disarm: param1 {p1!r} is neither 1 (arm) nor 0 "
                                 "(disarm)")]
    assert not v.flight.armed


def test_arm_is_refused_without_a_plant_and_disarm_in_the_air_without_force() -> None:
    v = FakeVehicle(alive=False)
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM, params(1)) == DENIED
    assert v.texts[-1] == (WARNING, "Arming denied: no state from the plant")
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM, params(0, 0)) == DENIED
    assert v.texts[-1] == (WARNING, "Disarm denied: in the air (use force)")
    assert v.flight.armed
    assert run(v, ml.MAV_CMD_COMPONENT_ARM_DISARM,
               params(0, commands.FORCE_DISARM_MAGIC)) == ACCEPTED
    assert not v.flight.armed


# --- take-off, land, RTL -----------------------------------------------------------------------

def test_takeoff_flies_to_the_altitude_asked_or_the_default() -> None:
    v = armed()
    assert run(v, ml.MAV_CMD_NAV_TAKEOFF, params()) == ACCEPTED
    assert v.flight.mode == TAKEOFF and v.flight.plan is not None
    assert v.flight.nav[0].pos_enu_m[2] == v.registry.get("MIS_TAKEOFF_ALT")
    v = armed()
    assert run(v, ml.MAV_CMD_NAV_TAKEOFF, params(0, 0, 0, 0, math.nan, math.nan, 7.0)) \
        == ACCEPTED
    assert v.flight.nav[0].pos_enu_m[2] == 7.0 and v.texts == []


@pytest.mark.parametrize(("a", "why"), [
    (params(0, 0, 0, 0, math.nan, math.nan, -3.0), "Takeoff denied: "),
    (params(0, 0, 0, 0, 91.0, 0.0, 5.0), "Takeoff denied: position (91.0, 0.0) is not a place"),
    (params(0, 0, 0, 0, math.inf, 0.0, 5.0), "Takeoff denied: position (inf, 0.0)"),
    (params(), "Takeoff denied: not armed")])
def test_takeoff_refusals(a: tuple[float, ...], why: str) -> None:
    v = FakeVehicle() if why.endswith("not armed") else armed()
    assert run(v, ml.MAV_CMD_NAV_TAKEOFF, a) == DENIED
    assert v.texts[-1][0] == WARNING and v.texts[-1][1].startswith(why)
    assert v.flight.mode == HOLD and v.flight.plan is None


@pytest.mark.parametrize(("command", "mode", "why"), [
    (ml.MAV_CMD_NAV_LAND, LAND, "Land denied: not armed"),
    (ml.MAV_CMD_NAV_RETURN_TO_LAUNCH, RTL, "RTL denied: not armed")])
def test_land_and_rtl(command: int, mode: tuple[int, int], why: str) -> None:
    v = FakeVehicle()
    assert run(v, command, params()) == DENIED
    assert v.texts == [(WARNING, why)] and v.flight.mode == HOLD
    v = armed(alt_m=5.0)
    assert run(v, command, params()) == ACCEPTED
    assert v.flight.mode == mode and v.flight.landing and v.texts == []


# --- modes -------------------------------------------------------------------------------------

@pytest.mark.parametrize(("sub", "mode"), [(TAKEOFF[1], TAKEOFF), (RTL[1], RTL),
                                           (LAND[1], LAND), (HOLD[1], HOLD)])
def test_set_mode_auto_sub_modes(sub: int, mode: tuple[int, int]) -> None:
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_DO_SET_MODE, params(CUSTOM, PX4_MAIN_AUTO, sub)) == ACCEPTED
    assert v.flight.mode == mode and v.texts == []


def test_set_mode_mission_starts_from_the_current_item() -> None:
    v = armed()
    assert run(v, ml.MAV_CMD_DO_SET_MODE, params(CUSTOM, PX4_MAIN_AUTO, MISSION[1])) == ACCEPTED
    assert v.starts == [None]  # None: the vehicle's current item
    v.start_refusal = "Mission denied: no mission uploaded"
    assert run(v, ml.MAV_CMD_DO_SET_MODE, params(CUSTOM, PX4_MAIN_AUTO, MISSION[1])) == DENIED
    assert v.texts == [(WARNING, "Mission denied: no mission uploaded")]


def test_set_mode_offboard_needs_a_recent_setpoint() -> None:
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_DO_SET_MODE, params(CUSTOM, PX4_MAIN_OFFBOARD, 0)) == DENIED
    assert v.texts == [(WARNING, "Offboard denied: no recent setpoint")]
    v.flight.set_offboard_target(np.array([0.0, 0.0, 5.0]), 0.0, v.wall_s)
    assert run(v, ml.MAV_CMD_DO_SET_MODE, params(CUSTOM, PX4_MAIN_OFFBOARD, 0)) == ACCEPTED
    assert v.flight.mode == OFFBOARD and v.flight.source is Source.OFFBOARD_SHAPED


@pytest.mark.parametrize(("a", "result", "why"), [
    (params(1.5, PX4_MAIN_AUTO, 4), DENIED, "Mode: (1.5, 4.0, 4.0) are not mode numbers"),
    (params(0, PX4_MAIN_AUTO, 4), UNSUPPORTED,
     "Mode: base_mode 0 without CUSTOM_MODE_ENABLED not supported"),
    (params(CUSTOM, PX4_MAIN_AUTO, 9), UNSUPPORTED, "Mode main 4 sub 9 not supported"),
    (params(CUSTOM, 2, 0), UNSUPPORTED, "Mode main 2 sub 0 not supported")])
def test_set_mode_refusals(a: tuple[float, ...], result: int, why: str) -> None:
    v = armed()
    assert run(v, ml.MAV_CMD_DO_SET_MODE, a) == result
    assert v.texts == [(WARNING, why)] and v.flight.mode == HOLD


def test_mission_start_from_an_item() -> None:
    v = armed()
    assert run(v, ml.MAV_CMD_MISSION_START, params(3)) == ACCEPTED
    assert run(v, ml.MAV_CMD_MISSION_START, params()) == ACCEPTED  # NaN: from the start
    assert v.starts == [3, 0] and v.texts == []
    assert run(v, ml.MAV_CMD_MISSION_START, params(2.5)) == DENIED
    assert v.texts == [(WARNING, "Mission start: first item 2.5 is not an item number")]
    assert v.starts == [3, 0]
    v.start_refusal = "Mission denied: not armed"
    assert run(v, ml.MAV_CMD_MISSION_START, params(0)) == DENIED
    assert v.texts[-1] == (WARNING, "Mission denied: not armed")


# --- guided navigation -------------------------------------------------------------------------

def test_reposition() -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_DO_REPOSITION, params(-1, 0, 0, math.nan, math.nan, math.nan,
                                                   HOME.alt_m + 5)) == NOT_NOW
    assert v.texts == [(WARNING, "Reposition denied: not armed")]
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_DO_REPOSITION, params(-1, 0, 0, math.nan, math.nan, math.nan,
                                                   HOME.alt_m - 5)) == DENIED
    assert v.texts[-1][1].startswith("Reposition denied: altitude")
    assert v.flight.source is Source.PLAN
    assert run(v, ml.MAV_CMD_DO_REPOSITION, params(-1, 0, 0, math.nan, math.nan, math.nan,
                                                   HOME.alt_m + 8)) == ACCEPTED
    assert v.flight.source is Source.GOTO and v.flight.mode == HOLD
    assert v.flight.goto is not None and v.flight.goto.pos_enu_m[2] == pytest.approx(8.0)


def test_orbit() -> None:
    orbit = params(5.0, 2.0, math.nan, 0, math.nan, math.nan, HOME.alt_m + 5)
    v = armed()  # on the ground
    assert run(v, ml.MAV_CMD_DO_ORBIT, orbit) == NOT_NOW
    assert v.texts == [(WARNING, "Orbit denied: not flying")]
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_DO_ORBIT, params(0.5, *orbit[1:])) == DENIED
    assert v.texts[-1][1].startswith("Orbit denied: radius 0.5 m")
    assert run(v, ml.MAV_CMD_DO_ORBIT, orbit) == ACCEPTED
    assert v.flight.mode == ORBIT and v.flight.nav[-1].radius_m == 5.0


def test_change_speed() -> None:
    v = armed(alt_m=5.0)
    assert run(v, ml.MAV_CMD_DO_CHANGE_SPEED, params(7, 3.0)) == DENIED
    assert v.texts[-1][1].startswith("Change speed denied: speed type 7")
    assert run(v, ml.MAV_CMD_DO_CHANGE_SPEED, params(1, 3.0)) == ACCEPTED  # nothing to change
    assert v.flight.goto is None and v.flight.source is Source.PLAN
    v.flight.shaped_target(np.array([20.0, 0.0, 5.0]), 0.0, 1.0)
    assert run(v, ml.MAV_CMD_DO_CHANGE_SPEED, params(1, 3.0)) == ACCEPTED
    assert v.flight.goto is not None and v.flight.goto.speed_mps == 3.0  # the same goto, faster


def test_loiter_unlimited() -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_NAV_LOITER_UNLIM, params()) == DENIED
    assert v.texts == [(WARNING, "Loiter denied: not armed")]
    v = armed(alt_m=5.0)
    v.flight.takeoff(10.0)
    assert run(v, ml.MAV_CMD_NAV_LOITER_UNLIM, params()) == ACCEPTED
    assert v.flight.mode == HOLD and v.flight.plan is None and v.texts == []


# --- messages and streams -----------------------------------------------------------------------

def test_request_message_sends_a_known_message_now() -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_REQUEST_MESSAGE, params(ml.MAVLINK_MSG_ID_HEARTBEAT)) == ACCEPTED
    assert v.streams.sent == ["HEARTBEAT"]
    for msg_id in (2.5, -1.0, 2.0**24, 60000.0):  # not an id, or one the FC does not send
        assert run(v, ml.MAV_CMD_REQUEST_MESSAGE, params(msg_id)) == UNSUPPORTED
    assert v.streams.sent == ["HEARTBEAT"] and v.texts == []


def test_set_message_interval() -> None:
    v = FakeVehicle()
    assert run(v, ml.MAV_CMD_SET_MESSAGE_INTERVAL,
               params(ml.MAVLINK_MSG_ID_HEARTBEAT, 500_000)) == ACCEPTED
    assert v.streams.intervals["HEARTBEAT"] == pytest.approx(0.5)
    assert run(v, ml.MAV_CMD_SET_MESSAGE_INTERVAL,
               params(ml.MAVLINK_MSG_ID_HEARTBEAT, math.inf)) == DENIED
    assert run(v, ml.MAV_CMD_SET_MESSAGE_INTERVAL, params(60000.0, 1000)) == UNSUPPORTED
    assert v.streams.intervals["HEARTBEAT"] == pytest.approx(0.5)


def test_get_message_interval_answers_with_a_message_interval() -> None:
    v = FakeVehicle()
    hb = ml.MAVLINK_MSG_ID_HEARTBEAT
    assert run(v, ml.MAV_CMD_GET_MESSAGE_INTERVAL, params(hb)) == ACCEPTED
    assert (v.sent[-1].message_id, v.sent[-1].interval_us) == (
        hb, int(v.streams.interval_us("HEARTBEAT")))
    assert run(v, ml.MAV_CMD_GET_MESSAGE_INTERVAL, params(60000.0)) == ACCEPTED
    assert (v.sent[-1].message_id, v.sent[-1].interval_us) == (60000, 0)  # not available
    assert run(v, ml.MAV_CMD_GET_MESSAGE_INTERVAL, params(70000.0)) == DENIED  # not a uint16
    assert len(v.sent) == 2


@pytest.mark.parametrize(("command", "name"), [
    (ml.MAV_CMD_GET_HOME_POSITION, "HOME_POSITION"),
    (ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, "AUTOPILOT_VERSION")])
def test_requests_of_one_message(command: int, name: str) -> None:
    v = FakeVehicle()
    assert run(v, command, params()) == ACCEPTED
    assert v.streams.sent == [name]
