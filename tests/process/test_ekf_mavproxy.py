"""MAVProxy on a vehicle flying its EKF on px4-gazebo sensors (issue 13): MAVProxy's own
``status SYS_STATUS`` shows gyro, accelerometer, magnetometer, barometer, GPS and AHRS
present and healthy, and the mission of test_mavproxy (params, ``wp load``, arm,
MISSION_START) flies to the end on the estimate; then MAVProxy's ``reboot`` restarts the FC
in place (issue 26): the same process, the plant back home, every sensor healthy and ready
to arm again."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl.launcher import wait_armable
from tests.mavproxy_helpers import MavProxy, mavproxy_on_sitl
from tests.process.test_mavproxy import fly_mission_with

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]
SENSORS = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | ml.MAV_SYS_STATUS_SENSOR_3D_MAG | ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | ml.MAV_SYS_STATUS_SENSOR_GPS | ml.MAV_SYS_STATUS_AHRS)


def mavproxy_health(mp: MavProxy, timeout_s: float) -> tuple[int, int]:
    """(present, healthy) from the SYS_STATUS line MAVProxy prints for ``status
    SYS_STATUS``, asked until every sensor is healthy or ``timeout_s`` runs out."""
    deadline = time.monotonic() + timeout_s
    got = (0, 0)
    while time.monotonic() < deadline:
        n = len(mp.lines)
        mp.send("status SYS_STATUS")
        time.sleep(0.5)
        for ln in mp.lines[n:]:
            pres = re.search(r"onboard_control_sensors_present\s*:\s*(\d+)", ln)
            heal = re.search(r"onboard_control_sensors_health\s*:\s*(\d+)", ln)
            if pres and heal:
                got = (int(pres.group(1)), int(heal.group(1)))
        if got[1] & SENSORS == SENSORS:
            return got
    raise AssertionError(f"MAVProxy's SYS_STATUS never showed every sensor healthy: {got}\n"
                         + "\n".join(mp.lines[-20:]))


def test_mavproxy_shows_the_sensors_healthy_and_flies_on_the_ekf(tmp_path: Path) -> None:
    with mavproxy_on_sitl(tmp_path, sensors="px4-gazebo", estimator="ekf") as (mp, observer):
        present, healthy = mavproxy_health(mp, 30)
        assert present & SENSORS == SENSORS
        wait_armable(observer)
        fly_mission_with(mp, tmp_path, observer)
        ready_s = reboot_with_mavproxy(mp, observer)
        print(f"MAVProxy reboot: ready to arm {ready_s:.2f} s after the command")
        # The parameter MAVProxy set before the flight is kept across the reboot.
        assert observer.param_get("SMC_K_Z") == pytest.approx(0.4, rel=1e-6)
        present, healthy = mavproxy_health(mp, 30)  # MAVProxy sees it healthy again
        assert present & SENSORS == SENSORS


def reboot_with_mavproxy(mp: MavProxy, observer: MavClient) -> float:
    """MAVProxy's ``reboot`` (PREFLIGHT_REBOOT_SHUTDOWN, param1 1): accepted, the FC says
    "Rebooting" and comes back in the same process, ready to arm; wall s to ready."""
    t0 = time.monotonic()
    mp.command("reboot", "PREFLIGHT_REBOOT_SHUTDOWN: ACCEPTED", "reboot accepted")
    observer.wait_for(lambda m: "Rebooting" in observer.statustexts, 5.0, "Rebooting")
    wait_armable(observer, 20.0)
    ready_s = time.monotonic() - t0
    pos = observer.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0, "position")
    assert abs(pos.x) < 0.5 and abs(pos.y) < 0.5  # our plant back at its start state
    return ready_s
