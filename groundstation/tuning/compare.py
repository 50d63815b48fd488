"""`quad-tune compare`: every controller tuned the same way, evaluated the same way.

    quad-tune compare [--controllers smc,pid,...] [--seeds 5] [--population 30]
                      [--iterations 15] [--case hover:off --case circle_land:paper]
                      [--robust 8] [--sensors px4-gazebo --estimator ekf] [-o DIR]
    quad-tune compare --reproduce-issue-table

For each controller of fc.core.controllers (``CONTROLLERS``) and each of PSO and cuckoo
search, seeds 0..N-1: tune the controller's gains (its own slots and search box: log10 of
each gain where the box says so) on one fitness (the sum over ``--case`` of F, eq 53 with the
divergence penalty) with the same budget (population x iterations evaluations); then fly
each tuned set on the evaluation scenarios (:data:`EVAL_CASES`) and on circle_land under the
paper's disturbance over ``--robust`` plant variations (mass and inertia +-20 %, disturbance
amplitude 0.5-1.5, fitness.sample_variations, seed 0: the same plants for every set).

Per set and scenario: the metrics row (F, ISE and residual per axis, control TV), the
chattering columns (metrics.chattering_from_trace: rotor-command power above 20 Hz,
sliding-surface sign changes per second) and each ISE as a ratio to the physical reference
(groundstation.tuning.reference). Over the seeds: median and interquartile range
(nearest-rank quantiles: a diverged run's residual, TV and ISE ratio are infinite), and a
two-sided Mann-Whitney U test (scipy.stats.mannwhitneyu, exact for small samples; a
diverged run's F carries the graded penalty, so it ranks last) of F
between PSO-SMC and PSO-PID per scenario (and CS-SMC against CS-PID). Written: DIR/compare.md,
DIR/compare.json, a `.parm` per tuned set, the figures (report.plots) of the median sets.
With ``--sensors``/``--estimator`` everything is tuned and flown on sensors and the EKF.

``--reproduce-issue-table`` flies the issue's table, the 2 s claim measured (claims.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rich.console import Console

from fc.core.config import configs_from_params
from fc.core.controllers import CONTROLLERS, ControllerSpec, controller_named
from groundstation.report.table3 import PAPER_TABLE3
from groundstation.tuning.claims import (
    CLAIM_S,
    CONVERGED_M,
    CONVERGED_RAD,
    chattering_of,
    fly,
    fmt_cell,
    issue_table_markdown,
    reproduce_issue_table,
)
from groundstation.tuning.fitness import BatchFitness, Case, FitnessSpec, sample_variations
from groundstation.tuning.metrics import (
    AXIS_NAMES,
    CH_HF_SHARE,
    CH_SW_RATE,
    M_DIVERGED,
    M_F,
    M_ISE,
    M_RES,
    M_T_DIV,
    M_TV,
)
from groundstation.tuning.optim import Box, make_optimizer, minimize
from groundstation.tuning.options import sensing_from_args
from groundstation.tuning.reference import physical_ise
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import Sensing, simulate
from missions import Loop, write_parm

FloatArray = npt.NDArray[np.float64]

EVAL_CASES = ("hover:off", "hover:paper", "circle_land:off", "circle_land:paper")
ROBUST_CASE = "circle_land:paper"
DEFAULT_CASES = ("hover:off", "circle_land:paper")
@dataclasses.dataclass(frozen=True)
class Budget:
    """The tuning budget every controller and algorithm gets: population x iterations
    evaluations of the fitness, per seed."""

    population: int = 30
    iterations: int = 15
    seeds: int = 5

    def __post_init__(self) -> None:
        if self.population < 3 or self.iterations < 1 or self.seeds < 1:
            raise ValueError(f"budget: population {self.population} (>= 3), iterations "
                             f"{self.iterations} (>= 1), seeds {self.seeds} (>= 1)")

    @property
    def evaluations(self) -> int:
        return self.population * self.iterations


def search_box(spec: ControllerSpec) -> tuple[Box, npt.NDArray[np.bool_]]:
    """The optimiser's box over the controller's used slots (log10 where the slot's box is
    logarithmic) and which coordinates are log10."""
    boxes = [spec.boxes[i] for i in spec.slots]
    log = np.array([b.log for b in boxes if b is not None])
    lo = np.array([math.log10(b.lo) if b.log else b.lo for b in boxes if b is not None])
    hi = np.array([math.log10(b.hi) if b.log else b.hi for b in boxes if b is not None])
    return Box(lo, hi), log


def to_gains(spec: ControllerSpec, log: npt.NDArray[np.bool_], x: npt.ArrayLike) -> FloatArray:
    """Optimiser coordinates (N, len(slots)) -> 18-slot gains (N, 18)."""
    c = np.atleast_2d(np.asarray(x, dtype=np.float64)).copy()
    c[:, log] = np.power(10.0, c[:, log])
    return spec.expand(c)


def vehicle_params(name: str) -> dict[str, float]:
    """The paper's loop (``missions.Loop.PAPER``) with CTRL_TYPE selecting ``name``."""
    return Loop.PAPER.applied({"CTRL_TYPE": float(controller_named(name).ctrl_type)})


