"""The gain variants on the disturbed hover, and the paper's convergence claim measured.

``quad-tune compare --reproduce-issue-table`` flies hover under the paper's disturbance with
Table II PSO (sign; sat, phi 0.05), ``tuned-pso`` (sign) and Table II PSO with the adaptive
law, and reports per set the residual error, ISE, control TV, F, the chattering columns
(groundstation.tuning.metrics.chattering_from_trace) and the time each error converges:
the end of the last tick at which |e| was at or above 1 cm (x, y, z) or 0.1 deg (roll,
pitch, yaw), after which it stays inside to the end of the run. The paper's "the error
values ... converged to zero in less than 2 seconds" (El Gmili et al. 2024, section V) holds
for a set when every axis converges before 2 s.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fc.core.config import configs_from_params
from fc.core.control import O_ERR, O_OMEGA, O_SURF
from groundstation.tuning.fitness import Case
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
    chattering_from_trace,
)
from groundstation.tuning.rollout import TR_OUT, TR_T, RunResult
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import Sensing, simulate
from missions import Loop, mission_path, read_parm

FloatArray = npt.NDArray[np.float64]

CONVERGED_M = 0.01
CONVERGED_RAD = math.radians(0.1)
CLAIM_S = 2.0
"""The paper's claim (section V): under the sine disturbances the errors converge to zero in
less than 2 s."""




def issue_rows() -> list[tuple[str, str, dict[str, float]]]:
    """(label, gain file, parameter overrides) of the issue's table, in its order."""
    pso = str(mission_path("circle_land").parent / "gains" / "paper-pso.parm")
    tuned = str(mission_path("circle_land").parent / "gains" / "tuned-pso.parm")
    return [("Table II PSO, sign", pso, {"SMC_SW_MODE": 0.0}),
            ("Table II PSO, sat phi 0.05", pso, {"SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.05}),
            ("tuned-pso, sign", tuned, {"SMC_SW_MODE": 0.0}),
            ("Table II PSO, adaptive", pso, {"SMC_ADAPT": 1.0})]


def convergence_times(res: RunResult) -> FloatArray:
    """Per axis (roll .. z), the time after which |e| stays below the band (1 cm, 0.1 deg):
    the end of the last tick outside it; 0 if never outside, inf if outside at the end or
    the run diverged."""
    tr = res.trace
    t = tr[:, TR_T]
    err = np.abs(tr[:, TR_OUT + O_ERR:TR_OUT + O_ERR + 6])
    band = np.array([CONVERGED_RAD] * 3 + [CONVERGED_M] * 3)
    dt = float(t[1] - t[0]) if t.shape[0] > 1 else 0.0
    out = np.zeros(6)
    for i in range(6):
        outside = np.nonzero(err[:, i] >= band[i])[0]
        if outside.size == 0:
            continue
        last = int(outside[-1])
        out[i] = math.inf if last == t.shape[0] - 1 or res.metrics[M_DIVERGED] > 0.5 \
            else float(t[last] + dt)
    return out


def chattering_of(trace: FloatArray, surfaces: bool = True) -> FloatArray:
    """The chattering columns of a rollout trace (``surfaces``: the controller has sliding
    surfaces in O_SURF; the PID's are error rates, no switching rate)."""
    return chattering_from_trace(trace[:, TR_T], trace[:, TR_OUT + O_OMEGA:TR_OUT + O_OMEGA + 4],
                                 trace[:, TR_OUT + O_SURF:TR_OUT + O_SURF + 6] if surfaces
                                 else None)


def fly(params: dict[str, float], case: str, sensing: Sensing | None = None) -> RunResult:
    """One flight of a parameter set (as the FC reads it) in the paper's loop on
    ``scenario[:disturbance]``, on ``sensing`` (None: the idealised loop)."""
    c = Case.parse(case)
    vc = configs_from_params(Loop.PAPER.applied(params))
    scn = scenario_named(c.scenario, c.disturbance, vc.guidance)
    return simulate(scn, vc.gains, vc.ctrl, vc.plant, sensing=sensing)


def reproduce_issue_table() -> dict[str, Any]:
    """The issue's rows flown by the project's own model, with convergence times."""
    rows = {}
    for label, path, over in issue_rows():
        params = {**read_parm(path), **over}
        res = fly(params, "hover:paper")
        m = res.metrics
        ch = chattering_of(res.trace)
        tc = convergence_times(res)
        rows[label] = {
            "gains": Path(path).name, "overrides": over,
            "diverged": bool(m[M_DIVERGED] > 0.5),
            "t_diverged_s": float(m[M_T_DIV]) if m[M_DIVERGED] > 0.5 else None,
            "residual_m": [float(m[M_RES + i]) for i in (3, 4, 5)],
            "ise": [float(m[M_ISE + i]) for i in (3, 4, 5)],
            "tv_radps": float(m[M_TV]), "F": float(m[M_F]),
            "hf_share": float(ch[CH_HF_SHARE]),
            "switch_rate_hz": [float(ch[CH_SW_RATE + i]) for i in range(6)],
            "converged_s": {a: float(tc[i]) for i, a in enumerate(AXIS_NAMES)},
            "claim_holds": bool(np.all(tc < CLAIM_S)),
        }
    return {"scenario": "hover", "disturbance": "paper", "band_m": CONVERGED_M,
            "band_deg": math.degrees(CONVERGED_RAD), "claim_s": CLAIM_S, "rows": rows}


def fmt_cell(v: float | None, fmt: str = ".3f", inf: str = "never") -> str:
    """A table cell: "-" for undefined, ``inf`` for an infinite value."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return inf
    return format(v, fmt)


def issue_table_markdown(doc: dict[str, Any]) -> str:
    lines = ["| gains | residual error x / y / z (m) | ISE x / y / z | control TV (rad/s) | F "
             "| HF share > 20 Hz | sign changes/s x / y / z | converged x / y / z (s) "
             "| < 2 s |", "|---|---|---|---|---|---|---|---|---|"]
    for label, r in doc["rows"].items():
        if r["diverged"]:
            lines.append(f"| {label} | diverges at t = {r['t_diverged_s']:.2f} s "
                         "| | | | | | | no |")
            continue
        cs = r["converged_s"]
        lines.append(
            f"| {label} | {' / '.join(fmt_cell(v) for v in r['residual_m'])} "
            f"| {' / '.join(fmt_cell(v) for v in r['ise'])} | {r['tv_radps']:,.0f} "
            f"| {r['F']:.3f} "
            f"| {r['hf_share']:.3f} "
            f"| {' / '.join(fmt_cell(v, '.0f') for v in r['switch_rate_hz'][3:])} "
            f"| {' / '.join(fmt_cell(cs[a], '.2f') for a in ('x', 'y', 'z'))} "
            f"| {'yes' if r['claim_holds'] else 'no'} |")
    return "\n".join(lines)


