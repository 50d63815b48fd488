"""The MAVLink standard modes protocol, FC side: the modes this vehicle flies, each with its
MAV_STANDARD_MODE and PX4's name, as AVAILABLE_MODES (by index, 1-based, or all), and the
mode flown now as CURRENT_MODE.

The mode set never changes while the FC runs, so AVAILABLE_MODES_MONITOR is never streamed
(the spec: "only emitted after the first change"); asked for, it says sequence 0. A mode
with no standard meaning (Hold: PX4's AUTO_LOITER, Offboard) is MAV_STANDARD_MODE_NON_STANDARD
with its name; QGroundControl builds its mode menu from these names.
"""

from __future__ import annotations

from dataclasses import dataclass

from common import mavlink as ml
from common.mavlink.modes import HOLD, LAND, MISSION, OFFBOARD, RTL, TAKEOFF, Mode


@dataclass(frozen=True, slots=True)
class AvailableMode:
    mode: Mode
    standard_mode: int  # MAV_STANDARD_MODE
    name: str  # as PX4 names it (AVAILABLE_MODES.mode_name)
    properties: int = 0  # MAV_MODE_PROPERTY bits


AVAILABLE: tuple[AvailableMode, ...] = (
    AvailableMode(HOLD, ml.MAV_STANDARD_MODE_NON_STANDARD, "Hold"),
    AvailableMode(TAKEOFF, ml.MAV_STANDARD_MODE_TAKEOFF, "Takeoff"),
    AvailableMode(MISSION, ml.MAV_STANDARD_MODE_MISSION, "Mission"),
    AvailableMode(RTL, ml.MAV_STANDARD_MODE_SAFE_RECOVERY, "Return"),
    AvailableMode(LAND, ml.MAV_STANDARD_MODE_LAND, "Land"),
    AvailableMode(OFFBOARD, ml.MAV_STANDARD_MODE_NON_STANDARD, "Offboard",
                  ml.MAV_MODE_PROPERTY_ADVANCED),
)
"""The modes the FC flies (fc.vehicle.commands.set_mode), in AVAILABLE_MODES index order."""

MODES_SEQ = 0
"""AVAILABLE_MODES_MONITOR.seq: the mode set as it has been since the FC started."""


def available_modes(index: int) -> list[ml.MavMessage] | None:
    """AVAILABLE_MODES for mode ``index`` (1..len(AVAILABLE)), or for every mode (0); None
    for an index the vehicle has no mode at."""
    if index == 0:
        return [_available(i) for i in range(1, len(AVAILABLE) + 1)]
    if not 1 <= index <= len(AVAILABLE):
        return None
    return [_available(index)]


def _available(index: int) -> ml.MavMessage:
    m = AVAILABLE[index - 1]
    return ml.message("AVAILABLE_MODES", number_modes=len(AVAILABLE), mode_index=index,
                      standard_mode=m.standard_mode, custom_mode=ml.px4_custom_mode(*m.mode),
                      properties=m.properties, mode_name=m.name)


def standard_mode_of(mode: Mode) -> int:
    """The MAV_STANDARD_MODE of a mode the FC flies (NON_STANDARD for the rest)."""
    return next((m.standard_mode for m in AVAILABLE if m.mode == mode),
                int(ml.MAV_STANDARD_MODE_NON_STANDARD))


def mode_of_standard(standard_mode: int) -> Mode | None:
    """The mode MAV_CMD_DO_SET_STANDARD_MODE enters for ``standard_mode``, None if none."""
    if standard_mode == ml.MAV_STANDARD_MODE_NON_STANDARD:
        return None
    return next((m.mode for m in AVAILABLE if m.standard_mode == standard_mode), None)


def current_mode(mode: Mode) -> ml.MavMessage:
    """CURRENT_MODE: the mode flown; the FC enters a mode at once or refuses it, so the
    intended mode is the mode flown."""
    custom = ml.px4_custom_mode(*mode)
    return ml.message("CURRENT_MODE", standard_mode=standard_mode_of(mode), custom_mode=custom,
                      intended_custom_mode=custom)


def modes_monitor() -> ml.MavMessage:
    return ml.message("AVAILABLE_MODES_MONITOR", seq=MODES_SEQ)
