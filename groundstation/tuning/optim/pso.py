"""Particle swarm optimisation exactly as the paper's eqs (44)-(47).

    Pb_i <- X_i if f(X_i) < f(Pb_i)                      (44)  personal best
    Pg   = argmin_i f(Pb_i)                               (45)  global best
    V_i  <- w V_i + c1 r1 (Pb_i - X_i) + c2 r2 (Pg - X_i) (46)  r1, r2 ~ U(0,1) per component
    X_i  <- X_i + V_i                                     (47)

Paper settings: w = 0.8, c1 = 0.8, c2 = 1.2, N = 200, G = 20, box [0, 50]^12. Initial
positions uniform in the box, initial velocities uniform in +-``v0_frac`` of the box width
("randomly dispersed"; the paper gives no range). No velocity clamp unless ``v_max_frac``.
Bounds: see :mod:`groundstation.tuning.optim.base` (clip and zero that velocity component,
or reflect and reverse it).

One ask returns the whole swarm, so G iterations cost N x G evaluations: iteration 1 is the
initial swarm, each later one follows an update (46)-(47).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.tuning.optim.base import BOUND_MODES, Box, FloatArray, apply_bounds


@dataclass(frozen=True)
class PSOConfig:
    n_particles: int = 200
    w: float = 0.8
    c1: float = 0.8
    c2: float = 1.2
    v0_frac: float = 0.1
    v_max_frac: float = 0.0  # 0 = no clamp (the paper has none)
    bound_mode: str = "clip"

    def __post_init__(self) -> None:
        if self.n_particles < 2:
            raise ValueError(f"PSO n_particles = {self.n_particles}: need at least 2")
        if self.bound_mode not in BOUND_MODES:
            raise ValueError(f"bound mode {self.bound_mode!r}: expected {BOUND_MODES}")
        for name in ("w", "c1", "c2", "v0_frac", "v_max_frac"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PSO {name} = {getattr(self, name)!r}: must be >= 0")


class PSO:
    """Ask/tell PSO over ``box`` drawing every random number from ``rng``."""

    def __init__(self, box: Box, rng: np.random.Generator, config: PSOConfig | None = None,
                 x0: FloatArray | None = None) -> None:
        self.cfg = config or PSOConfig()
        self.box = box
        self.rng = rng
        n, d = self.cfg.n_particles, box.dim
        self.x = box.sample(rng, n)
        if x0 is not None:  # seed some particles (e.g. a known gain set), clipped to the box
            x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))[:n]
            self.x[: x0.shape[0]] = np.clip(x0, box.lo, box.hi)
        self.v = (2.0 * rng.random((n, d)) - 1.0) * self.cfg.v0_frac * box.width
        self.pbest_x = self.x.copy()
        self.pbest_f = np.full(n, np.inf)
        self.best_x = self.x[0].copy()
        self.best_f = np.inf
        self._evaluated = False

    def ask(self) -> FloatArray:
        if self._evaluated:
            self._move()
        return self.x.copy()

    def tell(self, x: FloatArray, f: FloatArray) -> None:
        if x.shape != self.x.shape or not np.array_equal(x, self.x):
            raise ValueError("PSO.tell: x is not the swarm last returned by ask()")
        better = f < self.pbest_f  # eq (44)
        self.pbest_x[better] = x[better]
        self.pbest_f[better] = f[better]
        j = int(np.argmin(self.pbest_f))  # eq (45)
        if self.pbest_f[j] < self.best_f:
            self.best_f = float(self.pbest_f[j])
            self.best_x = self.pbest_x[j].copy()
        self._evaluated = True

    def _move(self) -> None:
        c = self.cfg
        n, d = self.x.shape
        r1 = self.rng.random((n, d))
        r2 = self.rng.random((n, d))
        self.v = (c.w * self.v + c.c1 * r1 * (self.pbest_x - self.x)
                  + c.c2 * r2 * (self.best_x - self.x))  # eq (46)
        if c.v_max_frac > 0:
            vmax = c.v_max_frac * self.box.width
            self.v = np.clip(self.v, -vmax, vmax)
        x, out = apply_bounds(self.x + self.v, self.box, c.bound_mode)  # eq (47)
        if c.bound_mode == "clip":
            self.v[out] = 0.0
        else:
            self.v[out] = -self.v[out]
        self.x = x
