"""Reading the FC's on-board log (.tlog) back into metrics and plots.

The log's DEBUG_FLOAT_ARRAY "SMC" records (layout: fc.core.flightlog) are turned into the same
trace layout the offline rollout produces, and scored by the same metric kernel, so SITL and
offline numbers are computed identically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from common.mavlink import read_tlog
from fc.core import flightlog
from fc.core.control import N_OUT, O_ERR, O_OMEGA, O_PHI_D, O_SAT, O_SURF, O_U, O_USW
from groundstation.tuning.metrics import N_METRICS, metric_config, metrics_from_trace
from groundstation.tuning.rollout import N_TRACE, TR_OUT, TR_REF, TR_X
from sim_plant.params import P_D, QuadParams

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FlightLog:
    """Every control tick of a log: sim time (s), the records (n, WIDTH), status texts."""

    t_s: FloatArray
    rows: FloatArray
    texts: list[tuple[float, str]]

    def column(self, name: str) -> FloatArray:
        return self.rows[:, flightlog.OFFSETS[name]]

    def first_tick(self, main_mode: int, sub_mode: int) -> int | None:
        """Index of the first tick flown armed in the given PX4 mode."""
        c = flightlog.columns(self.rows)
        hit = np.nonzero((c["armed"][:, 0] > 0.5) & (c["main_mode"][:, 0] == main_mode)
                         & (c["sub_mode"][:, 0] == sub_mode))[0]
        return int(hit[0]) if hit.size else None


def read_flight_log(path: str | Path) -> FlightLog:
    t: list[float] = []
    rows: list[list[float]] = []
    texts: list[tuple[float, str]] = []
    for t_us, msg in read_tlog(path):
        kind = msg.get_type()
        if kind == "DEBUG_FLOAT_ARRAY" and msg.name == flightlog.RECORD_NAME:
            t.append(msg.time_usec * 1e-6)
            rows.append(list(msg.data[:flightlog.WIDTH]))
        elif kind == "STATUSTEXT":
            texts.append((t_us * 1e-6, str(msg.text)))
    if not rows:
        raise ValueError(f"{path}: no controller records ({flightlog.RECORD_NAME}) in this log")
    return FlightLog(np.array(t), np.array(rows, dtype=np.float64), texts)


def to_trace(log: FlightLog, start: int, n: int) -> FloatArray:
    """Ticks [start, start + n) in the rollout's trace layout, time from the first of them."""
    rows = log.rows[start:start + n]
    c = flightlog.columns(rows)
    tr = np.zeros((rows.shape[0], N_TRACE))
    tr[:, 0] = log.t_s[start:start + n] - log.t_s[start]
    tr[:, TR_X:TR_X + 12] = c["x"]
    tr[:, TR_REF:TR_REF + 12] = c["ref"]
    out = np.zeros((rows.shape[0], N_OUT))
    out[:, O_ERR:O_ERR + 6] = c["err"]
    out[:, O_SURF:O_SURF + 6] = c["surf"]
    out[:, O_USW:O_USW + 6] = c["usw"]
    out[:, O_U:O_U + 4] = c["u"]
    out[:, O_PHI_D:O_PHI_D + 2] = c["angles_d"]
    out[:, O_SAT] = c["sat"][:, 0]
    out[:, O_OMEGA:O_OMEGA + 4] = c["omega"]
    tr[:, TR_OUT:] = out
    return tr


def trace_metrics(trace: FloatArray, step: tuple[float, ...], duration_s: float, dt_s: float,
                  plant: QuadParams | None = None) -> FloatArray:
    """Metrics row of a trace (rollout layout), by the same kernel as the offline runs."""
    out = np.zeros(N_METRICS)
    mc = metric_config(step, duration_s, dt_s)
    drag = (plant or QuadParams()).as_array()[P_D]
    metrics_from_trace(np.ascontiguousarray(trace[:, 0]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_ERR:TR_OUT + O_ERR + 6]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_OMEGA:TR_OUT + O_OMEGA + 4]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_SAT]), mc, drag, out)
    return out


def ise_agreement(sitl: FloatArray, offline: FloatArray) -> list[tuple[str, float, float, float]]:
    """Per axis (name, SITL ISE, offline ISE, relative difference)."""
    from groundstation.tuning.metrics import AXIS_NAMES, M_ISE

    rows = []
    for i, name in enumerate(AXIS_NAMES):
        a, b = float(sitl[M_ISE + i]), float(offline[M_ISE + i])
        rel = abs(a - b) / b if b > 0 else (0.0 if a == b else math.inf)
        rows.append((name, a, b, rel))
    return rows
