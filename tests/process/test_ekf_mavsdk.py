"""MAVSDK (its Python package, unmodified) on a vehicle flying its EKF on px4-gazebo sensors
(issue 13): ``health_all_ok`` becomes true before take-off (gyro, accelerometer and
magnetometer healthy, local and global position ok, armable once the EKF has converged),
and the whole session of test_mavsdk flies on the estimate: take-off, land, a mission to
the end, an offboard step."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.sitl.launcher import Sitl
from tests.process.test_mavsdk import MavsdkClient, fly_with_mavsdk, free_port, wait_until

pytestmark = [pytest.mark.timeout(200), pytest.mark.usefixtures("kernels_warm")]


def test_mavsdk_health_all_ok_and_flight_on_the_ekf(tmp_path: Path) -> None:
    port = free_port()
    with Sitl(tmp_path, ["--speed", "3"], "off", sensors="px4-gazebo", estimator="ekf") as s:
        s.add_vehicle(1, "none", f"127.0.0.1:{port}")
        c = MavsdkClient(port)
        try:
            wait_until(c.tel.health_all_ok, 40, f"health_all_ok ({c.tel.health()})")
            h = c.tel.health()
            assert h.is_magnetometer_calibration_ok and h.is_armable
            fly_with_mavsdk(c)
        finally:
            c.close()
