"""`quad-tune run`: offline gain tuning by PSO or cuckoo search over the batched simulator.

    quad-tune run --algo pso|cs --scenario hover|circle_land [--disturbance paper]
                  [--base FILE.parm]
                  [--also circle_land:paper ...] [--particles 200] [--iterations 20]
                  [--seed S] [--bounds log|wide-log|paper] [--bound-mode clip|reflect]
                  [--tv-weight W] [--robust K --robust-agg mean|worst]
                  [--dask tcp://HOST:PORT] [--plot PNG] -o FILE.parm

Writes FILE.parm (the best gains) and FILE.json (the run's record) beside it. ``--iterations
G`` is G batched evaluations of the whole population (N x G fitness evaluations for either
algorithm; CS spends two per generation). ``--bounds log`` (the default) searches log10 of
the gains: lambda in 0.1 .. 1000, k in 1e-5 .. 100 (a box that holds Table II's PSO gains,
whose position k are 1e-5); ``wide-log`` searches log10 of every gain in [-3, 3] (1e-3 ..
1e3); ``paper`` searches the gains in [0, 50]^12, the paper's box, where the median run
diverges on our plant (docs/tuning.md).
Every run ends by scoring the shipped Table II PSO gains on the same fitness and warns when
the tuned set is not better, or diverged.
``--base FILE.parm`` flies every candidate with that file's other parameters (switching
function, boundary layer, adaptive law, rate, rotor limit, planner speeds; its gains are
ignored), as the FC would read them; the options under "overrides" replace single ones. The
written FILE.parm carries those parameters beside the tuned gains, so it flies as it was tuned.
Ctrl-C stops after the current batch is abandoned and still writes the best found so far
(the record says ``"interrupted": true``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from fc.core.controllers import CONTROLLERS
from groundstation.tuning.compare import Budget
from groundstation.tuning.compare import tune as tune_controller
from groundstation.tuning.fitness import (
    AGGREGATES,
    BatchFitness,
    Case,
    FitnessSpec,
    sample_variations,
)
from groundstation.tuning.metrics import AXIS_NAMES, metrics_dict
from groundstation.tuning.optim import (
    ALGORITHMS,
    BOUND_MODES,
    Box,
    CSConfig,
    MinimizeResult,
    PSOConfig,
    make_optimizer,
)
from groundstation.tuning.optim import minimize as run_optimizer
from groundstation.tuning.options import ModelSetup, add_model_options, model_setup
from missions import PAPER_PSO, GainSet, read_parm, write_parm
from missions.gains import write_text_atomic

N_GAINS = 12
# Search boxes, in the optimiser's coordinates: (lo, hi) for every gain, or per gain in the
# order lambda (6 axes) then k (6 axes). The log boxes search log10 of the gains.
BOUNDS: dict[str, tuple[Any, Any]] = {
    "log": ((-1.0,) * 6 + (-5.0,) * 6, (3.0,) * 6 + (2.0,) * 6),
    "wide-log": (-3.0, 3.0),
    "paper": (0.0, 50.0),
}
LOG_BOUNDS = ("log", "wide-log")


def search_box(name: str) -> Box:
    lo, hi = BOUNDS[name]
    return Box(np.broadcast_to(np.asarray(lo, dtype=np.float64), (N_GAINS,)),
               np.broadcast_to(np.asarray(hi, dtype=np.float64), (N_GAINS,)))
"""Search boxes: the paper's [0, 50]^12 on the gains, or [-3, 3]^12 on log10 of the gains."""

