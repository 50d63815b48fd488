"""The vehicle identifies as PX4 (HEARTBEAT autopilot MAV_AUTOPILOT_PX4, issue 15), so that
ground stations name its modes: pymavlink's ``mode_string_v10`` (what MAVProxy shows) names
every mode the FC flies, set through DO_SET_MODE as MAVProxy's ``mode NAME`` sends it
(pymavlink's ``px4_map``), and the name matches the FC's own table."""

from __future__ import annotations

import pytest
from pymavlink import mavutil  # the client's decoder, imported in the test only

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import MODE_NAMES, mode_name
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import MissionStore
from fc.vehicle.vehicle import build_vehicle

# pymavlink's names where PX4's ground stations say otherwise (PX4 calls AUTO.LOITER "Hold").
PYMAVLINK_NAME = {"HOLD": "LOITER"}


def _heartbeat(gcs: ml.MemoryLink) -> ml.MavMessage:
    beats = [m for m, _ in gcs.recv(0.0) if m.get_type() == "HEARTBEAT"]
    assert beats, "no HEARTBEAT"
    return beats[-1]


def test_heartbeat_says_px4_and_pymavlink_names_every_mode() -> None:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc)
    for mode, name in MODE_NAMES.items():
        v.flight.mode = mode
        v.streams.send("HEARTBEAT")
        hb = _heartbeat(gcs)
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert mavutil.mode_string_v10(hb) == PYMAVLINK_NAME.get(name, name), mode
        assert mode_name(mode) == name


@pytest.mark.parametrize(("name", "on_ground"), [
    ("LOITER", None), ("LAND", "Land denied: not armed"), ("RTL", "RTL denied: not armed")])
def test_the_mode_command_mavproxy_sends_for_a_px4_name_is_read_as_that_mode(
        name: str, on_ground: str | None) -> None:
    """``mode NAME`` in MAVProxy: DO_SET_MODE with pymavlink's px4_map triple. On the ground
    and disarmed the FC takes HOLD (its next HEARTBEAT named LOITER) and refuses LAND and
    RTL naming them (in flight they are flown: tests/process/test_mavproxy.py)."""
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc)
    base, main, sub = mavutil.px4_map[name]
    gcs.send(ml.command_long(1, 1, ml.MAV_CMD_DO_SET_MODE, (float(base), float(main),
                                                           float(sub))))
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, 1.0)
    got = [m for m, _ in gcs.recv(0.0)]
    acks = [int(m.result) for m in got if m.get_type() == "COMMAND_ACK"]
    if on_ground is None:
        assert acks == [ml.MAV_RESULT_ACCEPTED]
        v.streams.send("HEARTBEAT")
        assert mavutil.mode_string_v10(_heartbeat(gcs)) == name
    else:
        assert acks == [ml.MAV_RESULT_DENIED]
        assert on_ground in [str(m.text) for m in got if m.get_type() == "STATUSTEXT"]
