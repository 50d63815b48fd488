"""Benchmark of the offline rollouts on sensors and the EKF (issue 13), beside the truth path.

1. Batched rollouts (N candidates, hover, 20 s at 500 Hz, the paper's PSO gains jittered):
   the truth path (groundstation.tuning.rollout), then ideal and px4-gazebo sensors with the
   EKF (groundstation.tuning.rollout_sensors, with the 5 s ground alignment before the
   scenario), in particle-steps/s: control ticks flown (alignment included) per second,
   best of ``--repeat``, all cores.
2. A paper-sized tuning run (PSO, 200 particles x 20 iterations, hover, log box, seed 0) on
   the truth path and on px4-gazebo + EKF, wall time of the optimiser (kernels compiled
   first), as `quad-tune run` does it.

    PYTHONPATH=. python bench/bench_rollout_sensors.py [--quick] [--json FILE]

The machine's other load shows in every figure alike: the ratio to the truth path, measured
in the same run, is the portable number.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.tuning import cli as tune_cli  # noqa: E402
from groundstation.tuning import run as tune_run  # noqa: E402
from groundstation.tuning.fitness import BatchFitness  # noqa: E402
from groundstation.tuning.metrics import M_DIVERGED  # noqa: E402
from groundstation.tuning.scenarios import hover  # noqa: E402
from groundstation.tuning.sim import ALIGN_S, Sensing, evaluate_batch  # noqa: E402
from missions import PAPER_PSO  # noqa: E402

RATE_HZ = 500.0


def batched(n: int, repeat: int) -> dict[str, Any]:
    scn = hover()
    rng = np.random.default_rng(0)
    g = PAPER_PSO.as_array() * rng.uniform(0.9, 1.1, (n, 12))
    cases = {"truth": None, "ideal+ekf": Sensing("ideal", "ekf", 0, align_s=ALIGN_S),
             "px4-gazebo+ekf": Sensing("px4-gazebo", "ekf", 0, align_s=ALIGN_S)}
    out: dict[str, Any] = {"n": n, "scenario_s": scn.duration_s, "align_s": ALIGN_S}
    for label, sensing in cases.items():
        evaluate_batch(scn, g[:2], sensing=sensing)  # compile / load the kernels
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            m = evaluate_batch(scn, g, sensing=sensing)
            best = min(best, time.perf_counter() - t0)
        ticks = (scn.duration_s + (0.0 if sensing is None else sensing.ground_s)) * RATE_HZ
        out[label] = {"wall_s": best, "particle_steps_per_s": n * ticks / best,
                      "scenario_steps_per_s": n * scn.duration_s * RATE_HZ / best,
                      "diverged": int((m[:, M_DIVERGED] > 0.5).sum())}
        print(f"{label:15s} N={n}: {best:.3f} s, {n * ticks / best / 1e6:.2f} M particle-steps/s "
              f"({n * scn.duration_s * RATE_HZ / best / 1e6:.2f} M scenario steps/s)", flush=True)
    truth = out["truth"]["wall_s"]
    for label in ("ideal+ekf", "px4-gazebo+ekf"):
        out[label]["wall_vs_truth"] = out[label]["wall_s"] / truth
    return out


def tuning(particles: int, iterations: int, extra: list[str]) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        args = tune_cli.build_parser().parse_args(
            ["run", "--algo", "pso", "--particles", str(particles), "--iterations",
             str(iterations), "--no-progress", "-o", os.path.join(tmp, "t.parm"), *extra])
    fitness = BatchFitness(tune_run.build_spec(args))
    fitness(np.zeros((2, 12)))  # compile / load the kernels
    res, wall = tune_run.tune(args, fitness)
    return {"particles": particles, "iterations": iterations, "options": extra,
            "wall_s": wall, "best_F": res.f, "rollouts": res.n_evals}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="N = 50, a 50 x 4 tuning run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    n, (p, it) = (50, (50, 4)) if a.quick else (200, (200, 20))
    doc: dict[str, Any] = {"cpus": len(os.sched_getaffinity(0)), "load": os.getloadavg()}
    doc["batched"] = batched(n, a.repeat)
    doc["tuning"] = {}
    for label, extra in (("truth", []),
                         ("px4-gazebo+ekf", ["--sensors", "px4-gazebo", "--estimator", "ekf"])):
        r = tuning(p, it, extra)
        doc["tuning"][label] = r
        print(f"PSO {p} x {it} hover, {label}: {r['wall_s']:.1f} s, best F {r['best_F']:.4g}",
              flush=True)
    doc["tuning"]["ratio"] = doc["tuning"]["px4-gazebo+ekf"]["wall_s"] / \
        doc["tuning"]["truth"]["wall_s"]
    print(f"load average at the start {doc['load'][0]:.2f} on {doc['cpus']} CPUs")
    if a.json:
        Path(a.json).write_text(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