_VERSIONED = ("numpy", "numba", "scipy", "rich", "dask", "distributed")


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("run", help="tune a controller's gains by PSO or cuckoo search "
                              "(the SMC's twelve by default; --controller another's)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", required=True, choices=ALGORITHMS)
    add_model_options(p)
    p.add_argument("--base", metavar="FILE.parm",
                   help="fly with this file's parameters other than the gains")
    p.add_argument("--also", action="append", default=[], metavar="SCENARIO[:DIST]",
                   help="another flight in the fitness, e.g. circle_land:paper (repeat)")
    p.add_argument("--particles", type=int, default=200, help="population (particles/nests)")
    p.add_argument("--iterations", type=int, default=20,
                   help="batched evaluations of the population (budget = particles x this)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bounds", default="log", choices=tuple(BOUNDS),
                   help="search box: log (default), wide-log, or paper ([0, 50]^12, as the "
                        "paper)")
    p.add_argument("--bound-mode", default="clip", choices=BOUND_MODES)
    p.add_argument("--tv-weight", type=float, default=0.0,
                   help="weight on the control total variation (rad/s) added to F")
    p.add_argument("--robust", type=int, default=0, metavar="K",
                   help="fly each candidate over K sampled plant variations")
    p.add_argument("--robust-agg", default="mean", choices=AGGREGATES)
    p.add_argument("--robust-spread", type=float, default=0.2,
                   help="mass and inertia factors uniform in 1 +- this")
    p.add_argument("--robust-amp", default="0.5:1.5", metavar="LO:HI",
                   help="disturbance amplitude factor range")
    p.add_argument("--robust-seed", type=int, default=None, help="default: --seed")
    p.add_argument("--dask", metavar="tcp://HOST:PORT", help="Dask scheduler to spread over")
    p.add_argument("--chunks", type=int, default=None, help="pieces per batch (default workers)")
    p.add_argument("--plot", help="PNG of best F against evaluations")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("-o", "--output", required=True, help="FILE.parm (FILE.json beside it)")
    p.set_defaults(func=cmd_run)


def base_setup(args: argparse.Namespace) -> ModelSetup:
    """The vehicle every candidate flies: the ``--base`` file's parameters (not its gains) and
    the command line's overrides."""
    base = read_parm(args.base) if args.base else {}
    keep = {n: v for n, v in base.items() if not n.startswith(("SMC_LAM_", "SMC_K_"))}
    return model_setup(args, keep, origin=f"--base {Path(args.base).name}" if args.base else "")


def build_spec(args: argparse.Namespace, setup: ModelSetup | None = None) -> FitnessSpec:
    setup = setup or base_setup(args)
    ctrl, plant = setup.vehicle.ctrl, setup.plant
    cases = (Case(args.scenario, args.disturbance),) + tuple(Case.parse(a) for a in args.also)
    variations: tuple[Any, ...] = ()
    if args.robust:
        lo, _, hi = args.robust_amp.partition(":")
        try:
            amp = (float(lo), float(hi or lo))
        except ValueError:
            raise ValueError(f"--robust-amp {args.robust_amp!r}: expected LO:HI") from None
        seed = args.seed if args.robust_seed is None else args.robust_seed
        variations = sample_variations(np.random.default_rng([seed, 1]), args.robust,
                                       args.robust_spread, amp)
    return FitnessSpec(cases=cases, ctrl=ctrl, plant=plant, guidance=setup.vehicle.guidance,
                       tv_weight=args.tv_weight, sensing=setup.sensing,
                       variations=variations, aggregate=args.robust_agg,
                       log10=args.bounds in LOG_BOUNDS)


def tune(args: argparse.Namespace, fitness: BatchFitness, console: Console | None = None
         ) -> tuple[MinimizeResult, float]:
    """Run the optimiser; returns the result and the wall time (s)."""
    if args.particles < 3 or args.iterations < 1:
        raise ValueError(f"--particles {args.particles} (>= 3) and --iterations "
                         f"{args.iterations} (>= 1)")
    box = search_box(args.bounds)
    opt = make_optimizer(args.algo, box, np.random.default_rng(args.seed), args.particles,
                         args.bound_mode)
    t0 = time.monotonic()
    if console is None or args.no_progress:
        res = run_optimizer(opt, fitness, args.iterations)
        return res, time.monotonic() - t0
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("best F {task.fields[best]}"), TimeElapsedColumn(),
                  console=console, transient=False) as bar:
        task = bar.add_task(f"{args.algo} x{args.particles}", total=args.iterations, best="-")

        def step(i: int, r: MinimizeResult) -> None:
            bar.update(task, advance=1, best=f"{r.f:.6g}")

        res = run_optimizer(opt, fitness, args.iterations, callback=step)
    return res, time.monotonic() - t0


