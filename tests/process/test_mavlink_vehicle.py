"""Protocol completeness of the real FC process (issue 5): every command acked (UNSUPPORTED
for the rest, COMMAND_INT too), streams adjustable and requestable, BATTERY_STATUS and
honest SYS_STATUS bits, partial mission lists, MISSION_SET_CURRENT, rally refused."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from common.errors import MissionRefused
from missions import mission_path, read_mission_file
from tests.sitl_helpers import Vehicle

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("kernels_warm")]


def count(c, name: str, seconds: float) -> int:  # type: ignore[no-untyped-def]
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            c.wait_for(lambda m: m.get_type() == name, end - time.monotonic(), name)
            n += 1
        except Exception:
            break
    return n


def test_commands_streams_battery_and_mission_lists(tmp_path: Path) -> None:
    with Vehicle(tmp_path, paused=False) as veh:
        c, link = veh.client, veh.gcs
        # Commands: unknown ones UNSUPPORTED, over COMMAND_LONG and COMMAND_INT.
        assert c.command_long(ml.MAV_CMD_DO_FLIGHTTERMINATION, (1,), require_accepted=False) \
            == ml.MAV_RESULT_UNSUPPORTED
        link.send(ml.command_int(1, 1, ml.MAV_CMD_DO_SET_ROI_LOCATION, 6, (0, 0, 0, 0), 0, 0, 2))
        ack = c.wait_for(lambda m: m.get_type() == "COMMAND_ACK"
                         and m.command == ml.MAV_CMD_DO_SET_ROI_LOCATION, 3, "ACK")
        assert ack.result == ml.MAV_RESULT_UNSUPPORTED
        link.send(ml.command_int(1, 1, ml.MAV_CMD_GET_HOME_POSITION, 0))
        c.wait_for(lambda m: m.get_type() == "HOME_POSITION", 3, "HOME_POSITION")
        # DO_SET_MODE without CUSTOM_MODE_ENABLED: not PX4's encoding, UNSUPPORTED.
        assert c.command_long(ml.MAV_CMD_DO_SET_MODE, (0, 4, 3), require_accepted=False) == \
            ml.MAV_RESULT_UNSUPPORTED
        # Streams: BATTERY_STATUS at 1 Hz by default, 10 Hz when asked, off with -1.
        bat_id = ml.message_id("BATTERY_STATUS")
        b = c.wait_for(lambda m: m.get_type() == "BATTERY_STATUS", 3, "BATTERY_STATUS")
        assert 13.0 < b.voltages[0] / 1000 < 17.0 and 0 <= b.battery_remaining <= 100
        c.command_long(ml.MAV_CMD_SET_MESSAGE_INTERVAL, (bat_id, 100_000))
        assert count(c, "BATTERY_STATUS", 1.0) >= 7
        # The answer comes before the ACK: send and wait for the message itself.
        link.send(ml.command_long(1, 1, ml.MAV_CMD_GET_MESSAGE_INTERVAL, (bat_id,)))
        iv = c.wait_for(lambda m: m.get_type() == "MESSAGE_INTERVAL", 3, "MESSAGE_INTERVAL")
        assert iv.interval_us == 100_000
        c.command_long(ml.MAV_CMD_SET_MESSAGE_INTERVAL, (bat_id, -1))
        time.sleep(0.2)
        assert count(c, "BATTERY_STATUS", 1.5) == 0
        assert c.command_long(ml.MAV_CMD_REQUEST_MESSAGE, (ml.message_id("RAW_IMU"),),
                              require_accepted=False) == ml.MAV_RESULT_UNSUPPORTED
        link.send(ml.request_message(1, 1, bat_id))  # one, on request
        c.wait_for(lambda m: m.get_type() == "BATTERY_STATUS", 2, "requested BATTERY_STATUS")
        for name in ("EXTENDED_SYS_STATE", "GPS_RAW_INT", "AUTOPILOT_VERSION"):
            link.send(ml.request_message(1, 1, ml.message_id(name)))
            c.wait_for(lambda m, n=name: m.get_type() == n, 2, name)
        st = c.wait_for(lambda m: m.get_type() == "SYS_STATUS", 3, "SYS_STATUS")
        # Every sensor the plant sends (HIL_SENSOR, HIL_GPS) is present and healthy, and
        # the magnetometer is among them (issue 13).
        for bit in (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO, ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                    ml.MAV_SYS_STATUS_SENSOR_3D_MAG, ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                    ml.MAV_SYS_STATUS_SENSOR_GPS):
            assert st.onboard_control_sensors_present & bit, bit
            assert st.onboard_control_sensors_health & bit, bit
        assert not st.onboard_control_sensors_present & ml.MAV_SYS_STATUS_GEOFENCE
        assert st.onboard_control_sensors_health & ml.MAV_SYS_STATUS_GEOFENCE  # no breach
        # Missions: partial write replaces one item, partial read, set current.
        mission = read_mission_file(mission_path("circle_land"))[0]
        c.mission_upload(mission)
        from fc.vehicle.services.mission import item_to_wire

        link.send(ml.mission_write_partial_list(1, 1, 1, 1))
        req = c.wait_for(lambda m: m.get_type() == "MISSION_REQUEST_INT", 3, "request")
        assert req.seq == 1
        new = dataclasses.replace(mission[1], param1=0.5)
        link.send(item_to_wire(new, 1, 1, 1))
        ack = c.wait_for(lambda m: m.get_type() == "MISSION_ACK", 3, "MISSION_ACK")
        assert ack.type == ml.MAV_MISSION_ACCEPTED
        down = c.mission_download()
        assert len(down) == len(mission) and down[1].param1 == 0.5
        assert down[0] == mission[0] or down[0].command == mission[0].command
        link.send(ml.mission_write_partial_list(1, 1, 5, 99))
        ack = c.wait_for(lambda m: m.get_type() == "MISSION_ACK", 3, "MISSION_ACK")
        assert ack.type == ml.MAV_MISSION_INVALID_SEQUENCE
        link.send(ml.mission_request_partial_list(1, 1, 0, 1))
        cnt = c.wait_for(lambda m: m.get_type() == "MISSION_COUNT", 3, "MISSION_COUNT")
        assert cnt.count == len(mission)
        link.send(ml.mission_set_current(1, 1, 2))
        cur = c.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 2, 3,
                         "MISSION_CURRENT 2")
        assert cur.total == len(mission)
        # Rally points are a mission type of their own: an upload of none clears them.
        link.send(ml.mission_count(1, 1, 0, ml.MAV_MISSION_TYPE_RALLY))
        ack = c.wait_for(lambda m: m.get_type() == "MISSION_ACK", 3, "rally ACK")
        assert ack.type == ml.MAV_MISSION_ACCEPTED and ack.mission_type == 2
        with pytest.raises(MissionRefused):
            c.mission_upload((dataclasses.replace(mission[0], command=999),))
        assert len(c.mission_download()) == len(mission)  # refused upload changed nothing
