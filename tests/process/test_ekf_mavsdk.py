"""MAVSDK (its Python package, unmodified) on a vehicle flying its EKF on px4-gazebo sensors
(issue 13): ``health_all_ok`` becomes true before take-off (gyro, accelerometer and
magnetometer healthy, local and global position ok, armable once the EKF has converged),
and the whole session of test_mavsdk flies on the estimate: take-off, land, a mission to
the end, an offboard step; before it an RTL home from 3 m away."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.sitl.launcher import Sitl
from tests.process.test_mavsdk import (
    HOME,
    FlightMode,
    MavsdkClient,
    fly_with_mavsdk,
    free_port,
    wait_until,
)

pytestmark = [pytest.mark.timeout(200), pytest.mark.usefixtures("kernels_warm")]


def test_mavsdk_health_all_ok_and_flight_on_the_ekf(tmp_path: Path) -> None:
    port = free_port()
    with Sitl(tmp_path, ["--speed", "3"], "off", sensors="px4-gazebo", estimator="ekf") as s:
        s.add_vehicle(1, "none", f"127.0.0.1:{port}")
        c = MavsdkClient(port)
        try:
            wait_until(c.tel.health_all_ok, 40, f"health_all_ok ({c.tel.health()})")
            assert c.tel.health().is_magnetometer_calibration_ok
            # Armable once the EKF has converged (MAVSDK's health_all_ok leaves it out).
            wait_until(lambda: c.tel.health().is_armable, 30, "armable (EKF converged)")
            # RTL on the estimate: take off, go 3 m north (DO_REPOSITION), return, land home.
            c.action.set_takeoff_altitude(2.0)
            c.action.arm()
            wait_until(c.tel.armed, 5, "armed")
            c.action.takeoff()
            wait_until(lambda: c.rel_alt() > 1.8, 30, "climb to 2 m")
            c.action.goto_location(HOME[0] + 2.7e-5, HOME[1], 488.0 + 2.0, 0.0)
            wait_until(lambda: c.tel.position().latitude_deg > HOME[0] + 2.4e-5, 30,
                       "3 m north")
            c.action.return_to_launch()
            wait_until(lambda: c.tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 5,
                       "RTL mode")
            wait_until(lambda: not c.tel.armed(), 60, "returned, landed and disarmed")
            pos = c.tel.position()
            assert pos.latitude_deg == pytest.approx(HOME[0], abs=5e-6)  # ~0.5 m
            assert pos.longitude_deg == pytest.approx(HOME[1], abs=7e-6)
            fly_with_mavsdk(c)  # then the whole session of test_mavsdk
        finally:
            c.close()