def tune(name: str, algo: str, seed: int, budget: Budget, cases: tuple[str, ...],
         sensing: Sensing | None = None, params: dict[str, float] | None = None
         ) -> dict[str, Any]:
    """Tune controller ``name`` with ``algo`` from ``seed``; the best 18 gains and its F.
    ``params``: the vehicle flown (a parameter set with CTRL_TYPE ``name``; default the
    paper's loop, :func:`vehicle_params`)."""
    spec = controller_named(name)
    vc = configs_from_params(params if params is not None else vehicle_params(name))
    fspec = FitnessSpec(cases=tuple(Case.parse(c) for c in cases), ctrl=vc.ctrl,
                        plant=vc.plant, guidance=vc.guidance, sensing=sensing)
    fitness = BatchFitness(fspec)
    box, log = search_box(spec)
    opt = make_optimizer(algo, box, np.random.default_rng(seed), budget.population)
    t0 = time.monotonic()
    res = minimize(opt, lambda x: fitness(to_gains(spec, log, x)), budget.iterations,
                   catch_interrupt=False)
    gains = to_gains(spec, log, res.x)[0]
    return {"controller": name, "algorithm": algo, "seed": seed, "best_F": res.f,
            "n_evaluations": res.n_evals, "wall_s": time.monotonic() - t0,
            "gains": spec.to_params(gains), "gains18": gains.tolist()}


