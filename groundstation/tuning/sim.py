"""Python entry points to the rollout kernels: one flight with its trace, or a batch scored.

Rates: physics ``phys_rate_hz`` (default 1 kHz), control from the controller config
(default 500 Hz), the control held between updates, as in SITL.

``sensing`` (a :class:`Sensing`): fly on sensors and the estimator
(groundstation.tuning.rollout_sensors) instead of the true state. None, or ideal sensors
with the truth estimator and no wind, is the paper's idealised loop
(groundstation.tuning.rollout), bit for bit as before.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from fc.core.config import estimator_config_from_params
from fc.core.control import G_SMC, N_GAINS, N_SMC_GAINS, ControllerConfig
from fc.core.estimator import EstimatorConfig, new_estimator_state
from groundstation.tuning.control_lanes import lanes_control_fits
from groundstation.tuning.metrics import N_METRICS, metric_config
from groundstation.tuning.rollout import (
    N_TRACE,
    RunResult,
    rollout_batch,
    rollout_one,
    steps_per_control,
)
from groundstation.tuning.rollout_lanes import (
    blocks_for,
    rollout_lanes_batch,
    rollout_one_lanes,
)
from groundstation.tuning.rollout_sensors import (
    N_X12,
    rollout_sensed_batch,
    rollout_sensed_one,
    wire_geo,
)
from groundstation.tuning.scenarios import Scenario
from sim_plant.lanes import lane_fits
from sim_plant.params import Disturbance
from sim_plant.sensors import SensorProfile, load_profile, new_sensor_states
from sim_plant.wind import WindProfile, new_wind_states

FloatArray = npt.NDArray[np.float64]

PHYS_RATE_HZ = 1000.0
ESTIMATORS = ("truth", "ekf")
ALIGN_S = 5.0
"""Default ground time before the scenario starts, flying the EKF: the vehicle sits with
its rotors off while the filter aligns (in SITL it waits for ES_CONVERGED before arming)."""


@dataclass(frozen=True)
class Sensing:
    """What an offline flight measures and flies on (sensors, an estimator: as the FC).

    ``profile``: a sensor profile or its name/file (sim_plant.sensor_profile); ``estimator``:
    "ekf" flies the estimate, "truth" the true state; ``seed``: of the sensor and wind
    streams (candidate i of a batch draws stream ``first_index + i``; a plant with
    ``--sensor-seed S`` is candidate 0 of seed S); ``wind``; ``align_s``: ground time with
    the rotors off before the scenario's t = 0, a whole number of control periods (the
    sensors and the estimator run from sim t = 0; None: ``ALIGN_S`` flying the EKF, else
    0); ``ekf``: the estimator's configuration (default: the declared EKF2_* parameters);
    ``wire``: round the samples as HIL_SENSOR and HIL_GPS carry them; ``home``: where the
    vehicle starts (the barometer's altitude, the GPS's map onto the wire); ``sim_clock``:
    the scenario's reference table is timed in sim time (as the FC plans a mission), not
    from the scenario's start."""

    profile: str | SensorProfile = "ideal"
    estimator: str = "truth"
    seed: int = 0
    wind: WindProfile = field(default_factory=WindProfile)
    align_s: float | None = None
    ekf: EstimatorConfig | None = None
    wire: bool = False
    home: Home = field(default_factory=Home)
    sim_clock: bool = False

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator {self.estimator!r}: expected truth or ekf")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"sensor seed {self.seed!r}: expected an integer >= 0")
        if self.align_s is not None and not (math.isfinite(self.align_s) and self.align_s >= 0):
            raise ValueError(f"align time {self.align_s!r} s: expected a finite time >= 0")
        if isinstance(self.profile, str):
            load_profile(self.profile)  # a bad name or file fails here, naming it

    @classmethod
    def from_params(cls, values: Mapping[str, float], **kw: object) -> Sensing:
        """With the estimator a parameter set declares (fc.core.config, as the FC reads it)."""
        return cls(ekf=estimator_config_from_params(values), **kw)  # type: ignore[arg-type]

    @property
    def ground_s(self) -> float:
        """The ground time before the scenario (s): ``align_s``, or its default."""
        if self.align_s is not None:
            return self.align_s
        return ALIGN_S if self.estimator == "ekf" else 0.0

    @property
    def idealised(self) -> bool:
        """The paper's loop: ideal sensors, the true state, no wind and no ground wait."""
        name = self.profile if isinstance(self.profile, str) else None
        return (name == "ideal" and self.estimator == "truth" and self.wind == WindProfile()
                and self.ground_s == 0.0)


