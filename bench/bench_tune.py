"""Wall time of a paper-sized tuning run (200 x 20 on hover, 20 s flights at 1 kHz physics /
500 Hz control) on this machine, and where the time goes.

    PYTHONPATH=. python bench/bench_tune.py [--repeats 3]
    PYTHONPATH=. python bench/bench_tune.py --dask-only   # the same run over a LocalCluster

For PSO and CS, box ``paper`` and ``wide-log``, seed 0: total wall time (kernels already
compiled), time inside the batched fitness vs. in the optimiser, and the share of rollouts
that diverge (aborted early, so cheap). Writes ``bench/out/bench_tune.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from groundstation.tuning.fitness import BatchFitness, FitnessSpec
from groundstation.tuning.metrics import M_DIVERGED, M_DURATION
from groundstation.tuning.optim import Box, make_optimizer, minimize

ROOT = Path(__file__).resolve().parent.parent
BOXES = {"paper": (0.0, 50.0, False), "wide-log": (-3.0, 3.0, True)}


def one(algo: str, box_name: str, seed: int) -> dict[str, float]:
    lo, hi, log10 = BOXES[box_name]
    fit = BatchFitness(FitnessSpec(log10=log10))
    t_fit = 0.0
    n_div = 0
    sim_s = 0.0

    def f(x: np.ndarray) -> np.ndarray:
        nonlocal t_fit, n_div, sim_s
        t0 = time.perf_counter()
        m = fit.metrics(x)
        t_fit += time.perf_counter() - t0
        n_div += int(np.sum(m[..., M_DIVERGED] > 0.5))
        sim_s += float(np.sum(m[..., M_DURATION]))
        return fit.score(m)

    opt = make_optimizer(algo, Box.uniform(lo, hi, 12), np.random.default_rng(seed), 200)
    t0 = time.perf_counter()
    r = minimize(opt, f, 20)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "fitness_s": t_fit, "optimizer_s": wall - t_fit,
            "rollouts": r.n_evals, "diverged_share": n_div / r.n_evals,
            "simulated_s": sim_s, "sim_s_per_wall_s": sim_s / t_fit, "best_F": r.f}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dask-only", action="store_true",
                    help="PSO wide-log seed 0 through `quad-tune run --dask` on a 2-worker "
                         "LocalCluster (127.0.0.1), compared with the same run locally")
    a = ap.parse_args()
    if a.dask_only:
        dask_run()
        return
    BatchFitness(FitnessSpec())(np.zeros((2, 12)))  # compile / load the cached kernels
    out: dict[str, object] = {"cpus": os.cpu_count(), "runs": {}}
    for algo in ("pso", "cs"):
        for box in BOXES:
            reps = [one(algo, box, 0) for _ in range(a.repeats)]
            med = {k: statistics.median(r[k] for r in reps) for k in reps[0]}
            out["runs"][f"{algo}-{box}"] = {"median": med, "repeats": reps}  # type: ignore[index]
            print(f"{algo}-{box}: wall {med['wall_s']:.2f} s (fitness {med['fitness_s']:.2f} s, "
                  f"optimiser {med['optimizer_s']:.3f} s), diverged "
                  f"{100 * med['diverged_share']:.0f} %, {med['sim_s_per_wall_s']:.0f} "
                  f"simulated s per wall s, best F {med['best_F']:.5g}", flush=True)
    # The cost of one full 20 s flight: 200 copies of the Table II PSO gains (all stable).
    from missions import PAPER_PSO

    fit = BatchFitness(FitnessSpec())
    g = np.tile(PAPER_PSO.as_array(), (200, 1))
    ts = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        fit(g)
        ts.append(time.perf_counter() - t0)
    out["stable_batch_200_s"] = statistics.median(ts)
    print(f"200 stable 20 s hover flights: {statistics.median(ts):.2f} s "
          f"(a paper-sized run of only stable flights: ~{20 * statistics.median(ts):.0f} s)")
    (ROOT / "bench/out").mkdir(parents=True, exist_ok=True)
    (ROOT / "bench/out/bench_tune.json").write_text(json.dumps(out, indent=2) + "\n")


def dask_run() -> None:
    import tempfile

    from distributed import LocalCluster
    from rich.console import Console

    from groundstation.tuning.cli import build_parser

    res = {}
    with tempfile.TemporaryDirectory() as tmp, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address="127.0.0.1:0") as cluster:
        for mode in ("local", "dask"):
            out = Path(tmp) / f"{mode}.parm"
            argv = ["run", "--algo", "pso", "--bounds", "wide-log", "--seed", "0",
                    "--no-progress", "-o", str(out)]
            if mode == "dask":
                argv += ["--dask", cluster.scheduler_address]
            args = build_parser().parse_args(argv)
            args.func(args, Console(quiet=True))
            res[mode] = json.loads(out.with_suffix(".json").read_text())
    same = (res["local"]["best_F"] == res["dask"]["best_F"]
            and res["local"]["history"] == res["dask"]["history"])
    for mode, d in res.items():
        print(f"{mode}: best F {d['best_F']!r}, wall {d['wall_time_s']:.2f} s")
    print(f"dask result identical to local: {same}")


if __name__ == "__main__":
    main()
