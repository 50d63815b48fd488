"""What a ground station is told agrees with what the vehicle does (issue 26, item 1): at
moments through a flight, after its landing and just after a reboot, the plant's clock is
held and the SYS_STATUS a pymavlink client reads, the health MAVSDK (its Python package,
unmodified, on the FC's second link) derives from the same messages, and the answer to an
ARM are compared. MAVSDK's flags follow its telemetry plugin (`process_sys_status`): gyro and
magnetometer from their health bits while present (else kept), the accelerometer from its
health bit (a PX4 autopilot), global position from GPS present, enabled and healthy, armable
from the pre-arm bit. Its local-position flag is left out: MAVSDK also sets it on every
LOCAL_POSITION_NED, so it is not SYS_STATUS's alone."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from missions.model import MissionItem
from tests.process.test_mavsdk import MavsdkClient, free_port
from tests.sitl_helpers import Vehicle

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
ARMED = int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
SYS_STATUS_PERIOD_US = 100_000  # 10 Hz while the test reads it (a GCS may ask for this)
MAVSDK_CATCH_UP_S = 5.0  # wall s for MAVSDK to have read a held SYS_STATUS (50 at 10 Hz)
LAT, LON = 47.397742, 8.545594
MISSION = (MissionItem(ml.MAV_CMD_NAV_TAKEOFF, lat_deg=LAT, lon_deg=LON, alt_m=3.0),
           MissionItem(ml.MAV_CMD_NAV_WAYPOINT, lat_deg=LAT + 4e-5, lon_deg=LON, alt_m=3.0),
           MissionItem(ml.MAV_CMD_NAV_LAND, lat_deg=LAT + 4e-5, lon_deg=LON, alt_m=0.0))


def _bit(status: Any, bit: int) -> bool:
    return bool(status.onboard_control_sensors_health & bit)


def _present_enabled_healthy(status: Any, bit: int) -> bool:
    return all(int(field) & bit for field in (
        status.onboard_control_sensors_present, status.onboard_control_sensors_enabled,
        status.onboard_control_sensors_health))


def _mavsdk_expects(status: Any, before: dict[str, bool]) -> dict[str, bool]:
    """MAVSDK's health flags as its telemetry plugin derives them from this SYS_STATUS and
    the flags it held ``before`` (kept where a sensor is not present)."""
    present = int(status.onboard_control_sensors_present)
    expected = dict(before)
    for name, bit in (("is_gyrometer_calibration_ok", ml.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                      ("is_magnetometer_calibration_ok", ml.MAV_SYS_STATUS_SENSOR_3D_MAG)):
        if present & bit:
            expected[name] = _bit(status, bit)
    expected["is_accelerometer_calibration_ok"] = _bit(status,
                                                       ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
    expected["is_global_position_ok"] = _present_enabled_healthy(status,
                                                                 ml.MAV_SYS_STATUS_SENSOR_GPS)
    expected["is_armable"] = _bit(status, ml.MAV_SYS_STATUS_PREARM_CHECK)
    return expected


FLAGS = ("is_gyrometer_calibration_ok", "is_accelerometer_calibration_ok",
         "is_magnetometer_calibration_ok", "is_global_position_ok", "is_armable")


def _mavsdk_flags(mav: MavsdkClient) -> dict[str, bool]:
    health = mav.tel.health()
    return {name: bool(getattr(health, name)) for name in FLAGS}


def _status(c: MavClient, timeout_s: float = 5.0) -> Any:
    return c.wait_for(lambda m: m.get_type() == "SYS_STATUS", timeout_s, "SYS_STATUS")


def _health_bits(status: Any) -> tuple[int, int, int]:
    return (int(status.onboard_control_sensors_present),
            int(status.onboard_control_sensors_enabled),
            int(status.onboard_control_sensors_health))


def _held_agreement(veh: Vehicle, mav: MavsdkClient, label: str,
                    flags: dict[str, bool]) -> bool:
    """Hold the plant's clock; SYS_STATUS, MAVSDK's health and (disarmed) an ARM's answer
    must say the same. The clock runs on afterwards; ``flags`` (MAVSDK's, as last
    compared) updated; the pre-arm bit."""
    c = veh.client
    veh.pause()
    try:
        _status(c)  # one sent before the hold may be in flight
        held = _status(c)
        # MAVSDK reads the same SYS_STATUS stream on its own link: held, it must come to
        # say what that status says (it lags by its processing, more on a loaded machine).
        expected = _mavsdk_expects(held, flags or _mavsdk_flags(mav))
        deadline = time.monotonic() + MAVSDK_CATCH_UP_S
        while (seen := _mavsdk_flags(mav)) != expected and time.monotonic() < deadline:
            time.sleep(0.05)
        after = _status(c)
        assert _health_bits(after) == _health_bits(held), f"{label}: held state changed"
        assert seen == expected, (label, seen, _health_bits(held))
        flags.update(seen)
        ready = _bit(held, ml.MAV_SYS_STATUS_PREARM_CHECK)
        armed = bool(c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 5.0, "HEARTBEAT")
                     .base_mode & ARMED)
        if not armed:
            before = len(c.statustexts)
            result = c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,),
                                    require_accepted=False)
            said = list(c.statustexts)[before:]
            assert (result == ml.MAV_RESULT_ACCEPTED) == ready, (label, ready, result, said)
            if result == ml.MAV_RESULT_ACCEPTED:
                c.disarm(force=True)
            else:
                assert any(t.startswith("Preflight Fail: ") for t in said), (label, said)
    finally:
        veh.resume()
    return ready


def _fast_sys_status(c: MavClient) -> None:
    c.command_long(ml.MAV_CMD_SET_MESSAGE_INTERVAL,
                   (float(ml.MAVLINK_MSG_ID_SYS_STATUS), float(SYS_STATUS_PERIOD_US)))


def _imu_present(status: Any) -> bool:
    return bool(int(status.onboard_control_sensors_present) & ml.MAV_SYS_STATUS_SENSOR_3D_GYRO)


def _disarmed(c: MavClient) -> bool:
    hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 5.0, "HEARTBEAT")
    return not hb.base_mode & ARMED


def test_sys_status_mavsdk_health_and_arm_answer_agree(tmp_path: Path) -> None:
    api_port = free_port()
    veh = Vehicle(tmp_path, ["--speed", "2"], paused=False, sensors="px4-gazebo", estimator="ekf",
                  params={"MPC_XY_CRUISE": 3.0}, api=f"127.0.0.1:{api_port}")
    with veh:
        c = veh.client
        mav = MavsdkClient(api_port)
        try:
            _fast_sys_status(c)
            c.mission_upload(MISSION)
            flags: dict[str, bool] = {}
            ready = [_held_agreement(veh, mav, "ready on the ground", flags)]
            c.arm()
            c.mission_start()
            in_flight = 0
            deadline = time.monotonic() + 120.0
            while not _disarmed(c) and time.monotonic() < deadline:
                ready.append(_held_agreement(veh, mav, f"in flight {in_flight}", flags))
                in_flight += 1
                time.sleep(0.3)
            assert in_flight >= 5 and _disarmed(c)
            ready.append(_held_agreement(veh, mav, "just after the landing", flags))
            # Just after a reboot, before the new estimator has aligned: not ready, and all
            # three say so.
            c.reboot()
            c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 10.0, "the rebooted FC")
            _fast_sys_status(c)
            # Held from the time the new FC has heard its sensors (a status sent before its
            # first sensor message says them absent, and the hold does not stop that message).
            c.wait_for(lambda m: m.get_type() == "SYS_STATUS" and _imu_present(m), 10.0,
                       "the rebooted FC's sensors present")
            ready.append(_held_agreement(veh, mav, "just after the reboot", flags))
        finally:
            mav.close()
    # Both answers were seen: the comparison could have failed either way.
    assert True in ready and False in ready, ready
