"""Our PSO and CS against the libraries people would use instead, on the same fitness.

    PYTHONPATH=. python bench/compare_peers.py [--seeds 10] [--budget 4000] [--only NAME,...]

Same batched fitness (hover, F = sum of ISEs + graded divergence penalty, default rates),
same box (log10 of the 12 gains in [-3, 3], i.e. ``--bounds wide-log``), same budget of
fitness evaluations, population 200 where the method has one. The final F of every method is
the minimum over the points it actually evaluated within the budget (counted by a wrapper,
not the library's own recommendation). Peers (bench-only extra ``.[bench]``):

- pyswarms GlobalBestPSO with the paper's w, c1, c2, ``bh_strategy="nearest"`` (clip)
- niapy CuckooSearch (pa 0.25, alpha 0.01), Task ``max_evals``; niapy evaluates one
  candidate per call, so it cannot use the batched simulator: its wall time shows that
- nevergrad CMA and TwoPointsDE, ask/tell in batches of 200 (``num_workers=200``), clipping
- scipy differential_evolution, ``vectorized=True``, ``updating="deferred"``, popsize 200
  (an explicit initial population), no polish

Writes ``bench/out/peers.json`` and ``bench/out/peers-convergence.png``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from groundstation.tuning.fitness import BatchFitness, FitnessSpec
from groundstation.tuning.optim import Box, make_optimizer, minimize

ROOT = Path(__file__).resolve().parent.parent
DIM, LO, HI, POP = 12, -3.0, 3.0, 200


class Budgeted:
    """Counts evaluations, records best-so-far after each call, refuses past the budget."""

    def __init__(self, f: Callable[[np.ndarray], np.ndarray], budget: int) -> None:
        self.f, self.budget = f, budget
        self.n, self.best = 0, np.inf
        self.evals: list[int] = []
        self.best_f: list[float] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        room = max(0, self.budget - self.n)
        out = np.full(x.shape[0], np.inf)
        if room:
            x_in = np.clip(x[:room], LO, HI)  # never fly gains outside the box
            out[:room] = self.f(x_in)
            self.n += min(room, x.shape[0])
            self.best = min(self.best, float(np.min(out[:room])))
            self.evals.append(self.n)
            self.best_f.append(self.best)
        return out


def ours(algo: str) -> Callable[[Budgeted, int, int], None]:
    def run(fb: Budgeted, budget: int, seed: int) -> None:
        opt = make_optimizer(algo, Box.uniform(LO, HI, DIM), np.random.default_rng(seed), POP)
        minimize(opt, fb, budget // POP)
    return run


def pyswarms_pso(fb: Budgeted, budget: int, seed: int) -> None:
    import pyswarms as ps

    np.random.seed(seed)  # noqa: NPY002 (pyswarms draws from numpy's global state)
    opt = ps.single.GlobalBestPSO(n_particles=POP, dimensions=DIM,
                                  options={"c1": 0.8, "c2": 1.2, "w": 0.8},
                                  bounds=(np.full(DIM, LO), np.full(DIM, HI)),
                                  bh_strategy="nearest")
    opt.optimize(fb, iters=budget // POP, verbose=False)


def niapy_cs(fb: Budgeted, budget: int, seed: int) -> None:
    from niapy.algorithms.basic import CuckooSearch
    from niapy.problems import Problem
    from niapy.task import Task

    class P(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(dimension=DIM, lower=LO, upper=HI)

        def _evaluate(self, x: np.ndarray) -> float:
            return float(fb(x[None, :])[0])

    CuckooSearch(population_size=POP, pa=0.25, alpha=0.01, seed=seed).run(
        Task(problem=P(), max_evals=budget))


def nevergrad(name: str) -> Callable[[Budgeted, int, int], None]:
    def run(fb: Budgeted, budget: int, seed: int) -> None:
        import nevergrad as ng

        param = ng.p.Array(shape=(DIM,)).set_bounds(LO, HI, method="clipping")
        param.random_state = np.random.RandomState(seed)
        opt = ng.optimizers.registry[name](parametrization=param, budget=budget,
                                           num_workers=POP)
        for _ in range(budget // POP):
            cands = [opt.ask() for _ in range(POP)]
            f = fb(np.stack([c.value for c in cands]))
            for c, v in zip(cands, f, strict=True):
                opt.tell(c, float(v))
    return run


def scipy_de(fb: Budgeted, budget: int, seed: int) -> None:
    from scipy.optimize import differential_evolution

    init = np.random.default_rng(seed).uniform(LO, HI, (POP, DIM))
    differential_evolution(lambda x: fb(x.T), [(LO, HI)] * DIM, init=init,
                           maxiter=budget // POP - 1, popsize=POP, polish=False, tol=0.0,
                           vectorized=True, updating="deferred", seed=seed)


METHODS: dict[str, Callable[[Budgeted, int, int], None]] = {
    "ours-pso": ours("pso"), "ours-cs": ours("cs"), "pyswarms-pso": pyswarms_pso,
    "niapy-cs": niapy_cs, "nevergrad-cma": nevergrad("CMA"),
    "nevergrad-twopointsde": nevergrad("TwoPointsDE"), "scipy-de": scipy_de,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=4000)
    ap.add_argument("--only", default="", help="comma-separated method names")
    ap.add_argument("--out", default=str(ROOT / "bench/out"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    names = [n for n in METHODS if not a.only or n in a.only.split(",")]
    fit = BatchFitness(FitnessSpec(log10=True))
    fit(np.zeros((2, DIM)))  # compile/load the kernels before timing anything
    doc: dict[str, object] = {"budget": a.budget, "population": POP, "box": [LO, HI],
                              "seeds": a.seeds, "methods": {}}
    path = out / "peers.json"
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("budget") == a.budget:
            doc["methods"] = old.get("methods", {})
    for name in names:
        runs = []
        for seed in range(a.seeds):
            fb = Budgeted(fit, a.budget)
            t0 = time.monotonic()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                METHODS[name](fb, a.budget, seed)
            wall = time.monotonic() - t0
            runs.append({"seed": seed, "F": fb.best, "n_evals": fb.n, "wall_s": wall,
                         "evals": fb.evals, "best_F": fb.best_f})
            print(f"{name} seed {seed}: F = {fb.best:.6g} ({fb.n} evals) {wall:.1f} s",
                  flush=True)
        fs = sorted(r["F"] for r in runs)
        doc["methods"][name] = {  # type: ignore[index]
            "median_F": statistics.median(fs), "min_F": fs[0], "max_F": fs[-1],
            "q25_F": float(np.quantile(fs, 0.25)), "q75_F": float(np.quantile(fs, 0.75)),
            "median_wall_s": statistics.median(r["wall_s"] for r in runs), "runs": runs}
        m = doc["methods"][name]  # type: ignore[index]
        print(f"== {name}: median F {m['median_F']:.6g} [{m['min_F']:.6g}, {m['max_F']:.6g}]"
              f" wall {m['median_wall_s']:.1f} s", flush=True)
        path.write_text(json.dumps(doc, indent=1) + "\n")
    plot(doc, out / "peers-convergence.png")


def plot(doc: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    grid = np.arange(POP, doc["budget"] + 1, POP)
    for name, m in doc["methods"].items():
        curves = []
        for r in m["runs"]:
            ev, bf = np.asarray(r["evals"]), np.asarray(r["best_F"])
            idx = np.searchsorted(ev, grid, side="right") - 1
            curves.append(np.where(idx >= 0, bf[np.maximum(idx, 0)], np.nan))
        c = np.asarray(curves)
        med = np.nanmedian(c, axis=0)
        (line,) = ax.semilogy(grid, med, label=f"{name} (median {m['median_F']:.3g})")
        ax.fill_between(grid, np.nanquantile(c, 0.25, axis=0), np.nanquantile(c, 0.75, axis=0),
                        color=line.get_color(), alpha=0.15)
    ax.set_xlabel("fitness evaluations")
    ax.set_ylabel("best F (hover), median and IQR over seeds")
    ax.set_title(f"hover, log10 gains in [-3, 3]^12, {doc['seeds']} seeds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
