"""`quad-sitl campaign`: one SITL flight per seed, on this machine or over a Dask cluster,
and one table of them (issue 23, item 5).

    quad-sitl campaign circle_land --gains F.parm --seeds 0-63 [--wind E,N,U]
                       [--turbulence light] [--sensors PROFILE] [--jobs N]
                       [--dask tcp://SCHEDULER:8786] [--report DIR]

Each flight is `quad-sitl fly`'s (groundstation.sitl.launcher: real plant and FC processes,
every socket on a free port, its own state dir), the plant's sensor noise and turbulence
seeded by the flight's seed (its ``--sensor-seed``), scored from the FC's log and met by the
offline run. Flights run on a local process pool (``--jobs``, each pair unpinned so that
flights side by side share the CPUs) or as Dask tasks (``--dask``: a worker flies a seed in a
scratch dir of its own and sends back the row and the flight's trace at 50 Hz, for the
plots). The table is the same either way: a lockstep flight is the same bit for bit every
time (on the EKF too: the plant holds its clock at the same sim time for the scenario to
start, groundstation.sitl.launcher EKF_HOLD_S), and wall times are kept out of it (they are
in campaign.json).

The table: per seed the ISE of each axis (the paper's Table III metric, rad^2 s and m^2 s),
the largest tilt, F (the tuner's objective), the worst axis' SITL-offline ISE difference, a
divergence and every STATUSTEXT at CRITICAL or worse (failsafes, crashes); then the median
and the worst of each column over the flights that ended with metrics. The worst flight (a
failure first, then a divergence, then the largest F) gets the plots.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rich.console import Console

from common.errors import QuadError
from common.state_layout import X_PHI, X_THETA
from groundstation.report.table3 import divergence_message
from groundstation.sitl import launcher, runner
from groundstation.sitl.flight_report import compare_with_offline
from groundstation.tuning.metrics import AXIS_NAMES, M_F, M_ISE
from groundstation.tuning.rollout import TR_X
from groundstation.tuning.run import dask_client

FloatArray = npt.NDArray[np.float64]

MAX_SEEDS = 4096  # a campaign's flights (a typo such as 0-640000 is refused, not flown)
TRACE_EVERY = 10  # ticks per trace row sent back for the plots (500 Hz -> 50 Hz)
COLUMNS = ("ise_roll", "ise_pitch", "ise_yaw", "ise_x", "ise_y", "ise_z", "max_tilt_deg",
           "F", "offline_diff_pct")
"""The table's numeric columns, each a key of a row."""


def parse_seeds(text: str) -> tuple[int, ...]:
    """``0-63``, ``1,4,9`` or ``0-3,10``: the seeds in the order given, each once."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ValueError(f"--seeds {text}: {part!r} is not N or N-M") from None
        if first < 0 or last < first:
            raise ValueError(f"--seeds {text}: {part!r}: seeds are 0 or more, N-M with N <= M")
        seeds.extend(s for s in range(first, last + 1) if s not in seeds)
        if len(seeds) > MAX_SEEDS:
            raise ValueError(f"--seeds {text}: more than {MAX_SEEDS} flights")
    return tuple(seeds)


@dataclass(frozen=True)
class CampaignSpec:
    """What every flight of the campaign flies (`quad-sitl fly`'s options but the seed)."""

    scenario: str
    gains: str
    controller: str | None = None
    airframe: str | None = None
    loop: str = "paper"
    disturbance: str = "off"
    sensors: str = "ideal"
    estimator: str = "truth"
    wind: str | None = None
    turbulence: str = "off"
    hover_s: float | None = None
    timeout: float = 180.0

    def fly_args(self, seed: int, report: Path) -> argparse.Namespace:
        """`quad-sitl fly`'s parsed arguments for the flight of ``seed``."""
        return argparse.Namespace(
            **asdict(self), sensor_seed=seed, report=str(report), simulator=None,
            lockstep_wait="block", lockstep_loop="compiled")


@dataclass
class SeedResult:
    """One flight: its row (COLUMNS, divergence, alerts; a failure's reason), its wall time
    and its trace at 1/TRACE_EVERY of the ticks (None if it failed)."""

    seed: int
    row: dict[str, Any]
    wall_s: float
    trace: FloatArray | None = field(default=None, repr=False)


def max_tilt_deg(trace: FloatArray) -> float:
    """The largest angle between body z and up over the trace, deg."""
    phi, theta = trace[:, TR_X + X_PHI], trace[:, TR_X + X_THETA]
    cos_tilt = np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos_tilt)).max()) if trace.size else math.nan


def _row(metrics: FloatArray, trace: FloatArray, worst_diff: float,
         alerts: Sequence[str]) -> dict[str, Any]:
    row: dict[str, Any] = {f"ise_{name}": float(metrics[M_ISE + i])
                           for i, name in enumerate(AXIS_NAMES)}
    row.update(max_tilt_deg=max_tilt_deg(trace), F=float(metrics[M_F]),
               offline_diff_pct=100.0 * worst_diff, diverged=divergence_message(metrics),
               alerts=list(alerts), failed=None)
    return row


