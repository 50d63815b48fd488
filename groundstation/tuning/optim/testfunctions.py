"""Standard test functions, batched: (N, D) -> (N,). Known optimum 0 at the origin."""

from __future__ import annotations

import numpy as np

from groundstation.tuning.optim.base import FloatArray


def sphere(x: FloatArray) -> FloatArray:
    """sum x_i^2; usual box [-5.12, 5.12]^D."""
    return np.asarray(np.sum(np.asarray(x) ** 2, axis=1), dtype=np.float64)


def rastrigin(x: FloatArray) -> FloatArray:
    """10 D + sum (x_i^2 - 10 cos(2 pi x_i)); box [-5.12, 5.12]^D, many local minima on the
    integer lattice (f = 1 at distance 1 from the origin)."""
    x = np.asarray(x)
    f = 10.0 * x.shape[1] + np.sum(x * x - 10.0 * np.cos(2.0 * np.pi * x), axis=1)
    return np.asarray(f, dtype=np.float64)


def rosenbrock(x: FloatArray) -> FloatArray:
    """sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2; optimum 0 at (1, ..., 1)."""
    x = np.asarray(x)
    f = np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)
    return np.asarray(f, dtype=np.float64)


TEST_FUNCTIONS = {"sphere": sphere, "rastrigin": rastrigin, "rosenbrock": rosenbrock}
