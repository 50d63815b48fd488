"""Arming and reboot on the real processes (issue 26): one vehicle on sensors and the EKF
flies a short mission; at sampled moments (before alignment, ready, just after the landing)
the plant's clock is held, and the pre-arm bit of the SYS_STATUS that follows is compared
with what an ARM answers then; the vehicle is ready again soon after the landing; then
`quad-gcs reboot` restarts the FC in place (same PID), our plant back at its start state,
parameters and mission kept, ready to arm again (goal 5 s; the measured times below)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from missions.model import MissionItem
from tests.sitl_helpers import Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
PREARM = int(ml.MAV_SYS_STATUS_PREARM_CHECK)
ARMED = int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
LAT, LON = 47.397742, 8.545594
MISSION = (MissionItem(ml.MAV_CMD_NAV_TAKEOFF, lat_deg=LAT, lon_deg=LON, alt_m=2.0),
           MissionItem(ml.MAV_CMD_NAV_WAYPOINT, lat_deg=LAT + 2e-5, lon_deg=LON, alt_m=2.0),
           MissionItem(ml.MAV_CMD_NAV_LAND, lat_deg=LAT + 2e-5, lon_deg=LON, alt_m=0.0))


def _status(c: MavClient, timeout_s: float = 5.0) -> Any:
    return c.wait_for(lambda m: m.get_type() == "SYS_STATUS", timeout_s, "SYS_STATUS")


def _held_compare(veh: Vehicle) -> bool:
    """Hold the plant's clock, take the next SYS_STATUS's pre-arm bit and send an ARM: the
    answer must agree (DENIED with ``Preflight Fail:`` when the bit is clear). The clock
    runs on afterwards; True if the vehicle armed."""
    c = veh.client
    veh.pause()
    try:
        _status(c)  # one sent before the hold may be in flight
        ready = bool(_status(c).onboard_control_sensors_health & PREARM)
        before = len(c.statustexts)
        result = c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=False)
        said = list(c.statustexts)[before:]
    finally:
        veh.resume()
    assert (result == ml.MAV_RESULT_ACCEPTED) == ready, (ready, result, said)
    if not ready:
        assert any(t.startswith("Preflight Fail: ") for t in said), said
    return ready


def _fly(veh: Vehicle) -> float:
    """Start the mission (armed), wait for the disarm; wall s of the flight."""
    c = veh.client
    t0 = time.monotonic()
    c.mission_start()
    c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & ARMED, 120.0,
               "the landing's disarm")
    return time.monotonic() - t0


def _ready_after(c: MavClient, timeout_s: float) -> float:
    """Wall s until a SYS_STATUS says ready to arm."""
    t0 = time.monotonic()
    c.wait_for(lambda m: m.get_type() == "SYS_STATUS" and bool(
        m.onboard_control_sensors_health & PREARM), timeout_s, "pre-arm check healthy")
    return time.monotonic() - t0


def test_arm_answers_as_sys_status_says_then_reboot_in_place(tmp_path: Path) -> None:
    veh = Vehicle(tmp_path, paused=False, sensors="px4-gazebo", estimator="ekf",
                  params={"MPC_XY_CRUISE": 3.0})
    with veh:
        c = veh.client
        c.mission_upload(MISSION)
        assert _held_compare(veh)  # aligned by now (Vehicle waited for armable)
        _fly(veh)
        texts = list(c.statustexts)
        assert "Mission finished, landed" in texts, texts
        cur = c.wait_for(lambda m: m.get_type() == "MISSION_CURRENT", 5.0, "MISSION_CURRENT")
        assert cur.mission_state == ml.MISSION_STATE_COMPLETE
        # Just after the landing, whatever the vehicle says, the ARM answers the same.
        if _held_compare(veh):
            c.disarm(force=True)  # on the ground: the EKF may put it a few cm up
        ready_s = _ready_after(c, 10.0)
        print(f"ready {ready_s:.2f} s wall after the landing's disarm was seen")
        assert ready_s < 2.0
        # Reboot in place: the same process, the same ports, the plant at its start state.
        pid = veh.v["fc"].pid
        done = quad_gcs("--connect", veh.listen, "reboot")
        assert done.returncode == 0, done.stdout + done.stderr
        t0 = time.monotonic()
        c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Rebooting" in m.text, 5.0,
                   "Rebooting")
        back_s = _ready_after(c, 15.0)
        print(f"rebooted: ready to arm {time.monotonic() - t0:.2f} s after the command")
        # Measured on the 2-core VM: the FC answers again 0.7 s after the command, ready
        # 4.7 s after it (6.1 s with a lint run beside it): the new EKF's alignment, a few
        # s of sim time at this unpaced pair's ~1.5x, is most of it. The goal is 5 s; the
        # bound leaves room for a loaded machine.
        assert back_s < 10.0
        assert veh.v["fc"].proc.poll() is None and veh.v["fc"].pid == pid
        assert c.param_get("MPC_XY_CRUISE") == pytest.approx(3.0)
        assert len(c.mission_download()) == len(MISSION)
        pos = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0, "position")
        assert abs(pos.x) < 0.5 and abs(pos.y) < 0.5  # back at home (the landing was 2 m N)
        # Armed, a reboot is refused.
        assert _held_compare(veh)
        assert c.command_long(ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1.0,),
                              require_accepted=False) == ml.MAV_RESULT_DENIED
        c.disarm(force=True)
