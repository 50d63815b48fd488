"""Offboard velocity setpoints (issue 5): SET_POSITION_TARGET_LOCAL_NED with the position
ignored, as MAVSDK's Offboard.set_velocity_ned sends it, flown by the real processes."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from common import mavlink as ml
from tests.sitl_helpers import Vehicle

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("kernels_warm")]

VEL_ONLY = (0b111 | 0b111 << 6 | int(ml.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE))


def _latest(veh: Vehicle, kind: str, wait_s: float):
    """The newest message of ``kind`` seen in ``wait_s`` seconds (not one buffered earlier)."""
    last = None
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        for m, _ in veh.gcs.recv(0.02):
            if m.get_type() == kind:
                last = m
    return last


def _stream(veh: Vehicle, seconds: float, **setpoint) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        veh.gcs.send(ml.set_position_target_local_ned(0, 1, 1, **setpoint))
        veh.client.heartbeat_tick()
        time.sleep(0.05)


def test_velocity_setpoints_move_the_vehicle_and_zero_velocity_holds_it(tmp_path: Path) -> None:
    with Vehicle(tmp_path, pacing=["--speed", "1.0"], paused=False) as veh:
        c = veh.client
        c.arm()
        hover = {"pos_ned_m": (0.0, 0.0, -1.5), "yaw_ned_rad": 0.0}
        for _ in range(5):
            c.goto_local_ned((0.0, 0.0, -1.5), 0.0)
            time.sleep(0.02)
        c.set_mode(6)  # offboard
        _stream(veh, 7.0, **hover)  # climb to 1.5 m (shaped: MPC_* limits) and settle
        start = _latest(veh, "LOCAL_POSITION_NED", 0.2)
        assert start is not None and abs(start.z + 1.5) < 0.1, start
        # 0.5 m/s north for 3 s, yaw held at 0 (north).
        _stream(veh, 3.0, pos_ned_m=(0.0, 0.0, 0.0), yaw_ned_rad=0.0, type_mask=VEL_ONLY,
                vel_ned_mps=(0.5, 0.0, 0.0))
        moving = _latest(veh, "LOCAL_POSITION_NED", 0.1)
        assert moving is not None
        assert moving.vx == pytest.approx(0.5, abs=0.1)
        assert moving.x - start.x == pytest.approx(1.5, abs=0.4)
        assert abs(moving.y - start.y) < 0.15 and abs(moving.z - start.z) < 0.15
        # Zero velocity: it stops where it is and stays there.
        _stream(veh, 1.5, pos_ned_m=(0.0, 0.0, 0.0), yaw_ned_rad=0.0, type_mask=VEL_ONLY,
                vel_ned_mps=(0.0, 0.0, 0.0))
        a = _latest(veh, "LOCAL_POSITION_NED", 0.1)
        _stream(veh, 1.0, pos_ned_m=(0.0, 0.0, 0.0), yaw_ned_rad=0.0, type_mask=VEL_ONLY,
                vel_ned_mps=(0.0, 0.0, 0.0))
        b = _latest(veh, "LOCAL_POSITION_NED", 0.1)
        assert a is not None and b is not None
        assert abs(b.x - a.x) < 0.1 and abs(b.vx) < 0.1
        att = _latest(veh, "ATTITUDE", 0.3)
        assert att is not None and abs(att.yaw) < 0.05  # yaw held at north
