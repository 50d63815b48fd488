"""Python entry points to the rollout kernels: one flight with its trace, or a batch scored.

Rates: physics ``phys_rate_hz`` (default 1 kHz), control from the controller config
(default 500 Hz), the control held between updates, as in SITL.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from fc.core.control import N_GAINS, ControllerConfig
from groundstation.tuning.metrics import N_METRICS, metric_config
from groundstation.tuning.rollout import (
    N_TRACE,
    RunResult,
    rollout_batch,
    rollout_one,
    steps_per_control,
)
from groundstation.tuning.scenarios import Scenario
from sim_plant.params import Disturbance, QuadParams

FloatArray = npt.NDArray[np.float64]

PHYS_RATE_HZ = 1000.0


def as_gains18(gains: npt.ArrayLike) -> FloatArray:
    """(…, 12) SMC gains (lambda then k) or (…, 18) PID/SMC gains -> (…, 18) float64."""
    g = np.asarray(gains, dtype=np.float64)
    if g.shape[-1] == N_GAINS:
        return g
    if g.shape[-1] != 12:
        raise ValueError(f"gains: expected 12 (SMC) or 18 (PID) per row, got {g.shape[-1]}")
    out = np.zeros((*g.shape[:-1], N_GAINS))
    out[..., :12] = g
    return out


def _prepare(scn: Scenario, ctrl: ControllerConfig, phys_rate_hz: float
             ) -> tuple[FloatArray, FloatArray, int, float]:
    dt_phys = 1.0 / phys_rate_hz
    spc = steps_per_control(ctrl.dt_s, dt_phys)
    mc = metric_config(scn.step, scn.duration_s, spc * dt_phys)
    return ctrl.as_array(), mc, spc, dt_phys


def simulate(scn: Scenario, gains: npt.ArrayLike, ctrl: ControllerConfig | None = None,
             plant: QuadParams | None = None, phys_rate_hz: float = PHYS_RATE_HZ) -> RunResult:
    """Fly ``scn`` once with ``gains``; returns the metrics row and the per-tick trace."""
    ctrl = ctrl or ControllerConfig()
    plant = plant or QuadParams()
    cfg, mc, spc, dt_phys = _prepare(scn, ctrl, phys_rate_hz)
    n_ctrl = int(round(scn.duration_s / (spc * dt_phys)))
    trace = np.zeros((n_ctrl, N_TRACE))
    out = np.zeros(N_METRICS)
    n = rollout_one(as_gains18(gains), cfg, plant.as_array(), scn.disturbance.as_array(),
                    scn.table, scn.x0, mc, spc, dt_phys, out, trace)
    return RunResult(out, trace[:n])


def evaluate_batch(scn: Scenario, gains_n: npt.ArrayLike, ctrl: ControllerConfig | None = None,
                   plants: Sequence[QuadParams] | QuadParams | None = None,
                   disturbances: Sequence[Disturbance] | None = None,
                   phys_rate_hz: float = PHYS_RATE_HZ) -> FloatArray:
    """Metrics (N, N_METRICS) of N candidates, all flown in parallel on all cores.

    ``plants``/``disturbances``: one per row (robust tuning) or one for all."""
    ctrl = ctrl or ControllerConfig()
    g = np.ascontiguousarray(as_gains18(np.atleast_2d(gains_n)))
    n = g.shape[0]
    cfg, mc, spc, dt_phys = _prepare(scn, ctrl, phys_rate_hz)
    if plants is None or isinstance(plants, QuadParams):
        p_n = np.tile((plants or QuadParams()).as_array(), (n, 1))
    else:
        if len(plants) != n:
            raise ValueError(f"plants: {len(plants)} given for {n} candidates")
        p_n = np.stack([p.as_array() for p in plants])
    if disturbances is None:
        d_n = np.tile(scn.disturbance.as_array(), (n, 1))
    else:
        if len(disturbances) != n:
            raise ValueError(f"disturbances: {len(disturbances)} given for {n} candidates")
        d_n = np.stack([d.as_array() for d in disturbances])
    out = np.zeros((n, N_METRICS))
    rollout_batch(g, cfg, p_n, d_n, scn.table, scn.x0, mc, spc, dt_phys, out)
    return out
