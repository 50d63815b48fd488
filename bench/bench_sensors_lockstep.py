"""Lockstep speed on sensors and the EKF as a ratio to the truth path (issue 13).

Flies the hover scenario unpaced (no disturbance, as `quad-sitl fly hover`) with the paper's
PSO gains, once on the truth path (``--sensors ideal --estimator truth``) and once on
``px4-gazebo`` sensors and the EKF, the two interleaved ``--repeat`` times (the machine's
state changes over minutes), and prints each run and the medians: simulated seconds per
wall second over the flight itself, from the plant's resume at the scenario's start to the
disarm seen after the landing (the same span on both paths; the EKF's alignment before it,
and the set-up while the clock is held, are not counted, whereas `quad-sitl fly`'s figure
counts both), and the plant's and the FC's CPU time over that span (less at the mercy of
other work on the machine than the wall time; spinning waits count as CPU). Then the CPU
time of one lockstep step on each path, plant and FC in this process without sockets,
which is what the lockstep speed is made of besides the wake-ups.

    PYTHONPATH=. python bench/bench_sensors_lockstep.py [--repeat 5] [--wait auto|spin|block]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from common import mavlink as ml
from common.errors import QuadError
from common.frames import Home
from groundstation.gcs.client import MavClient
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import Sitl, _fly_hover
from groundstation.sitl.runner import ProcessFailed
from groundstation.sitl.setup import load_params, resume_plant, wait_armable
from missions import read_gains

ROOT = Path(__file__).resolve().parents[1]
GAINS = ROOT / "missions/gains/paper-pso.parm"
PATHS = (("ideal", "truth"), ("px4-gazebo", "ekf"))
HOVER_S = 20.0
WARM_S = 1.0  # sim s the processes run before the timed span, at least


def _sim_time_s(client: MavClient) -> float:
    """The vehicle's sim time (s) as its LOCAL_POSITION_NED stream says."""
    m = client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0, "local position")
    return float(m.time_boot_ms) * 1e-3


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds process ``pid`` has used (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def flight_speed(tmp: Path, sensors: str, estimator: str,
                 wait: str) -> tuple[float, float, float]:
    """(simulated s, wall s, plant + FC CPU s) of one unpaced hover flight, resume to
    disarm."""
    params = read_gains(GAINS).to_params()
    with ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190) as gcs, \
            Sitl(tmp, ["--unpaced"], "off", start_paused=True, wait=wait, sensors=sensors,
                 estimator=estimator) as sitl:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none", params)
        c = MavClient(gcs)
        c.wait_heartbeat(30.0)
        load_params(c, params)
        # Both paths as quad-sitl fly does on the EKF: the clock runs until the vehicle may
        # arm (the EKF aligned) and for WARM_S at least, then is held while the flight is set
        # up, so both processes have run before the span timed (their first steps are slow).
        resume_plant(gcs, v["plant_port"])
        wait_armable(c)
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and
                   m.time_boot_ms >= WARM_S * 1e3, 30.0, "the warm-up")
        resume_plant(gcs, v["plant_port"], pause=True)
        time.sleep(0.3)  # the streams now carry the held state's time
        sim0 = _sim_time_s(c)
        t: dict[str, float] = {}

        pids = (v["plant"].proc.pid, v["fc"].proc.pid)

        def go() -> None:
            t["cpu"] = sum(map(_cpu_s, pids))
            resume_plant(gcs, v["plant_port"])
            t["start"] = time.monotonic()

        _fly_hover(c, HOVER_S, 120.0, go)
        wall = time.monotonic() - t["start"]
        cpu = sum(map(_cpu_s, pids)) - t["cpu"]
    log = read_flight_log(v["log"])
    armed = np.nonzero(log.column("armed")[:, 0] > 0.5)[0]
    return float(log.t_s[armed[-1]]) - sim0, wall, cpu