def fly_seed(spec: CampaignSpec, seed: int, workdir: str | None = None) -> SeedResult:
    """Fly the campaign's flight of ``seed`` in ``workdir`` (kept) or, None, in a scratch
    dir removed afterwards (a Dask worker's): a failure is a row that says why."""
    scratch = workdir is None
    report = Path(workdir) if workdir is not None else \
        Path(tempfile.mkdtemp(prefix=f"quad-campaign-{seed}-"))
    quiet = Console(file=io.StringIO())
    t0 = time.monotonic()
    try:
        a = spec.fly_args(seed, report)
        setup = launcher.set_up_fly(a)
        flown = launcher.fly_sitl(a, setup, quiet, pin_cpus=False)
        comparison = compare_with_offline(setup, flown)
        row = _row(comparison.sitl, comparison.trace, comparison.worst, flown.alerts)
        trace = np.ascontiguousarray(comparison.trace[::TRACE_EVERY])
        return SeedResult(seed, row, time.monotonic() - t0, trace)
    except (QuadError, OSError, ValueError) as exc:
        row = {c: math.nan for c in COLUMNS} | {"diverged": None, "alerts": [],
                                                "failed": f"{type(exc).__name__}: {exc}"}
        return SeedResult(seed, row, time.monotonic() - t0)
    finally:
        if scratch:
            shutil.rmtree(report, ignore_errors=True)


# --- running the flights ------------------------------------------------------------------

Done = Callable[[SeedResult], None]


def fly_local(spec: CampaignSpec, seeds: Sequence[int], report: Path, jobs: int,
              done: Done) -> list[SeedResult]:
    """Every seed on this machine, ``jobs`` flights at a time (1: in this process), their
    FCs and plants forked by one fork server (runner.forked_children)."""
    dirs = [str(report / "flights" / f"seed-{s}") for s in seeds]
    with runner.forked_children(report / "flights"):
        if jobs == 1:
            results = []
            for s, d in zip(seeds, dirs, strict=True):
                results.append(fly_seed(spec, s, d))
                done(results[-1])
            return results
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(fly_seed, spec, s, d)
                       for s, d in zip(seeds, dirs, strict=True)]
            for f in futures:
                done(f.result())
            return [f.result() for f in futures]


def fly_dask(spec: CampaignSpec, seeds: Sequence[int], address: str,
             done: Done) -> list[SeedResult]:
    """Every seed as a task on the Dask cluster at ``address`` (a flight per task, in the
    worker's scratch dir); the results in seed order."""
    client = dask_client(address)  # first: without the cluster extra, it says which one
    from distributed import as_completed

    try:
        futures = client.map(fly_seed, [spec] * len(seeds), list(seeds), pure=False)
        for f in as_completed(futures):  # type: ignore[no-untyped-call]
            done(f.result())
        by_seed = {r.seed: r for r in client.gather(futures)}
    finally:
        client.close()
    return [by_seed[s] for s in seeds]


# --- the table ----------------------------------------------------------------------------

def summary_rows(results: Iterable[SeedResult]) -> dict[str, dict[str, float]]:
    """Median and worst (largest) of each column over the flights with metrics."""
    good = [r.row for r in results if r.row["failed"] is None and r.row["diverged"] is None]
    out: dict[str, dict[str, float]] = {"median": {}, "worst": {}}
    for c in COLUMNS:
        values = np.array([g[c] for g in good], dtype=float)
        values = values[np.isfinite(values)]
        out["median"][c] = float(np.median(values)) if values.size else math.nan
        out["worst"][c] = float(values.max()) if values.size else math.nan
    return out


def worst_flight(results: Sequence[SeedResult]) -> SeedResult:
    """A failure first, then a divergence, then the largest F."""
    def badness(r: SeedResult) -> tuple[int, int, float]:
        f = r.row["F"]
        return (r.row["failed"] is not None, r.row["diverged"] is not None,
                f if math.isfinite(f) else math.inf)
    return max(results, key=badness)


def _cell(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4g}"


def markdown_table(results: Sequence[SeedResult], summary: dict[str, dict[str, float]]) -> str:
    """The campaign's table: a row per seed, then median and worst."""
    head = "| seed | " + " | ".join(COLUMNS) + " | diverged | alerts (CRITICAL or worse) |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 3)]
    for r in results:
        note = r.row["failed"] or "; ".join(r.row["alerts"]) or "-"
        lines.append(f"| {r.seed} | " + " | ".join(_cell(r.row[c]) for c in COLUMNS)
                     + f" | {'yes' if r.row['diverged'] else '-'} | {note} |")
    for name, row in summary.items():
        lines.append(f"| {name} | " + " | ".join(_cell(row[c]) for c in COLUMNS) + " | | |")
    return "\n".join(lines) + "\n"


def write_campaign(spec: CampaignSpec, results: Sequence[SeedResult], report: Path,
                   where: str) -> tuple[Path, list[Path]]:
    """campaign.md, campaign.json and the worst flight's plots in ``report``."""
    from groundstation.report.plots import plot_flight

    summary = summary_rows(results)
    report.mkdir(parents=True, exist_ok=True)
    table = report / "campaign.md"
    table.write_text(markdown_table(results, summary))
    doc = {"spec": asdict(spec), "where": where, "summary": summary,
           "flights": [{"seed": r.seed, "wall_s": r.wall_s, **r.row} for r in results]}
    (report / "campaign.json").write_text(json.dumps(doc, indent=1, default=str))
    worst = worst_flight(results)
    plots: list[Path] = []
    if worst.trace is not None:
        plots = plot_flight(worst.trace, report / f"worst-seed-{worst.seed}.png",
                            f"worst flight of the campaign: {spec.scenario} seed {worst.seed}, "
                            f"gains {Path(spec.gains).stem}")
    return table, plots
