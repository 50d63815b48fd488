"""Command protocol: every COMMAND_LONG/COMMAND_INT acked, to its sender; client helpers."""

import math

import numpy as np
import pytest

from common import mavlink as ml
from common.errors import CommandRefused, GcsTimeout
from common.frames import Home, LocalTangentPlane
from common.hil import state_messages
from common.mavlink.modes import HOLD, OFFBOARD
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.vehicle import build_vehicle
from tests.protocol.test_fc_params import Vehicle


def _handlers(calls):
    def record(cmd, params, sender):
        calls.append((cmd, params, sender))
        return ml.MAV_RESULT_ACCEPTED

    def boom(cmd, params, sender):
        raise RuntimeError("handler bug")

    return {ml.MAV_CMD_COMPONENT_ARM_DISARM: record, ml.MAV_CMD_NAV_TAKEOFF: record,
            ml.MAV_CMD_DO_SET_MODE: record, ml.MAV_CMD_NAV_LAND: lambda c, p, s:
            ml.MAV_RESULT_TEMPORARILY_REJECTED, ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: boom,
            ml.MAV_CMD_MISSION_START: lambda c, p, s: "not a result"}


def test_client_commands_acked():
    calls = []
    with Vehicle(handlers=_handlers(calls)) as v:
        c = v.client()
        assert c.arm() == ml.MAV_RESULT_ACCEPTED
        assert c.takeoff(2.5) == ml.MAV_RESULT_ACCEPTED
        assert c.set_mode(ml.PX4_MAIN_AUTO, ml.PX4_AUTO_MISSION) == ml.MAV_RESULT_ACCEPTED
        arm, tko, mode = calls
        assert arm[1][0] == 1.0 and (arm[2].sysid, arm[2].compid) == (255, 190)
        assert tko[1][6] == 2.5 and math.isnan(tko[1][4])
        assert mode[1][:3] == (1.0, 4.0, 4.0)
        with pytest.raises(CommandRefused) as err:
            c.land()
        assert err.value.result == ml.MAV_RESULT_TEMPORARILY_REJECTED
        with pytest.raises(CommandRefused) as err:
            c.rtl()
        assert err.value.result == ml.MAV_RESULT_FAILED and v.svc.commands.handler_errors == 1
        with pytest.raises(CommandRefused) as err:
            c.mission_start()
        assert err.value.result == ml.MAV_RESULT_FAILED
        assert c.command_long(ml.MAV_CMD_DO_FLIGHTTERMINATION, require_accepted=False) == \
            ml.MAV_RESULT_UNSUPPORTED


def _direct(calls):
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    return FcMavlinkServices(fc, ParamRegistry(None), MissionStore(None),
                             handlers=_handlers(calls)), gcs


def test_ack_addressing_duplicates_and_command_int():
    calls = []
    svc, gcs = _direct(calls)
    from tests.protocol.test_mission_protocol import _from
    msg = _from(gcs, ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 0))
    svc.handle(msg, "gcs", 0.0)
    (ack, _), = gcs.recv(0.1)
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == \
        (ml.MAV_CMD_COMPONENT_ARM_DISARM, ml.MAV_RESULT_ACCEPTED, 255, 190)
    # A retransmission (confirmation 1) with the same params is acked again, not re-run.
    svc.handle(_from(gcs, ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 1)),
               "gcs", 0.5)
    assert len(calls) == 1 and len(gcs.recv(0.1)) == 1 and svc.commands.duplicates == 1
    # COMMAND_INT: lat/lon in degrees, frame passed on.
    svc.handle(_from(gcs, ml.command_int(1, 1, ml.MAV_CMD_NAV_TAKEOFF, 6, (0, 0, 0, math.nan),
                                         473977420, 85455940, 3.0)), "gcs", 1.0)
    cmd, params, sender = calls[-1]
    assert params[4] == pytest.approx(47.397742) and params[6] == 3.0 and sender.frame == 6
    assert gcs.recv(0.1)[0][0].result == ml.MAV_RESULT_ACCEPTED
    # Another system's command and another component's command are not answered.
    svc.handle(_from(gcs, ml.command_long(2, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,))), "g", 2)
    svc.handle(_from(gcs, ml.command_long(1, 100, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,))), "g", 2)
    assert gcs.recv(0.05) == [] and len(calls) == 2
    # Unknown command: UNSUPPORTED.
    svc.handle(_from(gcs, ml.command_long(0, 0, 31337)), "gcs", 3.0)
    assert gcs.recv(0.1)[0][0].result == ml.MAV_RESULT_UNSUPPORTED


def test_client_timeouts_are_typed():
    a, _b = ml.MemoryLink.pair(255, 190, 1, 1)
    from groundstation.gcs.client import MavClient
    c = MavClient(a)
    with pytest.raises(GcsTimeout):
        c.wait_heartbeat(0.1)
    with pytest.raises(GcsTimeout):
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=0.05, retries=1)
    hb = [m for m, _ in _b.recv(0.05) if m.get_type() == "HEARTBEAT"]
    assert hb and hb[0].type == ml.MAV_TYPE_GCS


# --- the real handlers, on the vehicle the process flies (fc.vehicle.vehicle) --------------

def _step(v, t_us, now_s):
    x = np.zeros(12)
    x[5] = 2.0
    for m in state_messages(x, t_us, LocalTangentPlane(v.home)):
        if v.on_plant(m, now_s):
            v.control_tick(now_s)


def _acks_and_texts(gcs):
    got = [m for m, _ in gcs.recv(0.0)]
    return ([int(m.result) for m in got if m.get_type() == "COMMAND_ACK"],
            [str(m.text) for m in got if m.get_type() == "STATUSTEXT"])


def test_offboard_through_the_vehicle_needs_a_setpoint_and_holds_when_they_stop():
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc)

    def command(cmd, *params, now_s):
        gcs.send(ml.command_long(1, 1, cmd, params))
        for msg, addr in fc.recv(0.0):
            v.on_gcs(msg, addr, now_s)
        return _acks_and_texts(gcs)

    _step(v, 2000, 100.0)
    assert command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, now_s=100.0)[0] == \
        [ml.MAV_RESULT_ACCEPTED]
    base = float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    acks, texts = command(ml.MAV_CMD_DO_SET_MODE, base, float(OFFBOARD[0]), now_s=100.1)
    assert acks == [ml.MAV_RESULT_DENIED] and "Offboard denied: no recent setpoint" in texts
    gcs.send(ml.set_position_target_local_ned(0, 1, 1, (0.0, 0.0, -2.0), 0.0))
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, 100.2)
    acks, _ = command(ml.MAV_CMD_DO_SET_MODE, base, float(OFFBOARD[0]), now_s=100.3)
    assert acks == [ml.MAV_RESULT_ACCEPTED] and v.flight.mode == OFFBOARD
    _step(v, 4000, 101.1)  # 0.9 s after the setpoint: within COM_OF_LOSS_T (1 s)
    assert v.flight.mode == OFFBOARD
    _step(v, 6000, 101.3)
    assert v.flight.mode == HOLD
    assert "Offboard setpoints lost: holding" in _acks_and_texts(gcs)[1]
