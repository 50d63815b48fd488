"""SITL end to end (issue 4): real plant and FC processes exchanging MAVLink over UDP on
127.0.0.1, driven by a real MAVLink client. Every child is ended by its PID (Sitl.__exit__),
every wait has a deadline."""

from __future__ import annotations

import json
import math
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from groundstation.sitl import runner
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import _fly_mission, lockstep_wait
from missions import mission_path, read_gains
from tests.sitl_helpers import PSO, Vehicle

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]


def fly_circle(tmp: Path, wait: str = "auto") -> Path:
    veh = Vehicle(tmp, wait=wait)
    try:
        assert veh.sitl.wait == wait
        for name, value in read_gains(PSO).to_params().items():
            veh.client.param_set(name, value)
        _fly_mission(veh.client, mission_path("circle_land"), 120.0, veh.resume)
        assert any("Landing detected" in t for t in veh.client.statustexts)
        return Path(veh.v["log"])
    finally:
        veh.close()


def test_circle_land_flight_is_tracked_lands_disarms_and_repeats(tmp_path: Path) -> None:
    # Once with plant and FC polling on a CPU each, once sleeping on one CPU: how they wait
    # for each other must not change the flight.
    log_a = read_flight_log(fly_circle(tmp_path / "a", "spin" if len(os.sched_getaffinity(0))
                                       >= 2 else "block"))
    log_b = read_flight_log(fly_circle(tmp_path / "b", "block"))
    # The scenario was flown: mission mode, then disarmed on the ground.
    start = log_a.first_tick(4, 4)
    assert start is not None
    armed = log_a.column("armed")[:, 0] > 0.5
    assert armed[start] and not armed[-1]
    x, ref = log_a.column("x"), log_a.column("ref")
    flown = armed.copy()
    err = np.linalg.norm(x[flown, 3:6] - ref[flown, 0:3], axis=1)
    assert err.max() < 0.05  # metres: stated tracking bound without disturbance
    assert x[-1, 5] < 0.05  # on the ground
    # Lockstep, started at a known instant: two runs log the same flight, tick for tick,
    # whether the processes spin or sleep while waiting for each other.
    n = min(len(log_a.t_s), len(log_b.t_s))
    assert n > 9000
    np.testing.assert_array_equal(log_a.rows[:n], log_b.rows[:n])
    np.testing.assert_array_equal(log_a.t_s[:n], log_b.t_s[:n])


def run_cli(*args: str, timeout: float = 200) -> subprocess.CompletedProcess[str]:
    return runner.run(list(args), timeout)


def test_offboard_hover_matches_offline_eval(tmp_path: Path) -> None:
    rep = tmp_path / "rep"
    fly = run_cli("groundstation.sitl.launcher", "fly", "hover", "--gains", str(PSO), "--report",
                  str(rep))
    assert fly.returncode == 0, fly.stdout + fly.stderr
    doc = json.loads((rep / "report.json").read_text())
    ev = run_cli("groundstation.tuning.cli", "eval", "--gains", str(PSO), "--scenario", "hover",
                 "--json", str(tmp_path / "eval.json"))
    assert ev.returncode == 0, ev.stdout + ev.stderr
    offline = json.loads((tmp_path / "eval.json").read_text())["runs"]["paper-pso"]["metrics"]
    for axis in ("roll", "pitch", "yaw", "x", "y", "z"):
        assert doc["sitl"][axis]["ise"] == pytest.approx(offline[axis]["ise"], rel=0.05)
    assert doc["verdict"] == "agree"
    assert (rep / "hover-sitl.png").stat().st_size > 10_000


def test_plant_killed_in_flight_is_noticed_within_half_a_second(tmp_path: Path) -> None:
    veh = Vehicle(tmp_path, pacing=["--speed", "1.0"], paused=False)
    try:
        c = veh.client
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        c.command_long(ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, 2.0))
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.5, 20.0,
                   "climb through 0.5 m")
        plant = veh.v["plant"]
        plant.proc.kill()
        killed = time.monotonic()
        c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Plant link lost" in m.text,
                   5.0, "plant-lost STATUSTEXT")
        noticed = time.monotonic() - killed
        hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0, "heartbeat")
        assert not hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED  # stopped commanding
        # COM_PLNT_LOSS_T is 0.5 s; the FC checks every 5 ms: allow the GCS poll and delivery.
        assert noticed < 0.5 + 0.1, noticed
        from tests.figures import record

        record("plant_killed_in_flight", detect_s=round(noticed, 3), outcome="disarmed")
    finally:
        veh.close()


def test_metrics_of_sitl_equal_offline_within_5_percent_with_disturbance(tmp_path: Path) -> None:
    rep = tmp_path / "rep"
    fly = run_cli("groundstation.sitl.launcher", "fly", "circle_land", "--gains", str(PSO),
                  "--disturbance", "paper", "--report", str(rep))
    assert fly.returncode == 0, fly.stdout + fly.stderr
    doc = json.loads((rep / "report.json").read_text())
    assert max(doc["ise_rel_diff"].values()) < 0.05
    assert doc["sitl"]["x"]["ise"] > 0.05  # the disturbance was really applied
    # The report tells the flight's own wall time (sim time 0 to the disarm) apart from
    # the run's, start-up and set-up included, and how the processes waited.
    assert 0 < doc["flight_wall_s"] < doc["wall_s"]
    # What auto means on this machine, beside other SITLs or not (test_lockstep_wait.py).
    assert doc["lockstep_wait"] == lockstep_wait("auto", ["--unpaced"], 1)
    assert f"lockstep {doc['lockstep_wait']}" in fly.stdout
