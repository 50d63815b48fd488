"""The tuner's batched fitness: a population of gain vectors -> one score each.

Per candidate and per flight (one case = scenario + disturbance, flown under one plant
variation): ``F`` of the metrics row (sum of the six ISEs, eq 53, plus the graded divergence
penalty of docs/architecture.md section 7) plus ``tv_weight`` times the control total variation (sum
of |change| of the four rotor commands, rad/s: chattering, which the paper claims PSO reduces
without measuring it). The score of a candidate is the sum over cases, then the mean or the worst
case over the plant variations (robust mode; none = the nominal plant only).

Robust variations (mass and inertia factors, disturbance amplitude factor) are drawn once
from their own seed, so every candidate and every iteration sees the same plants (common
random numbers): the fitness stays a deterministic function and runs are reproducible.

On sensors (``sensing``, groundstation.tuning.sim ``Sensing``), row r of a batch (variation
v, candidate i: r = v N + i) draws the sensor and wind streams of index r of the one seed,
in every call: the same noise for every iteration (common random numbers again), each
candidate its own.

Evaluation is local (one :func:`evaluate_batch` call per case, all rows on all cores) or,
given a ``distributed.Client``, split into contiguous chunks of rows sent to the workers
(:func:`eval_chunk`, importable top-level so workers load the cached numba kernels) and
gathered back in order. Rows are independent rollouts, so the result is identical.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from common.airframe import QuadParams
from fc.core.control import N_GAINS, ControllerConfig
from fc.core.controllers import controller_named
from fc.core.guidance import GuidanceConfig
from groundstation.tuning.metrics import M_F, M_TV, N_METRICS
from groundstation.tuning.scenarios import Scenario, scenario_named
from groundstation.tuning.sim import Sensing, evaluate_batch
from sim_plant.params import Disturbance

FloatArray = npt.NDArray[np.float64]

AGGREGATES = ("mean", "worst")


@dataclass(frozen=True)
class Case:
    """One flight of every candidate: a scenario name (or mission file) and a disturbance."""

    scenario: str = "hover"
    disturbance: str = "off"

    @classmethod
    def parse(cls, text: str) -> Case:
        """``hover`` or ``circle_land:paper`` (scenario[:disturbance])."""
        name, _, dist = text.partition(":")
        return cls(name, dist or "off")

    @property
    def label(self) -> str:
        return f"{self.scenario}:{self.disturbance}"


@dataclass(frozen=True)
class Variation:
    """A plant variation for robust tuning: factors on the mass, on the three inertias and
    on the disturbance amplitude (1, 1, 1 = nominal)."""

    mass: float = 1.0
    inertia: float = 1.0
    amplitude: float = 1.0


def sample_variations(rng: np.random.Generator, k: int, spread: float = 0.2,
                      amplitude: tuple[float, float] = (0.5, 1.5)) -> tuple[Variation, ...]:
    """``k`` variations: mass and inertia factors uniform in 1 +- ``spread``, amplitude factor
    uniform in ``amplitude``."""
    if k < 1:
        raise ValueError(f"robust variations: need k >= 1, got {k}")
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"robust spread {spread!r}: must be in [0, 1)")
    lo, hi = amplitude
    if not 0.0 <= lo <= hi:
        raise ValueError(f"robust amplitude range {amplitude!r}: need 0 <= lo <= hi")
    u = rng.random((k, 3))
    return tuple(Variation(1.0 + spread * (2.0 * a - 1.0), 1.0 + spread * (2.0 * b - 1.0),
                           lo + (hi - lo) * c) for a, b, c in u)


@dataclass(frozen=True)
class FitnessSpec:
    """What a candidate is scored on. ``log10``: the optimiser's coordinates are log10 of the
    gains (``--bounds wide-log``)."""

    cases: tuple[Case, ...] = (Case(),)
    ctrl: ControllerConfig = field(default_factory=ControllerConfig)
    plant: QuadParams = field(default_factory=QuadParams)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    """The planner's speeds, for the missions among the cases."""
    tv_weight: float = 0.0
    variations: tuple[Variation, ...] = ()
    aggregate: str = "mean"
    log10: bool = False
    sensing: Sensing | None = None
    """On sensors and the estimator (None: the paper's idealised loop)."""

    def __post_init__(self) -> None:
        if not self.cases:
            raise ValueError("fitness: at least one case (scenario) is needed")
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"robust aggregate {self.aggregate!r}: expected mean or worst")
        if not (self.tv_weight >= 0 and math.isfinite(self.tv_weight)):
            raise ValueError(f"tv weight {self.tv_weight!r}: must be finite and >= 0")

    def describe(self) -> dict[str, Any]:
        return {"cases": [c.label for c in self.cases], "tv_weight": self.tv_weight,
                "variations": [dataclasses.asdict(v) for v in self.variations],
                "aggregate": self.aggregate, "log10": self.log10,
                "sensing": None if self.sensing is None else {
                    "sensors": str(self.sensing.profile), "estimator": self.sensing.estimator,
                    "seed": self.sensing.seed, "align_s": self.sensing.ground_s,
                    "wind_mean_enu_mps": list(self.sensing.wind.mean_enu_mps),
                    "turbulence": self.sensing.wind.turbulence}}


