"""Table III of the paper, laid out with our numbers beside the paper's, and JSON records."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from rich.console import Console
from rich.table import Table

from groundstation.tuning.metrics import (
    AXIS_NAMES,
    M_DIVERGED,
    M_ISE,
    M_MP,
    M_RES,
    M_RMS,
    M_T_DIV,
    M_TS,
    metrics_dict,
)

FloatArray = npt.NDArray[np.float64]

# Table III of the paper (hover scenario). Yaw ISE looks like deg^2 s; RMS is sqrt(ISE).
PAPER_TABLE3: dict[str, dict[str, dict[str, float]]] = {
    "PSO-SMC": {
        "ise": {"roll": 0.0079, "pitch": 0.0172, "yaw": 0.7333, "x": 0.7333, "y": 2.3509,
                "z": 1.5974},
        "ts_s": {"yaw": 0.1191, "x": 1.2937, "y": 1.2887, "z": 1.0712},
        "mp_pct": {"x": 0.0391, "y": 0.0253, "z": 0.0027},
    },
    "CS-SMC": {
        "ise": {"roll": 0.0179, "pitch": 0.0600, "yaw": 1.0196, "x": 0.3018, "y": 2.8501,
                "z": 3.4393},
        "ts_s": {"yaw": 0.1574, "x": 0.4948, "y": 1.5784, "z": 2.2025},
        "mp_pct": {"x": 2.1302, "y": 0.2137, "z": 0.4189},
    },
}

_DEG2 = (180.0 / math.pi) ** 2


def _fmt(v: float, nd: int = 4) -> str:
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "not settled"
    return f"{v:.{nd}f}"


def divergence_message(row: FloatArray) -> str | None:
    """A sentence saying that and when the run diverged, or None if it did not."""
    if row[M_DIVERGED] > 0.5:
        return (f"DIVERGED at t = {row[M_T_DIV]:.3f} s (|roll| or |pitch| > 1.5 rad, position "
                f"error > 20 m, or a non-finite state): no metrics are reported for it")
    return None


def table3(rows: dict[str, FloatArray], scenario: str, console: Console | None = None,
           paper: bool = True) -> None:
    """Print a Table III-like table: one column group per labelled run, the paper's beside."""
    console = console or Console()
    good = {k: v for k, v in rows.items() if divergence_message(v) is None}
    for label, row in rows.items():
        msg = divergence_message(row)
        if msg:
            console.print(f"[bold red]{label}: {msg}[/]")
    if not good:
        return
    t = Table(title=f"Table III layout: {scenario} (angles in rad; yaw ISE also in deg^2 s)")
    t.add_column("axis")
    t.add_column("metric")
    for label in good:
        t.add_column(label, justify="right")
    show_paper = paper and scenario == "hover"
    if show_paper:
        for name in PAPER_TABLE3:
            t.add_column(f"paper {name}", justify="right", style="dim")
    for i, axis in enumerate(AXIS_NAMES):
        lines: list[tuple[str, int, float]] = [("ISE", M_ISE, 1.0)]
        if i < 3:
            lines.append(("ISE deg^2 s", M_ISE, _DEG2))
        lines += [("RMS", M_RMS, 1.0), ("Ts (s)", M_TS, 1.0), ("Mp (%)", M_MP, 1.0),
                  ("residual", M_RES, 1.0)]
        for name, col, scale in lines:
            vals = [_fmt(float(r[col + i]) * scale) for r in good.values()]
            extra: list[str] = []
            if show_paper:
                for p in PAPER_TABLE3.values():
                    key = {"ISE": "ise", "ISE deg^2 s": "", "RMS": "rms", "Ts (s)": "ts_s",
                           "Mp (%)": "mp_pct"}.get(name, "")
                    if key == "rms":
                        v = p["ise"].get(axis)
                        extra.append(_fmt(math.sqrt(v)) if v is not None else "-")
                    elif key:
                        v = p[key].get(axis)
                        extra.append(_fmt(v) if v is not None else "-")
                    else:
                        extra.append("-")
            t.add_row(axis if name == "ISE" else "", name, *vals, *extra)
    for name, key, nd in (("F = sum ISE", "F", 4), ("control TV (rad/s)", "tv_radps", 0),
                          ("rotor energy (J)", "energy_j", 1),
                          ("time saturated (s)", "saturated_s", 3)):
        vals = [_fmt(float(metrics_dict(r)[key]), nd) for r in good.values()]  # type: ignore[arg-type]
        extra = []
        if show_paper:
            for p in PAPER_TABLE3.values():
                extra.append(_fmt(sum(p["ise"].values())) if key == "F" else "-")
        t.add_row("all", name, *vals, *extra)
    console.print(t)


def record(row: FloatArray) -> dict[str, Any]:
    """JSON-ready metrics (NaN/inf as strings, since JSON has neither)."""
    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return v
    return clean(metrics_dict(row))  # type: ignore[no-any-return]