class _SensedInputs(NamedTuple):
    """The sensed kernels' arguments after the scenario's (rollout_sensors, in order)."""

    dt_phys_us: int
    n_align: int
    use_ekf: bool
    wire: bool
    sim_clock: bool
    geo: FloatArray
    prof: FloatArray
    ss: FloatArray
    srng: npt.NDArray[np.uint64]
    wp: FloatArray
    ws: FloatArray
    wrng: npt.NDArray[np.uint64]
    windy: bool
    est0: FloatArray
    ecfg: FloatArray

    def row(self, i: int) -> _SensedInputs:
        """Candidate i's streams only (for the single-run kernel)."""
        return self._replace(ss=self.ss[i], srng=self.srng[i], ws=self.ws[i],
                             wrng=self.wrng[i])


def _sensed_inputs(sensing: Sensing, ctrl: ControllerConfig, plant: QuadParams, n: int,
                   first_index: int, spc: int, dt_phys: float) -> _SensedInputs:
    """The kernels' sensor, wind and estimator inputs for ``n`` candidates from
    ``first_index`` on."""
    prof = load_profile(sensing.profile, ctrl.rate_hz) if isinstance(sensing.profile, str) \
        else sensing.profile
    parr = prof.as_array(ctrl.rate_hz, plant.g_mps2)
    ss, srng = new_sensor_states(parr, sensing.seed, first_index + n)
    warr = sensing.wind.as_array(spc * dt_phys)
    ws, wrng = new_wind_states(warr, sensing.seed, first_index + n)
    ecfg = (sensing.ekf or estimator_config_from_params({})).as_array()
    dt_us = int(round(dt_phys * 1e6))
    if abs(dt_us - dt_phys * 1e6) > 1e-6:
        raise ValueError(f"physics step {dt_phys} s is not a whole number of microseconds")
    align_s = sensing.ground_s
    n_align = int(round(align_s / (spc * dt_phys)))
    if abs(n_align * spc * dt_phys - align_s) > 1e-9:
        raise ValueError(f"align time {align_s} s is not a whole number of control "
                         f"periods of {spc * dt_phys} s")
    return _SensedInputs(
        dt_us, n_align, sensing.estimator == "ekf", sensing.wire, sensing.sim_clock,
        wire_geo(LocalTangentPlane(sensing.home)), parr,
        np.ascontiguousarray(ss[first_index:]), np.ascontiguousarray(srng[first_index:]),
        warr, np.ascontiguousarray(ws[first_index:]), np.ascontiguousarray(wrng[first_index:]),
        sensing.wind != WindProfile(), new_estimator_state(), ecfg)


def as_gains18(gains: npt.ArrayLike) -> FloatArray:
    """(…, 12) SMC gains (lambda then k) or (…, 18) PID/SMC gains -> (…, 18) float64."""
    g = np.asarray(gains, dtype=np.float64)
    if g.shape[-1] == N_GAINS:
        return g
    if g.shape[-1] != N_SMC_GAINS:
        raise ValueError(f"gains: expected {N_SMC_GAINS} (SMC) or {N_GAINS} (PID) per row, "
                         f"got {g.shape[-1]}")
    out = np.zeros((*g.shape[:-1], N_GAINS))
    out[..., G_SMC] = g
    return out


def _prepare(scn: Scenario, ctrl: ControllerConfig, phys_rate_hz: float
             ) -> tuple[FloatArray, FloatArray, int, float]:
    dt_phys = 1.0 / phys_rate_hz
    spc = steps_per_control(ctrl.dt_s, dt_phys)
    mc = metric_config(scn.step, scn.duration_s, spc * dt_phys)
    return ctrl.as_array(), mc, spc, dt_phys


