"""MAVSDK's Offboard plugin against the real plant and FC (issue 16): position steps of 5, 10
and 50 m with yaw steps of 90, 180 and 270 deg, velocity steps of 5 m/s with a 180 deg yaw
reversal, position with a velocity feed-forward, body-frame velocity, attitude: each call
accepted as PX4 SITL accepts it, every target reached, and through it all the vehicle stays
upright (tilt from the FC's log of the plant's state, never past MPC_TILTMAX_AIR plus a small
margin) and above the commanded altitude floor; it ends landed and disarmed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import Sitl
from tests.process.test_mavsdk import MavsdkClient, free_port, healthy, wait_until

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.offboard import (  # noqa: E402
    Attitude,
    AttitudeRate,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

TILT_MAX_DEG = 45.0  # MPC_TILTMAX_AIR's default
MARGIN_DEG = 5.0
ALT = 5.0  # m, the altitude the steps are flown at
SPEED = "4"  # lockstep, four times real time


def ned(c: MavsdkClient) -> tuple[float, float, float]:
    p = c.tel.position_velocity_ned().position
    return (p.north_m, p.east_m, p.down_m)


def heading_deg(c: MavsdkClient) -> float:
    """The yaw from ATTITUDE_QUATERNION, 0..360 deg."""
    return float(c.tel.attitude_euler().yaw_deg) % 360.0


def reach(c: MavsdkClient, target: PositionNedYaw, what: str, tol_m: float = 0.3,
          timeout_s: float = 60.0) -> None:
    def near() -> bool:
        if math.dist(ned(c), (target.north_m, target.east_m, target.down_m)) > tol_m:
            return False
        d = (heading_deg(c) - target.yaw_deg + 180.0) % 360.0 - 180.0
        return abs(d) < 3.0
    try:
        wait_until(near, timeout_s, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc}: at {ned(c)}, heading {heading_deg(c):.0f}") from None


def test_mavsdk_offboard_steps_frames_and_attitude_stay_upright(tmp_path: Path) -> None:
    port = free_port()
    with Sitl(tmp_path, ["--speed", SPEED], "off") as sitl:
        v = sitl.add_vehicle(1, "none", f"127.0.0.1:{port}")
        c = MavsdkClient(port)
        try:
            wait_until(lambda: healthy(c), 30, "MAVSDK health all good")
            c.action.set_takeoff_altitude(ALT)
            c.action.arm()
            c.action.takeoff()
            wait_until(lambda: c.rel_alt() > ALT - 0.2, 60, f"climb to {ALT} m")
            wait_until(lambda: c.tel.flight_mode() == FlightMode.HOLD, 30, "HOLD")
            n, e, _ = ned(c)
            c.offboard.set_position_ned(PositionNedYaw(n, e, -ALT, 0.0))
            c.offboard.start()
            wait_until(lambda: c.tel.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")

            # Position steps: 5 m north with a 90 deg yaw step, 10 m east with 180, 50 m
            # north with 270 (= -90, the short way).
            for target, what in ((PositionNedYaw(5.0, 0.0, -ALT, 90.0), "5 m, yaw 90"),
                                 (PositionNedYaw(5.0, 10.0, -ALT, 180.0), "10 m, yaw 180"),
                                 (PositionNedYaw(55.0, 10.0, -ALT, 270.0), "50 m, yaw 270")):
                c.offboard.set_position_ned(target)
                reach(c, target, what)

            # Velocity steps of 5 m/s with a 180 deg yaw reversal at each.
            def flying(vn: float, yaw: float) -> bool:
                vel = c.tel.position_velocity_ned().velocity
                d = (heading_deg(c) - yaw + 180.0) % 360.0 - 180.0
                return abs(vel.north_m_s - vn) < 0.3 and abs(vel.east_m_s) < 0.3 and abs(d) < 5.0
            c.offboard.set_velocity_ned(VelocityNedYaw(-5.0, 0.0, 0.0, 180.0))
            wait_until(lambda: flying(-5.0, 180.0), 40, "5 m/s south, heading 180")
            c.offboard.set_velocity_ned(VelocityNedYaw(5.0, 0.0, 0.0, 0.0))
            wait_until(lambda: flying(5.0, 0.0), 40, "5 m/s north, heading 0")
            c.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            wait_until(lambda: flying(0.0, 0.0), 40, "stopped")

            # Position 50, 0, -10 m with a velocity feed-forward (what killed the plant).
            target = PositionNedYaw(50.0, 0.0, -10.0, 0.0)
            c.offboard.set_position_velocity_ned(target, VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
            wait_until(lambda: math.dist(ned(c), (50.0, 0.0, -10.0)) < 3.0, 60,
                       "position 50, 0, -10 with feed-forward")
            c.offboard.set_position_ned(target)
            reach(c, target, "50, 0, -10 held")

            # Body-frame velocity (BODY_NED): 2 m/s forward while turning at 20 deg/s.
            start, yaw0 = ned(c), heading_deg(c)
            c.offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 20.0))
            wait_until(lambda: math.dist(ned(c)[:2], start[:2]) > 6.0, 40, "6 m in body frame")
            moved = np.subtract(ned(c), start)
            turned = (heading_deg(c) - yaw0) % 360.0
            assert 20.0 < turned < 180.0, turned  # turned right (clockwise), as asked
            assert moved[0] > 2.0 and moved[1] > 0.0, moved  # forward from north, curving east
            assert abs(moved[2]) < 0.3, moved
            n, e, d = ned(c)
            hold = PositionNedYaw(n, e, d, 0.0)
            c.offboard.set_position_ned(hold)
            reach(c, hold, "hold after the body-frame run", tol_m=1.5)

            # Attitude with thrust (SET_ATTITUDE_TARGET): 10 deg of roll at hover thrust.
            c.offboard.set_attitude(Attitude(10.0, 0.0, 0.0, 0.5))
            wait_until(lambda: abs(c.tel.attitude_euler().roll_deg - 10.0) < 2.0, 20,
                       "10 deg of roll")
            c.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
            wait_until(lambda: abs(c.tel.attitude_euler().roll_deg) < 1.0, 20, "level again")
            # Body rates with thrust: a 30 deg/s yaw turn; zero roll and pitch rates hold level.
            yaw0 = heading_deg(c)
            c.offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.5))
            wait_until(lambda: 45.0 < (heading_deg(c) - yaw0) % 360.0 < 180.0, 20,
                       "a 45 deg turn on body rates")
            att = c.tel.attitude_euler()
            assert abs(att.roll_deg) < 5.0 and abs(att.pitch_deg) < 5.0, att
            n, e, d = ned(c)
            hold = PositionNedYaw(n, e, -10.0, 0.0)
            c.offboard.set_position_ned(hold)
            reach(c, hold, "back to a position after the attitude path", tol_m=3.0)
            assert c.tel.flight_mode() == FlightMode.OFFBOARD

            # A global target (SET_POSITION_TARGET_GLOBAL_INT), 8 m above home, 20 m north of
            # home (1 deg of latitude is 111.2 km here).
            home = c.tel.home()
            c.offboard.set_position_global(PositionGlobalYaw(
                home.latitude_deg + 20.0 / 111_200.0, home.longitude_deg, 8.0, 0.0,
                PositionGlobalYaw.AltitudeType.REL_HOME))
            wait_until(lambda: math.dist(ned(c), (20.0, 0.0, -8.0)) < 0.5, 60,
                       "global target 20 m north of home, 8 m up")

            c.action.land()
            wait_until(lambda: not c.tel.armed(), 90, "landed and disarmed")
        finally:
            c.close()
        log_path = v["log"]
    log = read_flight_log(log_path)
    cols = log.rows
    from fc.core import flightlog

    c_ = flightlog.columns(cols)
    armed = c_["armed"][:, 0] > 0.5
    x = c_["x"][armed]
    tilt = np.degrees(np.arccos(np.clip(np.cos(x[:, 0]) * np.cos(x[:, 1]), -1.0, 1.0)))
    assert tilt.max() < TILT_MAX_DEG + MARGIN_DEG, f"tilt reached {tilt.max():.1f} deg"
    offboard = armed & (c_["main_mode"][:, 0] == 6)
    z = c_["x"][offboard][:, 5]
    assert z.min() > ALT - 0.5, f"altitude fell to {z.min():.2f} m in offboard"
    print(f"max tilt {tilt.max():.1f} deg, lowest offboard altitude {z.min():.2f} m, "
          f"{log.t_s[-1]:.0f} s sim")
    assert not armed[-1]  # ends disarmed