def record(args: argparse.Namespace, fitness: BatchFitness, res: MinimizeResult,
           gains: GainSet, wall_s: float, setup: ModelSetup) -> dict[str, Any]:
    """The JSON record of a run (floats as Python repr: exact round trip)."""
    n_rollouts = fitness.n_rollouts
    m = fitness.metrics(res.x)[:, :, 0, :]  # (cases, variations, metrics) of the best
    delta = fitness.disturbance_bound()
    k = gains.k
    cfg = (PSOConfig(n_particles=args.particles, bound_mode=args.bound_mode)
           if args.algo == "pso" else
           CSConfig(n_nests=args.particles, bound_mode=args.bound_mode))
    algo_settings = dataclasses.asdict(cfg)
    ctrl = setup.vehicle.ctrl
    box = search_box(args.bounds)
    return {
        "algorithm": args.algo,
        "settings": {"population": args.particles, "iterations": args.iterations,
                     "bounds": args.bounds, "box": [box.lo.tolist(), box.hi.tolist()],
                     "search_log10": args.bounds in LOG_BOUNDS, **algo_settings},
        "seed": args.seed,
        "fitness": fitness.spec.describe(),
        "controller": {"rate_hz": ctrl.rate_hz, "switching": ctrl.switching,
                       "bl_phi": ctrl.bl_phi, "adaptive": ctrl.adaptive,
                       "omega_max_radps": setup.plant.omega_max_radps,
                       "motor_tau_s": setup.plant.tau_motor_s},
        "base": args.base, "params": setup.sources,
        "best_F": res.f,
        "best_gains": {"lam": list(gains.lam), "k": list(gains.k)},
        "history": {"evaluations": res.history_evals, "best_F": res.history_best_f},
        "n_evaluations": res.n_evals,
        "n_rollouts": n_rollouts,
        "wall_time_s": wall_s,
        "interrupted": res.interrupted,
        "dask": args.dask,
        "best_metrics": {c.label: [metrics_dict(row) for row in m[i]]
                         for i, c in enumerate(fitness.spec.cases)},
        "k_vs_delta": {ax: {"k": k[i], "delta": float(delta[i]),
                            "k_ge_delta": bool(k[i] >= delta[i])}
                       for i, ax in enumerate(AXIS_NAMES)},
        "versions": package_versions(),
        "command": " ".join(sys.argv),
    }


