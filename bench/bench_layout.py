"""Trees side by side in one run (issue 12's before/after): the lockstep SITL speed
of `make demo`'s flight and the batched rollout throughput, each tree in its own processes
with its own PYTHONPATH, runs interleaved (before, after, after, before, ...) so that the machine's
drift hits all alike.

    git worktree add /tmp/before <commit>
    PYTHONPATH=. python bench/bench_layout.py --tree before=/tmp/before --tree after=. \
        [--tree NAME=PATH ...] [--repeat 3]

Lockstep: `quad-sitl fly circle_land --gains missions/gains/paper-pso.parm --disturbance
paper` (the demo), speed = simulated seconds / the flight's own wall time (report.json
``sim_s / flight_wall_s``). Batched: hover, N = 200 candidates near Table II's PSO gains,
best of 3 `evaluate_batch` calls, particle-steps per second. Each tree is driven through
its own entry points, found by what the tree holds, so the script needs nothing of either
tree's internals.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

BATCH_SNIPPET = """
import math, time, numpy as np
try:
    from groundstation.tuning.scenarios import hover
    from groundstation.tuning.sim import evaluate_batch
except ImportError:
    from groundstation.scenarios import hover
    from groundstation.sim import evaluate_batch
from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
scn = hover()
rng = np.random.default_rng(200)
g = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K) * rng.uniform(0.8, 1.2, (200, 12))
evaluate_batch(scn, g[:2])
best = math.inf
for _ in range(3):
    t = time.perf_counter(); evaluate_batch(scn, g); best = min(best, time.perf_counter() - t)
print(200 * int(scn.duration_s * 1000) / best)
"""


def launcher_module(tree: Path) -> str:
    if (tree / "groundstation/sitl/launcher.py").exists():
        return "groundstation.sitl.launcher"
    return "groundstation.sitl_cli"


def run(tree: Path, argv: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.run([sys.executable, *argv], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=timeout_s, check=False)


def lockstep_speed(tree: Path) -> tuple[float, str, dict[str, float]]:
    with tempfile.TemporaryDirectory() as d:
        p = run(tree, ["-m", launcher_module(tree), "fly", "circle_land", "--gains",
                       "missions/gains/paper-pso.parm", "--disturbance", "paper",
                       "--report", d], 600)
        if p.returncode != 0:
            raise SystemExit(f"{tree}: quad-sitl fly failed: {p.stderr[-2000:]}")
        doc = json.loads((Path(d) / "report.json").read_text())
    ise = {k: v["ise"] for k, v in doc["sitl"].items() if isinstance(v, dict) and "ise" in v}
    return doc["sim_s"] / doc["flight_wall_s"], doc["lockstep_wait"], ise


def batch_rate(tree: Path) -> float:
    p = run(tree, ["-c", BATCH_SNIPPET], 600)
    if p.returncode != 0:
        raise SystemExit(f"{tree}: batched rollout failed: {p.stderr[-2000:]}")
    return float(p.stdout.split()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=PATH",
                    help="a checkout to measure (repeat; the first is the reference)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    trees: dict[str, Path] = {}
    for item in a.tree:
        name, sep, path = item.partition("=")
        if not sep or not name or not Path(path).is_dir():
            ap.error(f"--tree {item!r}: expected NAME=PATH of a checkout")
        trees[name] = Path(path).resolve()
    speed: dict[str, list[float]] = {k: [] for k in trees}
    rate: dict[str, list[float]] = {k: [] for k in trees}
    ises: dict[str, dict[str, float]] = {}
    for i in range(a.repeat):
        # in turn first and last: a run right after another can run faster (bench_tick)
        order = list(trees.items())
        for name, tree in (order if i % 2 == 0 else order[::-1]):
            s, wait, ises[name] = lockstep_speed(tree)
            speed[name].append(s)
            r = batch_rate(tree)
            rate[name].append(r)
            print(f"run {i + 1} {name:6s}: lockstep {s:5.1f} x real time ({wait}), "
                  f"batched {r / 1e6:5.2f} M particle-steps/s", flush=True)
    for name in trees:
        print(f"{name:6s}: lockstep median {statistics.median(speed[name]):.1f} x "
              f"(runs {', '.join(f'{s:.1f}' for s in speed[name])}); batched median "
              f"{statistics.median(rate[name]) / 1e6:.2f} M/s "
              f"(runs {', '.join(f'{r / 1e6:.2f}' for r in rate[name])})")
    first = next(iter(trees))
    for name in trees:
        if name != first:
            same = ises[name] == ises[first]
            print(f"SITL ISE of the demo flight, {name} identical to {first}: {same}")
            if not same:
                print(json.dumps({first: ises[first], name: ises[name]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
