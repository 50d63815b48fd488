"""Issue 3 experiment: PSO and CS with the paper's settings (200 x 20) on hover, 10 seeds.

    PYTHONPATH=. python bench/tuning_experiment.py [--seeds 10] [--out bench/out/tuning]

For each algorithm and each search box (``paper`` = [0, 50]^12, ``wide-log`` = log10 gains in
[-3, 3]^12) runs ``quad-tune run`` in-process for seeds 0..S-1, keeps every .parm/.json in
``--out``, compares the final F with that of the Table II PSO gains on our plant, and copies
the best PSO and best CS run to ``missions/gains/tuned-pso.parm`` / ``tuned-cs.parm`` (+ .json).
A summary is written to ``<out>/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
from pathlib import Path

from rich.console import Console

from groundstation.tuning.cli import build_parser
from groundstation.tuning.fitness import BatchFitness, FitnessSpec
from missions import PAPER_CS, PAPER_PSO

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default=str(ROOT / "bench/out/tuning"))
    ap.add_argument("--no-ship", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    console = Console(quiet=True)
    nominal = BatchFitness(FitnessSpec())
    ref = {"paper-pso": float(nominal(PAPER_PSO.as_array())[0]),
           "paper-cs": float(nominal(PAPER_CS.as_array())[0])}
    summary: dict[str, object] = {"reference_F": ref, "runs": {}}
    best: dict[str, tuple[float, Path]] = {}
    for bounds in ("wide-log", "paper"):
        for algo in ("pso", "cs"):
            key = f"{algo}-{bounds}"
            rows = []
            for seed in range(a.seeds):
                parm = out / f"{key}-s{seed}.parm"
                args = build_parser().parse_args(
                    ["run", "--algo", algo, "--bounds", bounds, "--seed", str(seed),
                     "--no-progress", "-o", str(parm)])
                args.func(args, console)
                doc = json.loads(parm.with_suffix(".json").read_text())
                stable = not any(r["diverged"] for r in doc["best_metrics"]["hover:off"])
                rows.append({"seed": seed, "F": doc["best_F"], "wall_s": doc["wall_time_s"],
                             "stable": stable, "history": doc["history"]["best_F"]})
                print(f"{key} seed {seed}: F = {doc['best_F']:.6g} stable {stable} "
                      f"{doc['wall_time_s']:.1f} s", flush=True)
                if stable and (algo not in best or doc["best_F"] < best[algo][0]):
                    best[algo] = (doc["best_F"], parm)
            fs = [r["F"] for r in rows]
            summary["runs"][key] = {  # type: ignore[index]
                "seeds": rows, "median_F": statistics.median(fs), "min_F": min(fs),
                "max_F": max(fs), "n_stable": sum(r["stable"] for r in rows),
                "n_below_paper_pso": sum(f < ref["paper-pso"] for f in fs),
                "median_wall_s": statistics.median(r["wall_s"] for r in rows)}
            s = summary["runs"][key]  # type: ignore[index]
            print(f"== {key}: median F {s['median_F']:.6g} [{s['min_F']:.6g}, "
                  f"{s['max_F']:.6g}], stable {s['n_stable']}/{a.seeds}, below paper-pso "
                  f"({ref['paper-pso']:.6g}) {s['n_below_paper_pso']}/{a.seeds}", flush=True)
    summary["shipped"] = {k: str(v[1]) for k, v in best.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if not a.no_ship:
        for algo, (_, parm) in best.items():
            dst = ROOT / "missions/gains" / f"tuned-{algo}.parm"
            shutil.copyfile(parm, dst)
            shutil.copyfile(parm.with_suffix(".json"), dst.with_suffix(".json"))
            print(f"shipped {parm} -> {dst}")


if __name__ == "__main__":
    main()