def evaluate(name: str, gains18: npt.ArrayLike, robust: int,
             sensing: Sensing | None = None) -> dict[str, Any]:
    """Every evaluation flight of one tuned set (metrics, chattering, ISE ratios)."""
    vc = configs_from_params(vehicle_params(name))
    g = np.asarray(gains18, dtype=np.float64)
    out: dict[str, Any] = {}
    for case in EVAL_CASES:
        c = Case.parse(case)
        scn = scenario_named(c.scenario, c.disturbance, vc.guidance)
        res = simulate(scn, g, vc.ctrl, vc.plant, sensing=sensing)
        ch = chattering_of(res.trace, surfaces=name != "pid")
        ref = physical_ise(scn, vc.plant)
        m = res.metrics
        if m[M_DIVERGED] > 0.5:  # a lost vehicle: no residual, ratio or chattering to read
            out[case] = {"F": float(m[M_F]), "diverged": True, "tv_radps": math.inf,
                         "hf_share": math.nan,
                         "switch_rate_hz": {a: math.nan for a in AXIS_NAMES},
                         "ise": {a: math.inf for a in AXIS_NAMES},
                         "residual": {a: math.inf for a in AXIS_NAMES}, "ise_physical": ref,
                         "ise_ratio": {a: math.inf if r > 1e-9 else math.nan
                                       for a, r in ref.items()},
                         "t_diverged_s": float(m[M_T_DIV])}
            continue
        out[case] = {
            "F": float(m[M_F]), "diverged": bool(m[M_DIVERGED] > 0.5),
            "tv_radps": float(m[M_TV]), "hf_share": float(ch[CH_HF_SHARE]),
            "switch_rate_hz": {a: float(ch[CH_SW_RATE + i]) for i, a in enumerate(AXIS_NAMES)},
            "ise": {a: float(m[M_ISE + i]) for i, a in enumerate(AXIS_NAMES)},
            "residual": {a: float(m[M_RES + i]) for i, a in enumerate(AXIS_NAMES)},
            "ise_physical": ref,
            "ise_ratio": {a: (float(m[M_ISE + AXIS_NAMES.index(a)]) / r if r > 1e-9
                              else math.nan) for a, r in ref.items()},
        }
    if robust:
        variations = sample_variations(np.random.default_rng([0, 1]), robust)
        fspec = FitnessSpec(cases=(Case.parse(ROBUST_CASE),), ctrl=vc.ctrl, plant=vc.plant,
                            guidance=vc.guidance, variations=variations, sensing=sensing)
        rows = BatchFitness(fspec).metrics(g[None, :])[0, :, 0, :]
        f = rows[:, M_F]
        out[f"{ROBUST_CASE} robust x{robust}"] = {
            "F": float(np.median(f)), "F_worst": float(f.max()),
            "diverged": bool(np.any(rows[:, M_DIVERGED] > 0.5)),
            "tv_radps": float(np.median(rows[:, M_TV]))}
    return out


def _stats(values: list[float]) -> dict[str, float]:
    """Median and quartiles, nearest rank (an infinite value, a diverged run, stays one);
    NaN entries (not defined for that run) are left out."""
    a = np.asarray(values, dtype=np.float64)
    a = a[~np.isnan(a)]
    if a.size == 0:
        return {"median": math.nan, "q1": math.nan, "q3": math.nan, "iqr": math.nan, "n": 0}
    q1, med, q3 = (float(v) for v in np.percentile(a, [25, 50, 75], method="nearest"))
    iqr = q3 - q1 if math.isfinite(q3 - q1) else math.inf
    return {"median": med, "q1": q1, "q3": q3, "iqr": iqr, "n": int(a.size)}


def significance(a: list[float], b: list[float]) -> dict[str, Any]:
    """Two-sided Mann-Whitney U of two samples (independent tuning runs)."""
    from scipy.stats import mannwhitneyu

    if len(a) < 2 or len(b) < 2:
        return {"test": "mannwhitneyu", "U": None, "p": None, "note": "fewer than 2 runs"}
    r = mannwhitneyu(a, b, alternative="two-sided")
    return {"test": "mannwhitneyu two-sided", "U": float(r.statistic), "p": float(r.pvalue),
            "n": [len(a), len(b)]}


