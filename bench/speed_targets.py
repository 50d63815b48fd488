"""Issue 23's speed targets, side by side in one run (this machine is noisy, so the figures
are only compared within a run): for each of ``--rounds`` interleaved rounds,

1. the ceiling: two bare Python processes bouncing one datagram, a CPU each, polling
   (bench_pingpong.round_trip_us): one round trip = one lockstep tick at best;
2. lockstep circle_land on the truth path at 500 Hz, unpaced, as `quad-sitl fly` flies it
   (bench_sitl.lockstep_speed): x real time and ticks/s, and that as a share of (1);
3. the hover flight on px4-gazebo sensors and the EKF against the truth path
   (bench_sensors_lockstep.flight_speed): the ratio of their speeds;
4. batched rollouts, hover, N = 200 candidates (bench_core.batched): particle-steps/s.

Then the medians against the targets (>= 100 x real time, >= 50 % of the ceiling, EKF >=
0.7 of truth, >= 20 M particle-steps/s).

    PYTHONPATH=. python bench/speed_targets.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from pathlib import Path

from bench.bench_core import batched
from bench.bench_pingpong import round_trip_us
from bench.bench_sensors_lockstep import flight_speed
from bench.bench_sitl import lockstep_speed

CTRL_RATE_HZ = 500.0
ROUND_TRIPS = 50_000
TARGETS = {"x real time": 100.0, "share of the ceiling": 0.5, "EKF / truth": 0.7,
           "M particle-steps/s": 20.0}


def one_round(tmp: Path, cpus: tuple[int, int]) -> dict[str, float]:
    """The four figures of one round (the flights in ``tmp``)."""
    rtt_us = round_trip_us(ROUND_TRIPS, True, cpus)
    sim, wall, speed = lockstep_speed(tmp / "circle", "auto")
    truth_sim, truth_wall, _ = flight_speed(tmp / "truth", "ideal", "truth", "auto")
    ekf_sim, ekf_wall, _ = flight_speed(tmp / "ekf", "px4-gazebo", "ekf", "auto")
    steps_per_s, _ = batched(200, 3)
    ceiling = 1e6 / rtt_us
    return {"ceiling ticks/s": ceiling, "x real time": speed,
            "ticks/s": speed * CTRL_RATE_HZ,
            "share of the ceiling": speed * CTRL_RATE_HZ / ceiling,
            "EKF / truth": (ekf_sim / ekf_wall) / (truth_sim / truth_wall),
            "M particle-steps/s": steps_per_s / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    pair = (cpus[0], cpus[-1])
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory(prefix="speed-") as d:
        for i in range(a.rounds):
            row = one_round(Path(d) / f"round{i}", pair)
            rows.append(row)
            print(f"round {i}: " + ", ".join(f"{k} {v:.3g}" for k, v in row.items()),
                  flush=True)
    for name in rows[0]:
        med = statistics.median(r[name] for r in rows)
        target = TARGETS.get(name)
        verdict = "" if target is None else \
            f" (target >= {target:g}: {'met' if med >= target else 'not met'})"
        print(f"median {name}: {med:.3g}{verdict}")


if __name__ == "__main__":
    main()
