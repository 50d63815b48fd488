"""Closed-loop rollouts: the plant (sim_plant.dynamics) under the controller (fc.core.control)
following a reference table (fc.core.guidance), scored by groundstation.tuning.metrics.

:func:`rollout_one` is the kernel; :func:`rollout_batch` runs it over N candidates with
``prange`` (the tuner's batched fitness); :func:`simulate` is the single-run Python entry that
also records a trace for plots. The control is held between updates: physics at 1 kHz and
control at 500 Hz by default, as in the SITL processes.

Divergence (docs/architecture.md section 7): a run is aborted when |phi| or |theta| exceeds 1.5 rad,
the position error exceeds 20 m or the state stops being finite; the result then carries the abort
time and the graded penalty instead of NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import prange

from common.airframe import P_D
from common.jit import inline_kernel, kernel, parallel_kernel
from common.state_layout import N_STATE, X_PHI, X_THETA, X_X, X_Y, X_Z
from fc.core.control import (
    N_CSTATE,
    N_OUT,
    N_REF,
    O_ERR,
    O_OMEGA,
    O_SAT,
    R_POS,
    controller_update,
)
from fc.core.guidance import reference_at
from groundstation.tuning.metrics import (
    M_DIVERGED,
    MC_DURATION,
    N_ACC,
    N_METRICS,
    metrics_finish,
    metrics_update,
)
from sim_plant.dynamics import rk4_step

FloatArray = npt.NDArray[np.float64]

ANGLE_LIMIT_RAD = 1.5
POSITION_ERROR_LIMIT_M = 20.0

# Trace row layout: time, state (16), reference (12), controller output (N_OUT).
TR_T = 0
TR_X = 1
TR_REF = TR_X + N_STATE
TR_OUT = TR_REF + N_REF
N_TRACE = TR_OUT + N_OUT


@inline_kernel
def state_diverged(x, ref):  # type: ignore[no-untyped-def]
    """True when the state ``x`` has left the flight: not finite, |phi| or |theta| beyond
    ANGLE_LIMIT_RAD, or the position farther than POSITION_ERROR_LIMIT_M from the
    reference ``ref``'s."""
    bad = False
    for i in range(N_STATE):
        if not math.isfinite(x[i]):
            bad = True
    if abs(x[X_PHI]) > ANGLE_LIMIT_RAD or abs(x[X_THETA]) > ANGLE_LIMIT_RAD:
        bad = True
    ex, ey, ez = x[X_X] - ref[R_POS], x[X_Y] - ref[R_POS + 1], x[X_Z] - ref[R_POS + 2]
    if ex * ex + ey * ey + ez * ez > POSITION_ERROR_LIMIT_M * POSITION_ERROR_LIMIT_M:
        bad = True
    return bad


@inline_kernel
def loop_arrays(x0):  # type: ignore[no-untyped-def]
    """A closed loop's working arrays: the state (a copy of ``x0``), the controller's state,
    its output, the reference, the integrator's scratch and the metrics' accumulator."""
    return (x0.copy(), np.zeros(N_CSTATE), np.zeros(N_OUT), np.zeros(N_REF),
            np.zeros((6, N_STATE)), np.zeros(N_ACC))




@kernel
def rollout_one(gains, cfg, p, dist, table, x0, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
                out, trace):
    """Fly one candidate; write its metrics row into ``out`` and, if ``trace`` has rows,
    one row per control tick into it. Returns the number of control ticks flown."""
    dt_ctrl = steps_per_ctrl * dt_phys_s
    n_ctrl = int(round(mc[MC_DURATION] / dt_ctrl))
    x, cstate, o, ref, work, acc = loop_arrays(x0)
    keep = trace.shape[0]
    diverged = False
    t_div = math.nan
    k_done = 0
    # Views made once: slicing inside the loop would cost a view (and its reference count)
    # per use, several times per tick.
    omega = o[O_OMEGA:O_OMEGA + 4]
    err = o[O_ERR:O_ERR + 6]
    for k in range(n_ctrl):
        t = k * dt_ctrl
        reference_at(table, t, ref)
        controller_update(gains, cfg, ref, x, cstate, o)
        metrics_update(acc, mc, t, err, omega, o[O_SAT], p[P_D])
        if k < keep:
            trace[k, 0] = t
            trace[k, 1:1 + N_STATE] = x
            trace[k, 1 + N_STATE:1 + N_STATE + N_REF] = ref
            trace[k, 1 + N_STATE + N_REF:] = o
        k_done = k + 1
        for j in range(steps_per_ctrl):
            rk4_step(x, omega, t + j * dt_phys_s, dt_phys_s, p, dist, work)
        if state_diverged(x, ref):
            diverged = True
            t_div = t + dt_ctrl
            break
    metrics_finish(acc, mc, diverged, t_div, out)
    return k_done


@parallel_kernel
def rollout_batch(gains_n, cfg, p_n, dist_n, table, x0, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
                  out_n):
    """:func:`rollout_one` for each row i of gains_n (N, 18) with plant p_n[i] and
    disturbance dist_n[i]; metrics into out_n (N, N_METRICS). Runs in parallel."""
    no_trace = np.zeros((0, N_TRACE))
    for i in prange(gains_n.shape[0]):
        rollout_one(gains_n[i], cfg, p_n[i], dist_n[i], table, x0, mc, steps_per_ctrl,
                    dt_phys_s, out_n[i], no_trace)


@dataclass(frozen=True)
class RunResult:
    """One simulated flight: the metrics row and the trace (one row per control tick); flown
    on sensors, ``estimate`` (one row per tick): the 12-state the controller flew."""

    metrics: FloatArray
    trace: FloatArray
    estimate: FloatArray | None = None

    @property
    def diverged(self) -> bool:
        return bool(self.metrics[M_DIVERGED] > 0.5)


def steps_per_control(ctrl_dt_s: float, phys_dt_s: float) -> int:
    """Physics steps per control update; the two rates must divide."""
    ratio = ctrl_dt_s / phys_dt_s
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        raise ValueError(f"control period {ctrl_dt_s} s is not a whole number of physics "
                         f"steps of {phys_dt_s} s")
    return n


def new_metrics(n: int) -> FloatArray:
    return np.zeros((n, N_METRICS), dtype=np.float64)