def summarize(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Median/IQR per controller, algorithm and scenario; the PSO-SMC vs PSO-PID tests."""
    groups: dict[str, dict[str, Any]] = {}
    for r in runs:
        key = f"{r['algorithm'].upper()}-{r['controller'].upper()}"
        g = groups.setdefault(key, {"controller": r["controller"], "algorithm": r["algorithm"],
                                    "tuning_F": [], "eval": {}})
        g["tuning_F"].append(r["best_F"])
        for case, e in r["eval"].items():
            g["eval"].setdefault(case, []).append(e)
    out: dict[str, Any] = {}
    for key, g in groups.items():
        s: dict[str, Any] = {"tuning_F": _stats(g["tuning_F"]), "scenarios": {}}
        for case, es in g["eval"].items():
            cs: dict[str, Any] = {"F": _stats([e["F"] for e in es]),
                                  "diverged": sum(e["diverged"] for e in es),
                                  "tv_radps": _stats([e["tv_radps"] for e in es])}
            if "hf_share" in es[0]:
                cs["hf_share"] = _stats([e["hf_share"] for e in es])
                cs["switch_rate_z_hz"] = _stats([e["switch_rate_hz"]["z"] for e in es])
                for a in ("x", "y", "z"):
                    cs[f"residual_{a}"] = _stats([e["residual"][a] for e in es])
                cs["ise"] = {a: _stats([e["ise"][a] for e in es]) for a in AXIS_NAMES}
                cs["ise_ratio"] = {a: _stats([e["ise_ratio"][a] for e in es])
                                   for a in es[0]["ise_ratio"]}
            s["scenarios"][case] = cs
        out[key] = s
    tests: dict[str, Any] = {}
    for algo in ("PSO", "CS"):
        smc, pid = groups.get(f"{algo}-SMC"), groups.get(f"{algo}-PID")
        if smc is None or pid is None:
            continue
        tests[f"{algo}-SMC vs {algo}-PID"] = {
            case: significance([e["F"] for e in smc["eval"][case]],
                               [e["F"] for e in pid["eval"][case]]) for case in smc["eval"]}
    return {"groups": out, "tests": tests}


def _median_run(runs: list[dict[str, Any]], case: str) -> dict[str, Any]:
    ordered = sorted(runs, key=lambda r: r["eval"][case]["F"])
    return ordered[(len(ordered) - 1) // 2]


def compare_markdown(doc: dict[str, Any]) -> str:
    """The result as Markdown: one table of median [IQR] per group and scenario, the tests."""
    s = doc["summary"]
    cases = list(next(iter(s["groups"].values()))["scenarios"])
    lines = [f"Budget per run: {doc['budget']['population']} x {doc['budget']['iterations']} = "
             f"{doc['budget']['population'] * doc['budget']['iterations']} evaluations, "
             f"{doc['budget']['seeds']} seeds; fitness: sum of F over "
             f"{' + '.join(doc['cases'])}. Cells: median [Q1, Q3] over seeds "
             "(diverged runs counted).", ""]
    lines.append("| controller | tuning F | " + " | ".join(f"F {c}" for c in cases) + " |")
    lines.append("|---" * (2 + len(cases)) + "|")
    for key, g in s["groups"].items():
        cells = [f"{g['tuning_F']['median']:.3g} [{g['tuning_F']['q1']:.3g}, "
                 f"{g['tuning_F']['q3']:.3g}]"]
        for c in cases:
            f = g["scenarios"][c]["F"]
            nd = g["scenarios"][c]["diverged"]
            cells.append(f"{f['median']:.3g} [{f['q1']:.3g}, {f['q3']:.3g}]"
                         + (f" ({nd} div.)" if nd else ""))
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    lines += ["", "Hover without disturbance, median ISE per axis (rad^2 s, m^2 s; the paper's "
              "yaw column reads as deg^2 s), beside the paper's Table III rows:", "",
              "| controller | " + " | ".join(AXIS_NAMES) + " | sum (F) |",
              "|---" * (len(AXIS_NAMES) + 2) + "|"]
    for key, g in s["groups"].items():
        ise = g["scenarios"]["hover:off"]["ise"]
        lines.append(f"| {key} (ours) | " + " | ".join(
            fmt_cell(ise[a]["median"], ".4f", "div.") for a in AXIS_NAMES)
            + f" | {fmt_cell(g['scenarios']['hover:off']['F']['median'], '.3f')} |")
    for key, paper in PAPER_TABLE3.items():
        row = paper.ise_row()
        lines.append(f"| {key} (paper) | " + " | ".join(f"{v:.4f}" for v in row)
                     + f" | {sum(row):.3f} |")
    lines += ["", "Chattering and the physical reference on circle_land:paper and hover:paper "
              "(medians): control TV (rad/s), share of rotor-command power above 20 Hz, sign "
              "changes of s_z per second, residual x / y / z (m), ISE / physical ISE x / y / z "
              "(hover: the time-optimal reach; circle_land's reference is feasible, its "
              "physical ISE 0, no ratio).", "",
              "| controller | scenario | TV | HF share | s_z changes/s | residual x / y / z "
              "| ISE ratio x / y / z |", "|---|---|---|---|---|---|---|"]
    for key, g in s["groups"].items():
        for c in ("hover:paper", "circle_land:paper"):
            e = g["scenarios"].get(c)
            if e is None:
                continue
            res = " / ".join(fmt_cell(e[f"residual_{a}"]["median"], ".3f", "div.") for a in "xyz")
            rat = " / ".join(fmt_cell(e["ise_ratio"][a]["median"], ".2f", "div.") for a in "xyz")
            lines.append(f"| {key} | {c} | {e['tv_radps']['median']:,.0f} | "
                         f"{e['hf_share']['median']:.3f} | "
                         f"{fmt_cell(e['switch_rate_z_hz']['median'], '.0f')} | {res} | {rat} |")
    lines += ["", "Mann-Whitney U, two-sided, on F per scenario:", "",
              "| comparison | scenario | U | p |", "|---|---|---|---|"]
    for name, per in s["tests"].items():
        for c, t in per.items():
            lines.append(f"| {name} | {c} | {fmt_cell(t['U'], '.1f')} "
                         f"| {fmt_cell(t['p'], '.4f')} |")
    return "\n".join(lines) + "\n"


def run_compare(controllers: list[str], budget: Budget, cases: tuple[str, ...], robust: int,
                out_dir: Path, console: Console, figures: bool = True,
                sensing: Sensing | None = None) -> dict[str, Any]:
    """Tune and evaluate every controller; write compare.md/.json, `.parm`s and figures."""
    for name in controllers:
        controller_named(name)
    for c in cases:
        Case.parse(c)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = []
    t0 = time.monotonic()
    for name in controllers:
        for algo in ("pso", "cs"):
            for seed in range(budget.seeds):
                r = tune(name, algo, seed, budget, cases, sensing)
                r["eval"] = evaluate(name, r["gains18"], robust, sensing)
                write_parm(out_dir / f"{name}-{algo}-seed{seed}.parm",
                           {**vehicle_params(name), **r["gains"]},
                           f"{name} tuned by {algo} (quad-tune compare), seed {seed}, "
                           f"{budget.population} x {budget.iterations}; fitness "
                           f"{' + '.join(cases)}: F = {r['best_F']!r}")
                console.print(f"{name} {algo} seed {seed}: tuning F {r['best_F']:.4g}, "
                              f"circle_land:paper F {r['eval']['circle_land:paper']['F']:.4g} "
                              f"({r['wall_s']:.0f} s)")
                runs.append(r)
    doc: dict[str, Any] = {"controllers": controllers, "cases": list(cases),
                           "budget": dataclasses.asdict(budget), "robust": robust,
                           "eval_cases": list(EVAL_CASES), "runs": runs, "sensing": None if
                           sensing is None else f"{sensing.profile} {sensing.estimator}",
                           "wall_s": time.monotonic() - t0}
    doc["summary"] = summarize(runs)
    if figures:
        from groundstation.report.plots import plot_flight

        doc["figures"] = [str(plot_spread(runs, out_dir / "spread-F.png"))]
        for name in controllers:
            for algo in ("pso", "cs"):
                sel = [r for r in runs if r["controller"] == name and r["algorithm"] == algo]
                med = _median_run(sel, "circle_land:paper")
                res = fly({**vehicle_params(name), **med["gains"]}, "circle_land:paper", sensing)
                files = plot_flight(res.trace, out_dir / f"{name}-{algo}-circle_land-paper.png",
                                    f"{algo.upper()}-{name.upper()} (median seed "
                                    f"{med['seed']}): circle_land, paper disturbance")
                doc["figures"] += [str(f) for f in files]
    (out_dir / "compare.json").write_text(json.dumps(_finite(doc), indent=2) + "\n")
    (out_dir / "compare.md").write_text(compare_markdown(doc))
    return doc


def plot_spread(runs: list[dict[str, Any]], path: Path) -> Path:
    """Box plot of every tuned set's F per evaluation scenario (log scale), one box per
    controller and algorithm: the spread over seeds the tables summarise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["algorithm"], r["controller"]) for r in runs},
                  key=lambda k: (k[1], k[0]))
    cases = list(runs[0]["eval"])
    fig, axes = plt.subplots(1, len(cases), figsize=(3.2 * len(cases), 4.2), sharey=True)
    for ax, case in zip(np.atleast_1d(axes), cases, strict=True):
        data = [[r["eval"][case]["F"] for r in runs if (r["algorithm"], r["controller"]) == k]
                for k in keys]
        ax.boxplot(data, tick_labels=[f"{a.upper()}-{c.upper()}" for a, c in keys])
        ax.set_yscale("log")
        ax.set_title(case, fontsize=9)
        ax.tick_params(axis="x", labelrotation=90, labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("F (sum of ISE; diverged: penalty)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _finite(o: Any) -> Any:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def cmd_compare(args: argparse.Namespace, console: Console) -> int:
    if args.reproduce_issue_table:
        doc = reproduce_issue_table()
        console.print(issue_table_markdown(doc), markup=False)
        holds = [k for k, r in doc["rows"].items() if r["claim_holds"]]
        console.print(f"\nconverged: |e| below {CONVERGED_M * 100:g} cm (x, y, z) and "
                      f"{math.degrees(CONVERGED_RAD):g} deg (angles) from then to the end; the "
                      f"paper's claim (< {CLAIM_S:g} s under the disturbance) holds for: "
                      + (", ".join(holds) if holds else "none of these sets"), markup=False)
        if args.json:
            Path(args.json).write_text(json.dumps(_finite(doc), indent=2) + "\n")
        return 0
    names = [n.strip() for n in args.controllers.split(",") if n.strip()] \
        if args.controllers else list(CONTROLLERS)
    budget = Budget(args.population, args.iterations, args.seeds)
    cases = tuple(args.case) if args.case else DEFAULT_CASES
    if args.robust < 0:
        raise ValueError(f"--robust {args.robust}: expected >= 0 variations")
    doc = run_compare(names, budget, cases, args.robust, Path(args.output), console,
                      figures=not args.no_figures, sensing=sensing_from_args(args, {}))
    console.print(compare_markdown(doc), markup=False)
    console.print(f"written: {args.output}/compare.md, compare.json ({doc['wall_s']:.0f} s)")
    return 0


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("compare", help="tune every controller by PSO and CS, compare",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reproduce-issue-table", action="store_true",
                   help="fly the gain variants on the disturbed hover, and the 2 s claim")
    p.add_argument("--json", help="with --reproduce-issue-table: write it as JSON here")
    p.add_argument("--controllers", help=f"comma-separated (default all: "
                                         f"{', '.join(CONTROLLERS)})")
    p.add_argument("--seeds", type=int, default=5, help="tuning runs per controller and "
                                                         "algorithm (seeds 0..N-1)")
    p.add_argument("--population", type=int, default=30)
    p.add_argument("--iterations", type=int, default=15)
    p.add_argument("--case", action="append", metavar="SCENARIO[:DIST]",
                   help=f"a flight of the fitness (repeat; default {' + '.join(DEFAULT_CASES)})")
    p.add_argument("--robust", type=int, default=8,
                   help="plant variations of the robust evaluation (0: none)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--sensors", default="ideal", help="tune and fly on these sensors")
    p.add_argument("--estimator", default="truth", choices=("truth", "ekf"))
    p.add_argument("-o", "--output", default="reports/compare", help="output directory")
    p.set_defaults(func=cmd_compare)