def eval_chunk(scn: Scenario, gains: FloatArray, ctrl: ControllerConfig,
               plants: Sequence[QuadParams] | QuadParams,
               disturbances: Sequence[Disturbance] | None, sensing: Sensing | None = None,
               first_index: int = 0) -> FloatArray:
    """One chunk of rows on one worker: :func:`evaluate_batch` as is (top-level: picklable);
    ``first_index``: the batch row of its first row (its sensor streams)."""
    return evaluate_batch(scn, gains, ctrl, plants, disturbances, sensing=sensing,
                          first_index=first_index)


def _chunks(n: int, n_chunks: int) -> list[slice]:
    n_chunks = max(1, min(n_chunks, n))
    edges = np.linspace(0, n, n_chunks + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


class BatchFitness:
    """Callable (N, n) -> (N,) scores (n: see :meth:`gains`); ``metrics(x)`` gives the full
    rows.

    ``client``: a ``distributed.Client`` to spread rows over; ``n_chunks``: how many pieces
    per case (default: the number of workers)."""

    def __init__(self, spec: FitnessSpec, client: Any = None, n_chunks: int | None = None):
        self.spec = spec
        self.client = client
        self.scenarios = [scenario_named(c.scenario, c.disturbance, spec.guidance)
                          for c in spec.cases]
        self.n_chunks = n_chunks
        self.n_calls = 0
        self.n_rollouts = 0

    def gains(self, x: npt.ArrayLike) -> FloatArray:
        """Optimiser coordinates -> gains: (N, 12) SMC gains as they are, (N, 18) any
        controller's full gain array, or (N, n) the used slots of the configured controller
        (``fc.core.controllers``: its gain vector) spread over its 18 slots. ValueError for
        another width, naming it and the controller."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        g = np.power(10.0, x) if self.spec.log10 else x
        kind = self.spec.ctrl.kind
        if g.shape[-1] == N_GAINS or (kind == "smc" and g.shape[-1] == 12):
            return g
        return controller_named(kind).expand(g)

    def _rows(self, scn: Scenario, g: FloatArray
              ) -> tuple[FloatArray, list[QuadParams] | QuadParams, list[Disturbance] | None]:
        var = self.spec.variations
        if not var:
            return g, self.spec.plant, None
        plants = [self.spec.plant.scaled(mass=v.mass, inertia=v.inertia)
                  for v in var for _ in range(g.shape[0])]
        dists = [scn.disturbance.scaled(v.amplitude) for v in var for _ in range(g.shape[0])]
        return np.tile(g, (len(var), 1)), plants, dists

    def metrics(self, x: npt.ArrayLike) -> FloatArray:
        """Metrics of every flight: (n_cases, n_variations or 1, N, N_METRICS)."""
        g = self.gains(x)
        n = g.shape[0]
        n_var = max(1, len(self.spec.variations))
        jobs = [self._rows(scn, g) for scn in self.scenarios]
        if self.client is None:
            outs = [eval_chunk(scn, rows, self.spec.ctrl, plants, dists, self.spec.sensing)
                    for scn, (rows, plants, dists) in zip(self.scenarios, jobs, strict=True)]
        else:
            outs = self._dask(jobs)
        self.n_calls += 1
        self.n_rollouts += n * n_var * len(self.scenarios)
        return np.stack([o.reshape(n_var, n, N_METRICS) for o in outs])

    def _dask(self, jobs: list[tuple[FloatArray, Any, Any]]) -> list[FloatArray]:
        n_chunks = self.n_chunks or max(1, len(self.client.scheduler_info()["workers"]))
        futures = []
        for scn, (rows, plants, dists) in zip(self.scenarios, jobs, strict=True):
            per_case = []
            for sl in _chunks(rows.shape[0], n_chunks):
                p = plants if isinstance(plants, QuadParams) else plants[sl]
                d = None if dists is None else dists[sl]
                per_case.append(self.client.submit(eval_chunk, scn, rows[sl], self.spec.ctrl,
                                                   p, d, self.spec.sensing, sl.start,
                                                   pure=False))
            futures.append(per_case)
        return [np.concatenate(self.client.gather(fs)) for fs in futures]

    def score(self, m: FloatArray) -> FloatArray:
        """Scores (N,) from :meth:`metrics` output."""
        per_flight = m[..., M_F] + self.spec.tv_weight * m[..., M_TV]  # (cases, var, N)
        per_var = per_flight.sum(axis=0)
        agg = per_var.max(axis=0) if self.spec.aggregate == "worst" else per_var.mean(axis=0)
        return np.asarray(agg, dtype=np.float64)

    def __call__(self, x: npt.ArrayLike) -> FloatArray:
        return self.score(self.metrics(x))

    def disturbance_bound(self) -> FloatArray:
        """delta_i: the largest |d_i| any flight sees (per axis, rad/s^2 or m/s^2), for the
        paper's condition k_i >= delta_i (section III)."""
        amp = [v.amplitude for v in self.spec.variations] or [1.0]
        delta = np.zeros(6)
        for scn in self.scenarios:
            if scn.disturbance.kind == "off":
                continue
            a = np.abs(np.asarray(scn.disturbance.amplitude, dtype=np.float64))
            delta = np.maximum(delta, a * max(amp))
        return delta