def simulate(scn: Scenario, gains: npt.ArrayLike, ctrl: ControllerConfig | None = None,
             plant: QuadParams | None = None, phys_rate_hz: float = PHYS_RATE_HZ,
             sensing: Sensing | None = None) -> RunResult:
    """Fly ``scn`` once with ``gains``; returns the metrics row and the per-tick trace (on
    sensors: ``estimate`` holds the state flown, one row per tick)."""
    ctrl = ctrl or ControllerConfig()
    plant = plant or QuadParams()
    cfg, mc, spc, dt_phys = _prepare(scn, ctrl, phys_rate_hz)
    n_ctrl = int(round(scn.duration_s / (spc * dt_phys)))
    trace = np.zeros((n_ctrl, N_TRACE))
    out = np.zeros(N_METRICS)
    if sensing is None or sensing.idealised:
        p = plant.as_array()
        g, d = as_gains18(gains), scn.disturbance.as_array()
        if lane_fits(p):
            n = rollout_one_lanes(g, cfg, p, d, scn.table, scn.x0, mc, spc, dt_phys,
                                  lanes_control_fits(cfg), out, trace)
        else:
            n = rollout_one(g, cfg, p, d, scn.table, scn.x0, mc, spc, dt_phys, out, trace)
        return RunResult(out, trace[:n])
    inp = _sensed_inputs(sensing, ctrl, plant, 1, 0, spc, dt_phys).row(0)
    est = np.zeros((n_ctrl, N_X12))
    n = rollout_sensed_one(as_gains18(gains), cfg, plant.as_array(), scn.disturbance.as_array(),
                           scn.table, scn.x0, mc, spc, *inp, out, trace, est)
    return RunResult(out, trace[:n], est[:n])


def _fly_batch(g: FloatArray, cfg: FloatArray, p_n: FloatArray, d_n: FloatArray, scn: Scenario,
               mc: FloatArray, spc: int, dt_phys: float, out: FloatArray) -> None:
    """The paper's loop's rows side by side (rollout_lanes), any other airframe's one at a
    time (rollout): each row's numbers are those :func:`simulate` gives it."""
    fits = np.array([lane_fits(p) for p in p_n], dtype=bool)
    if fits.any():
        rows = np.flatnonzero(fits)
        rollout_lanes_batch(g, cfg, p_n, d_n, scn.table, scn.x0, mc, spc, dt_phys,
                            lanes_control_fits(cfg), rows, blocks_for(len(rows)), out)
    if not fits.all():
        rest = np.flatnonzero(~fits)
        part = np.zeros((len(rest), out.shape[1]))
        rollout_batch(np.ascontiguousarray(g[rest]), cfg, np.ascontiguousarray(p_n[rest]),
                      np.ascontiguousarray(d_n[rest]), scn.table, scn.x0, mc, spc, dt_phys,
                      part)
        out[rest] = part


def evaluate_batch(scn: Scenario, gains_n: npt.ArrayLike, ctrl: ControllerConfig | None = None,
                   plants: Sequence[QuadParams] | QuadParams | None = None,
                   disturbances: Sequence[Disturbance] | None = None,
                   phys_rate_hz: float = PHYS_RATE_HZ, sensing: Sensing | None = None,
                   first_index: int = 0) -> FloatArray:
    """Metrics (N, N_METRICS) of N candidates, all flown in parallel on all cores.

    ``plants``/``disturbances``: one per row (robust tuning) or one for all. ``sensing``:
    on sensors, row i drawing the sensor and wind streams of candidate ``first_index + i``
    (a chunk of a larger batch gives its first row's index, so the split changes nothing)."""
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
    if sensing is None or sensing.idealised:
        _fly_batch(g, cfg, p_n, d_n, scn, mc, spc, dt_phys, out)
        return out
    if first_index < 0:
        raise ValueError(f"first candidate index {first_index}: must be >= 0")
    inp = _sensed_inputs(sensing, ctrl, QuadParams(), n, first_index, spc, dt_phys)
    rollout_sensed_batch(g, cfg, p_n, d_n, scn.table, scn.x0, mc, spc, *inp, out)
    return out
