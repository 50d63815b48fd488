"""A forced divergence in SITL (issue 16): the plant process survives, the flight ends as a
crash the ground station is told of, the vehicle lies disarmed on the ground, and it can be
armed and flown again. Real plant and FC processes, MAVLink over UDP on 127.0.0.1, a
MavClient as the ground station; children ended by their PIDs (Sitl)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from common.errors import CommandRefused
from common.parameters import SPEC_BY_NAME
from groundstation.gcs.client import MavClient
from groundstation.sitl.launcher import Sitl, wait_armable
from missions import Loop, mission_path, read_gains, read_mission_file
from missions.model import MissionItem
from tests.sitl_helpers import PSO, ROOT, Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
ARMED = int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
# After a crash and a reboot, ready to arm within this (wall s, unpaced pair): the FC back
# in 0.7 s, the new EKF aligned in about 3 s of sim time (the measured figures are below).
CRASH_READY_BOUND_S = 10.0
# The paper's loop on the FC (the plant's SIM_RIGID_BODY is the plant's, set at its start),
# and the declared defaults that undo it.
PAPER_LOOP_FC = {k: v for k, v in Loop.PAPER.overlay().items() if k != "SIM_RIGID_BODY"}
ENVELOPE_FC = {k: float(SPEC_BY_NAME[k].default) for k in PAPER_LOOP_FC}


def wait_msg(c: MavClient, kind: str, pred: Any, timeout_s: float, what: str) -> Any:
    return c.wait_for(lambda m: m.get_type() == kind and pred(m), timeout_s, what)


def crash_texts(c: MavClient, timeout_s: float) -> list[str]:
    """Wait until the heartbeat says disarmed in MAV_STATE_EMERGENCY and the landed state
    is on the ground (the crash as the ground station sees it); every STATUSTEXT so far
    (the client keeps them all, chunks joined)."""
    wait_msg(c, "HEARTBEAT", lambda m: not m.base_mode & ARMED
             and m.system_status == ml.MAV_STATE_EMERGENCY, timeout_s,
             "a disarmed vehicle in MAV_STATE_EMERGENCY")
    wait_msg(c, "EXTENDED_SYS_STATE", lambda m: m.landed_state == ml.MAV_LANDED_STATE_ON_GROUND,
             10.0, "landed state ON_GROUND")
    return list(c.statustexts)


def fly_again(veh: Vehicle) -> None:
    """A plain arm refused after the crash (until a reboot, COM_ARM_CRASH); a force arm,
    take off to 2 m and climb through 1.5 m: the plant has let the vehicle go."""
    c = veh.client
    with pytest.raises(CommandRefused):
        c.arm()
    assert any(t == "Preflight Fail: crashed since the last reboot" for t in c.statustexts)
    c.arm(force=True)
    hb = wait_msg(c, "HEARTBEAT", lambda m: m.base_mode & ARMED, 10.0, "armed again")
    assert hb.system_status == ml.MAV_STATE_ACTIVE  # the crash is over
    c.takeoff(2.0)
    wait_msg(c, "LOCAL_POSITION_NED", lambda m: m.z < -1.5, 60.0, "a climb through 1.5 m")
    c.land()
    wait_msg(c, "HEARTBEAT", lambda m: not m.base_mode & ARMED, 90.0, "landed and disarmed")


def alive(veh: Vehicle) -> None:
    for name in ("plant", "fc"):
        child = veh.v[name]
        assert child.proc.poll() is None, f"{name} exited:\n{child.stderr_tail()}"


def test_an_injected_non_finite_state_is_a_crash_and_the_vehicle_flies_again(
        tmp_path: Path) -> None:
    # Paused at sim time 0: armed and told to climb to 5 m, then the clock runs (unpaced);
    # at 4.0 s, some 2.7 m up, the plant's state turns NaN.
    with Vehicle(tmp_path, pacing=["--unpaced", "--inject-nan-at-s", "4.0"]) as veh:
        c = veh.client
        c.arm()
        c.takeoff(5.0)
        veh.resume()
        texts = crash_texts(c, 60.0)
        assert "Vehicle crashed: state not finite: disarmed" in texts, texts
        alive(veh)
        err = veh.v["plant"].stderr_now()
        assert "plant: CRASH at t=4.000 s: state not finite" in err, err[-2000:]
        pos = wait_msg(c, "LOCAL_POSITION_NED", lambda m: True, 5.0, "position")
        assert abs(pos.z) < 0.01 and abs(pos.vz) < 0.01  # lying on the ground, at rest
        fly_again(veh)
        alive(veh)
        assert "armed again at t=" in veh.v["plant"].stderr_now()


def test_a_diverging_controller_crashes_in_flight_and_the_plant_lives_on(
        tmp_path: Path) -> None:
    # The paper's Table II CS gains diverge once the rotor speeds are clipped (docs/architecture.md
    # section 6): in the paper's loop circle_land with them tumbles after its take-off (the
    # envelope's braking attitude surfaces fly it). Today's plant would have raised on the
    # state that followed; now the flight ends as a crash.
    with Vehicle(tmp_path, paused=False) as veh:
        c = veh.client
        for name, value in {**PAPER_LOOP_FC, **read_gains(
                ROOT / "missions/gains/paper-cs.parm").to_params()}.items():
            c.param_set(name, value)
        c.mission_upload(read_mission_file(mission_path("circle_land"))[0])
        c.arm()
        c.mission_start()
        texts = crash_texts(c, 90.0)
        failures = [t for t in texts if t.startswith("Attitude failure")]
        crashes = [t for t in texts if t.startswith("Vehicle crashed")]
        assert failures or crashes, texts
        alive(veh)
        # The FC's detector disarms only on take-off (PX4's lockdown); later in flight, with
        # flight termination off (CBRK_FLIGHTTERM's default), it only warns, and the
        # plant's crash report is what ends the flight.
        lockdown = [t for t in failures if t.endswith(": disarmed")]
        assert all(t.endswith("(flight termination off: flying on)")
                   for t in failures if t not in lockdown), texts
        if not lockdown:
            assert crashes and "plant: CRASH at t=" in veh.v["plant"].stderr_now(), texts
        for name, value in {**ENVELOPE_FC, **read_gains(PSO).to_params()}.items():  # that fly
            c.param_set(name, value)
        fly_again(veh)
        alive(veh)


def test_in_real_time_the_crash_is_reported_and_the_next_arm_flies(tmp_path: Path) -> None:
    # The plant's real-time loop (physics on the wall clock, no lockstep answers): the same
    # report, hold and reset.
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp_path, ["--realtime", "--inject-nan-at-s", "4.0"], "off",
                fc_args=["--realtime"])
    try:
        # A host that starves the plant for a moment must not end this through the
        # stale-state failsafe instead.
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none",
                             params={"COM_STALE_T": 5.0, "COM_PLNT_LOSS_T": 10.0})
        c = MavClient(gcs)
        c.wait_heartbeat(20.0)
        wait_armable(c)
        c.arm()
        c.takeoff(3.0)
        texts = crash_texts(c, 30.0)
        assert "Vehicle crashed: state not finite: disarmed" in texts, texts
        assert v["plant"].proc.poll() is None
        c.arm(force=True)  # a crash refuses a plain arm until a reboot (COM_ARM_CRASH)
        c.takeoff(1.0)
        wait_msg(c, "LOCAL_POSITION_NED", lambda m: m.z < -0.8, 30.0, "a climb through 0.8 m")
        assert "armed again at t=" in v["plant"].stderr_now()
        assert v["plant"].proc.poll() is None and v["fc"].proc.poll() is None
    finally:
        sitl.__exit__(None, None, None)
        gcs.close()


def test_on_the_ekf_a_crash_then_a_reboot_gives_a_vehicle_that_flies_the_next_mission(
        tmp_path: Path) -> None:
    """Flying the EKF (px4-gazebo sensors): a crash; at rest the estimator starts again and
    aligns (the estimate back on the ground, AHRS healthy) while arming stays refused for
    the crash; `quad-gcs reboot` clears it, ready within the bound; the next mission flies."""
    AHRS = int(ml.MAV_SYS_STATUS_AHRS)
    PREARM = int(ml.MAV_SYS_STATUS_PREARM_CHECK)
    # Paced (4x), the fault at 30 s of sim time: unpaced, a loaded machine let the plant
    # reach the fault before the vehicle had been seen ready (a crash on the ground).
    with Vehicle(tmp_path, pacing=["--speed", "4", "--inject-nan-at-s", "30.0"], paused=False,
                 sensors="px4-gazebo", estimator="ekf") as veh:
        c = veh.client
        lat, lon = 47.397742, 8.545594  # the plant's home
        c.mission_upload((
            MissionItem(ml.MAV_CMD_NAV_TAKEOFF, lat_deg=lat, lon_deg=lon, alt_m=2.0),
            MissionItem(ml.MAV_CMD_NAV_WAYPOINT, lat_deg=lat + 2e-5, lon_deg=lon, alt_m=2.0),
            MissionItem(ml.MAV_CMD_NAV_LAND, lat_deg=lat + 2e-5, lon_deg=lon, alt_m=0.0)))
        veh.pause()  # armed well before 30 s
        try:
            c.arm()
            c.takeoff(5.0)
        finally:
            veh.resume()
        texts = crash_texts(c, 60.0)
        assert any(t.startswith("Vehicle crashed: state not finite") for t in texts), texts
        restarted = "At rest after the crash: estimator restarted"
        c.wait_for(lambda m: restarted in c.statustexts, 10.0, "the estimator's restart")
        t0 = time.monotonic()
        wait_msg(c, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & AHRS, 15.0,
                 "the new estimate aligned")
        print(f"crash: estimate aligned again {time.monotonic() - t0:.2f} s after the restart")
        # The new estimate settles on the ground, still (a SYS_STATUS sent before the restart
        # may still show AHRS healthy: wait for the position itself, with a deadline).
        wait_msg(c, "LOCAL_POSITION_NED", lambda m: abs(m.z) < 0.5 and abs(m.vz) < 0.2, 10.0,
                 "the estimate on the ground, still")
        status = wait_msg(c, "SYS_STATUS", lambda m: True, 5.0, "SYS_STATUS")
        assert not status.onboard_control_sensors_health & PREARM  # the crash refuses
        done = quad_gcs("--connect", veh.listen, "reboot")
        assert done.returncode == 0, done.stdout + done.stderr
        t0 = time.monotonic()
        wait_msg(c, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & PREARM, 15.0,
                 "ready after the reboot")
        ready_s = time.monotonic() - t0
        print(f"crash: ready to arm {ready_s:.2f} s after the reboot command")
        assert ready_s < CRASH_READY_BOUND_S
        c.arm()
        c.mission_start()
        wait_msg(c, "HEARTBEAT", lambda m: not m.base_mode & ARMED, 120.0, "the mission's end")
        assert "Mission finished, landed" in c.statustexts
        alive(veh)