def _finite(o: Any) -> Any:
    """NaN/inf (metrics not defined, e.g. never settled) as null: strict JSON."""
    if isinstance(o, float):
        return o if np.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def plot_history(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(doc["history"]["evaluations"], doc["history"]["best_F"], marker=".")
    ax.set_xlabel("fitness evaluations")
    ax.set_ylabel("best F")
    ax.set_title(f"{doc['algorithm']} seed {doc['seed']}, {', '.join(doc['fitness']['cases'])}")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def shipped_score(fitness: BatchFitness) -> float:
    """F of the shipped Table II PSO gains on ``fitness`` (the tuned set's yardstick)."""
    g = np.asarray(PAPER_PSO.as_array(), dtype=np.float64)
    x = np.log10(g) if fitness.spec.log10 else g
    return float(fitness(x[None, :])[0])


def compare_with_shipped(best_f: float, doc: dict[str, Any]) -> str | None:
    """Why the tuned set should not be trusted, or None: it diverged in a flight, or it is
    not better than the shipped gains on the same fitness."""
    diverged = [f"{case} at t = {row['t_diverged_s']:.2f} s"
                for case, rows in doc["best_metrics"].items() for row in rows
                if row["diverged"] > 0.5]
    if diverged:
        return ("the best candidate diverged (" + "; ".join(diverged) + "): do not fly it; "
                "try --bounds wide-log, more --iterations or another --seed")
    if not best_f < doc["shipped_F"]:
        return (f"the tuned gains (F = {best_f:.6g}) are not better than the shipped Table II "
                f"PSO gains (F = {doc['shipped_F']:.6g}) on this fitness; try --bounds "
                "wide-log, more --iterations or another --seed")
    return None


def run_other_controller(args: argparse.Namespace, setup: ModelSetup, out: Path,
                         console: Console) -> int:
    """`quad-tune run --controller pid|sta|ismc`: that controller's own slots and search box
    (groundstation.tuning.compare.tune, as `quad-tune compare` tunes it) on the same vehicle
    and cases; its gains written with the parameters it was tuned with."""
    name = next(n for n, c in CONTROLLERS.items()
                if c.ctrl_type == int(setup.vehicle.values["CTRL_TYPE"]))
    if args.robust or args.sensors != "ideal" or args.dask or args.bounds != "log":
        raise ValueError(f"--controller {name}: --robust, --sensors, --dask and --bounds are "
                         "for the SMC's run; this one searches the controller's own box")
    cases = (f"{args.scenario}:{args.disturbance}", *args.also)
    params = dict(setup.vehicle.values)
    got = tune_controller(name, args.algo, args.seed, Budget(args.particles, args.iterations, 1),
                          cases, params=params)
    carried = {n: setup.vehicle.values[n] for n in setup.sources}
    # The twelve SMC gains (Table II PSO) ride along, as in the shipped sets: a gain file
    # holds them for CTRL_TYPE 0 and its readers; CTRL_TYPE says what flies.
    write_parm(out, {**PAPER_PSO.to_params(), **got["gains"], **carried},
               f"{name.upper()} gains tuned by {args.algo.upper()} (quad-tune run), seed "
               f"{args.seed}, {args.particles} x {args.iterations}, its own box\n"
               f"fitness {' + '.join(cases)}: best F = {got['best_F']!r}\n"
               "SMC_* are Table II's PSO gains, carried for CTRL_TYPE 0")
    js = out.with_suffix(".json")
    write_text_atomic(js, json.dumps(_finite({**got, "cases": cases, "params": setup.sources,
                                              "command": " ".join(sys.argv)}), indent=2,
                                     allow_nan=False) + "\n")
    console.print(f"best F = {got['best_F']:.6g} after {got['n_evaluations']} evaluations, "
                  f"{got['wall_s']:.1f} s\ngains: {out}\nrecord: {js}")
    return 0


def dask_client(address: str) -> Any:
    """A ``distributed.Client`` on the scheduler at ``address``; without the cluster extra, a
    ValueError that says which extra to install."""
    try:
        from distributed import Client
    except ImportError as e:
        raise ValueError(f"--dask {address}: Dask is not installed here; install the cluster "
                         "extra: pip install -e '.[cluster]'") from e
    return Client(address, timeout=30)  # type: ignore[no-untyped-call]


def cmd_run(args: argparse.Namespace, console: Console) -> int:
    out = Path(args.output)
    if out.suffix != ".parm":
        raise ValueError(f"-o {out}: the output must be a .parm file")
    setup = base_setup(args)
    console.print(f"vehicle: {setup.describe()}")
    if setup.vehicle.ctrl.kind != "smc":
        return run_other_controller(args, setup, out, console)
    spec = build_spec(args, setup)
    client = None
    if args.dask:
        client = dask_client(args.dask)
    try:
        fitness = BatchFitness(spec, client=client, n_chunks=args.chunks)
        res, wall = tune(args, fitness, console)
        if res.x.size == 0:
            console.print("[bold red]interrupted before any evaluation: nothing written[/]")
            return 130
        gains = GainSet.from_array(fitness.gains(res.x)[0])
        doc = record(args, fitness, res, gains, wall, setup)
        doc["shipped_F"] = shipped_score(fitness)
    finally:
        if client is not None:
            client.close()
    header = (f"SMC gains tuned by {args.algo.upper()} (quad-tune run), seed {args.seed}, "
              f"{args.particles} x {args.iterations}, bounds {args.bounds}\n"
              f"fitness {' + '.join(doc['fitness']['cases'])}: best F = {res.f!r}"
              + (" (INTERRUPTED)" if res.interrupted else ""))
    # The parameters it was tuned with beside the gains, so the file flies as it was tuned.
    carried = {n: setup.vehicle.values[n] for n in setup.sources}
    write_parm(out, {**gains.to_params(), **carried}, header)
    js = out.with_suffix(".json")
    write_text_atomic(js, json.dumps(_finite(doc), indent=2, allow_nan=False) + "\n")
    console.print(f"best F = {res.f:.6g} after {res.n_evals} evaluations, {wall:.1f} s"
                  + (" [yellow](interrupted)[/]" if res.interrupted else ""))
    for ax, kd in doc["k_vs_delta"].items():
        if kd["delta"] > 0:
            console.print(f"  {ax}: k = {kd['k']:.4g}, delta = {kd['delta']:.4g}, "
                          f"k >= delta: {kd['k_ge_delta']}")
    console.print(f"gains: {out}\nrecord: {js}")
    warning = compare_with_shipped(res.f, doc)
    console.print(f"shipped Table II PSO gains on the same fitness: F = {doc['shipped_F']:.6g}"
                  f"; tuned F = {res.f:.6g}")
    if warning:
        console.print(f"[bold yellow]WARNING: {warning}[/]")
    if args.plot:
        plot_history(doc, Path(args.plot))
        console.print(f"plot: {args.plot}")
    return 130 if res.interrupted else 0