def step_cpu_us(sensors: str, estimator: str, steps: int = 1000) -> float:
    """CPU microseconds of one lockstep step, plant and FC in this process, armed after a
    take-off to 2 m: what the plant sends, the FC parses, takes, flies and logs (no sockets;
    the best of five runs of ``steps``)."""
    from common.airframe import QuadParams
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.stores import MissionStore
    from fc.vehicle.vehicle import build_vehicle
    from sim_plant.params import Disturbance
    from sim_plant.plant import Plant
    from sim_plant.sensors import load_profile

    home = Home()
    plant = Plant(QuadParams(), Disturbance("off"), 1000.0, 500.0, home,
                  sensors=load_profile(sensors, 500.0), seed=0)
    plant.warm_up()
    psock = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=250)
    fsock = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=1)
    reg = ParamRegistry(None)
    for name, value in read_gains(GAINS).to_params().items():
        reg.set(name, value)
    reg.set("EKF2_EN", 1.0 if estimator == "ekf" else 0.0)
    v = build_vehicle(reg, MissionStore(None), home, 1, ml.MemoryLink(1, 1), plant=fsock)
    v.flight.warm_up()

    def step() -> None:
        for msg in fsock._codec.parse_datagram(plant.packets(psock)):
            if v.on_plant(msg, time.monotonic()):
                v.control_tick(time.monotonic())
        for msg in psock._codec.parse_datagram(v.last_actuator):
            plant.command(msg)
        plant.advance()

    try:
        for _ in range(2500):  # the EKF aligns
            step()
        why = v.flight.arm(True) or v.flight.takeoff(2.0)
        if why:
            raise RuntimeError(why)
        best = float("inf")
        for _ in range(5):  # the best of five: other work on the machine only adds
            t0 = time.process_time()
            for _ in range(steps):
                step()
            best = min(best, time.process_time() - t0)
        return best / steps * 1e6
    finally:
        psock.close()
        fsock.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5, help="flights per path, interleaved")
    ap.add_argument("--wait", default="auto", choices=("auto", "spin", "block"))
    a = ap.parse_args()
    speeds: dict[tuple[str, str], list[float]] = {p: [] for p in PATHS}
    cpus: dict[tuple[str, str], list[float]] = {p: [] for p in PATHS}
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.repeat):
            for sensors, estimator in PATHS if i % 2 == 0 else PATHS[::-1]:  # no order bias
                try:
                    sim, wall, cpu = flight_speed(Path(d) / f"{sensors}-{i}", sensors, estimator,
                                             a.wait)
                except (QuadError, ProcessFailed) as exc:  # a loaded machine: say, go on
                    print(f"run {i}: {sensors} + {estimator}: failed: {exc}".splitlines()[0],
                          flush=True)
                    continue
                speeds[(sensors, estimator)].append(sim / wall)
                cpus[(sensors, estimator)].append(cpu / sim)
                print(f"run {i}: {sensors:10s} + {estimator:5s}: {sim:.2f} s simulated in "
                      f"{wall:.3f} s wall = {sim / wall:.1f} x real time; plant + FC CPU "
                      f"{cpu:.2f} s = {sim / cpu:.1f} simulated s per CPU s", flush=True)
    med = {p: statistics.median(s) if s else math.nan for p, s in speeds.items()}
    truth, ekf = med[PATHS[0]], med[PATHS[1]]
    print(f"median, lockstep wait {a.wait}: truth {truth:.1f} x, px4-gazebo + EKF {ekf:.1f} x; "
          f"ratio {ekf / truth:.2f} (goal >= 0.7)")
    cmed = {p: 1.0 / statistics.median(s) if s else math.nan for p, s in cpus.items()}
    print(f"median simulated s per plant + FC CPU s: truth {cmed[PATHS[0]]:.1f}, px4-gazebo + "
          f"EKF {cmed[PATHS[1]]:.1f}; ratio {cmed[PATHS[1]] / cmed[PATHS[0]]:.2f}")
    step_us = {p: step_cpu_us(*p) for p in PATHS}
    for p, us in step_us.items():
        print(f"one step's CPU, plant + FC in one process, {p[0]} + {p[1]}: {us:.1f} us "
              f"({0.002e6 / us:.1f} x real time if nothing else)")


if __name__ == "__main__":
    main()
