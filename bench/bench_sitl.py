"""Benchmarks of the SITL slice (issue 4).

1. Lockstep speed of the circle_land flight (unpaced): simulated seconds per wall second
   at 500 Hz, from the plant's resume to the FC's auto-disarm; --repeat runs for each
   way of waiting, interleaved, each printed (spin: a CPU each, polling, what quad-sitl
   fly does on two CPUs; block: both on one CPU, sleeping).
2. Where the time of one tick goes: each piece of the plant's and the FC's per-tick work,
   timed on its own in this process.
3. Real-time mode at 500 Hz for --seconds (default 60): tick period p50/p99, |jitter| p99
   and overruns, from the FC's own report; once with normal scheduling, once with plant
   and FC at SCHED_FIFO --rt-priority.

    PYTHONPATH=. python bench/bench_sitl.py [--seconds 60] [--rt-priority 50] [--repeat 3]
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil import actuator_fields, exact_state, state_packets
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner as procs
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import Sitl, _fly_mission, resume_plant, wait_armable
from missions import mission_path, read_gains
from sim_plant.dynamics import new_work, rk4_advance
from sim_plant.params import Disturbance, initial_state

ROOT = Path(__file__).resolve().parents[1]


def lockstep_speed(tmp: Path, wait: str = "auto") -> tuple[float, float, float]:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    with Sitl(tmp, ["--unpaced"], "paper", start_paused=True, wait=wait) as sitl:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
        c = MavClient(gcs)
        c.wait_heartbeat(30)
        for name, value in read_gains(ROOT / "missions/gains/paper-pso.parm").to_params().items():
            c.param_set(name, value)
        wait_armable(c)  # the HEARTBEAT comes at once, before the plant's first state
        t = {}

        def resume() -> None:
            resume_plant(gcs, v["plant_port"])
            t["start"] = time.monotonic()

        _fly_mission(c, mission_path("circle_land"), 120.0, resume)
        wall = time.monotonic() - t["start"]
    gcs.close()
    log = read_flight_log(v["log"])
    armed = log.column("armed")[:, 0] > 0.5
    sim = float(log.t_s[np.nonzero(armed)[0][-1]])
    return sim, wall, sim / wall


def per_tick_costs() -> list[tuple[str, float]]:
    """Microseconds of CPU of each piece of one lockstep tick, measured alone (best of 5)."""
    n = 3000
    x = initial_state((0.3, 0.2, 2.0))
    plane = LocalTangentPlane(Home())
    p, d, work = QuadParams().as_array(), Disturbance("paper").as_array(), new_work()
    w = np.full(4, 231.0)
    sock = ml.UdpLink(bind=("127.0.0.1", 0))
    bufs = state_packets(sock, x, 2000, plane)
    reg = ParamRegistry(None)
    fl = Flight(reg, Home())
    fl.set_state(x[:12], 0.0)
    fl.armed = True
    fl.warm_up()
    act_buf = sock.pack_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(2000, w, 400.0, True,
                                                                         True))
    parser = ml.UdpLink(bind=("127.0.0.1", 0))
    msgs = parser._codec.parse_datagram(bufs)
    framer = RecordFramer()
    rows: list[tuple[str, float]] = []

    def t(label: str, fn: object) -> None:
        timer = timeit.Timer(fn, timer=time.process_time)  # type: ignore[arg-type]
        rows.append((label, min(timer.repeat(number=n, repeat=5)) / n * 1e6))

    t("plant: 2 RK4 physics steps (one numba call from Python)",
      lambda: rk4_advance(x, w, 0.0, 2, 1e-3, p, d, work))
    t("plant: the 3 state messages packed from field values", lambda: state_packets(
        sock, x, 2000, plane))
    t("plant: parse HIL_ACTUATOR_CONTROLS", lambda: parser._codec.parse_datagram(act_buf))
    t("fc: parse the 3 state messages", lambda: parser._codec.parse_datagram(bufs))
    t("fc: STATE64 -> state", lambda: exact_state(msgs[0]))
    t("fc: flight tick (reference + SMC kernel + mode logic)", lambda: fl.tick())
    t("fc: HIL_ACTUATOR_CONTROLS packed from field values", lambda: sock.pack_fields(
        "HIL_ACTUATOR_CONTROLS", actuator_fields(2000, w, 400.0, True, True)))
    t("fc: log record framed (DEBUG_FLOAT_ARRAY, one compiled call)", lambda: sock.pack_compiled(
        lambda seq, sysid, compid: framer.frame(0, True, (4, 4), fl.x, fl.ref, fl.out, seq,
                                                sysid, compid)))
    sock.close()
    parser.close()
    return rows


def realtime(seconds: float, tmp: Path, rt_priority: int = 0) -> str:
    prio = ["--rt-priority", str(rt_priority)]
    plant = procs.start("plant-rt", ["sim_plant", "--port", "0", "--realtime", *prio], tmp)
    fc = procs.start("fc-rt", ["fc", "--realtime", *prio,
                               "--plant", f"127.0.0.1:{plant.ready['port']}",
                               "--gcs-target", "none", "--api-target", "none", "--listen", "none",
                               "--state-dir", str(tmp / "fc")], tmp)
    try:
        time.sleep(seconds)
    finally:
        fc.stop()
        plant.stop()
    text = fc.stderr_tail(50)
    m = re.search(r"fc: realtime ticks.*", text)
    return m.group(0) if m else text


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rt-priority", type=int, default=50,
                    help="the second real-time run's SCHED_FIFO priority")
    ap.add_argument("--repeat", type=int, default=3, help="lockstep runs per way of waiting")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for i in range(a.repeat):  # interleaved: the machine's state changes over minutes
            for wait in ("spin", "block"):
                sim, wall, speed = lockstep_speed(Path(d) / f"lockstep-{wait}-{i}", wait)
                print(f"lockstep circle_land (unpaced, paper disturbance, {wait}): {sim:.2f} s "
                      f"simulated in {wall:.3f} s wall = {speed:.1f} x real time = "
                      f"{speed * 500:.0f} control ticks/s", flush=True)
        total = 0.0
        for name, us in per_tick_costs():
            total += us
            print(f"  {us:7.1f} us  {name}")
        print(f"  {total:7.1f} us  sum of the pieces (the rest: sockets, select, wake-ups)")
        for prio in (0, a.rt_priority):
            print(f"real time, --rt-priority {prio}: "
                  + realtime(a.seconds, Path(d) / f"rt{prio}", prio))


if __name__ == "__main__":
    main()
