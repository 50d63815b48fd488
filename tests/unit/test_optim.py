"""The optimisers on their own (pure numpy): mechanics, bounds, reproducibility, test functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.tuning.optim import (
    PSO,
    Box,
    CSConfig,
    CuckooSearch,
    PSOConfig,
    apply_bounds,
    levy_steps,
    make_optimizer,
    mantegna_sigma_u,
    minimize,
)
from groundstation.tuning.optim.testfunctions import rastrigin, sphere

ALGOS = ("pso", "cs")


def run(algo: str, fn, dim: int, pop: int, batches: int, seed: int, lo=-5.12, hi=5.12,
        mode="clip"):
    opt = make_optimizer(algo, Box.uniform(lo, hi, dim), np.random.default_rng(seed), pop, mode)
    return opt, minimize(opt, fn, batches)


# Budgets (evaluations) at which both reach the known optimum 0 on every one of 5 seeds.
@pytest.mark.parametrize("algo", ALGOS)
def test_sphere_2d_reaches_optimum_in_10000_evals(algo: str) -> None:
    for seed in range(5):
        _, r = run(algo, sphere, 2, 50, 200, seed)
        assert r.f < 1e-4, (algo, seed, r.f)
        assert np.all(np.abs(r.x) < 1e-2)


@pytest.mark.parametrize("algo", ALGOS)
def test_rastrigin_2d_finds_global_basin_in_10000_evals(algo: str) -> None:
    # Every local minimum but the global one has f >= 0.99: f < 0.1 means the global basin.
    for seed in range(5):
        _, r = run(algo, rastrigin, 2, 50, 200, seed)
        assert r.f < 0.1, (algo, seed, r.f)


def test_pso_sphere_12d_in_20000_evals() -> None:
    for seed in range(3):
        _, r = run("pso", sphere, 12, 50, 400, seed)
        assert r.f < 1e-10


def test_cs_sphere_12d_in_20000_evals() -> None:
    # CS converges far more slowly than PSO here (alpha = 0.01 towards the best): stated.
    for seed in range(3):
        _, r = run("cs", sphere, 12, 50, 400, seed)
        assert r.f < 0.2


@pytest.mark.parametrize("algo", ALGOS)
def test_same_seed_bit_identical_other_seed_differs(algo: str) -> None:
    _, a = run(algo, rastrigin, 5, 20, 15, seed=7)
    _, b = run(algo, rastrigin, 5, 20, 15, seed=7)
    _, c = run(algo, rastrigin, 5, 20, 15, seed=8)
    assert a.f == b.f and np.array_equal(a.x, b.x) and a.history_best_f == b.history_best_f
    assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("mode", ("clip", "reflect"))
def test_bounds_never_violated_and_best_is_min_over_evaluated(algo: str, mode: str) -> None:
    # Optimum far outside the box: the swarm presses on the upper faces all the time.
    box = Box(np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 3.0]))
    seen: list[np.ndarray] = []
    vals: list[np.ndarray] = []

    def f(x: np.ndarray) -> np.ndarray:
        assert np.all(x >= box.lo) and np.all(x <= box.hi)
        v = np.sum((x - 10.0) ** 2, axis=1)
        seen.append(x.copy())
        vals.append(v)
        return v

    opt = make_optimizer(algo, box, np.random.default_rng(3), 15, mode)
    r = minimize(opt, f, 30)
    allf = np.concatenate(vals)
    assert r.n_evals == allf.size == 15 * 30
    assert r.f == allf.min() == opt.best_f
    assert np.array_equal(r.x, np.concatenate(seen)[np.argmin(allf)])
    assert np.array_equal(opt.best_x, r.x)
    assert np.all(np.diff(r.history_best_f) <= 0)
    if mode == "clip" and algo == "pso":  # the box's optimum is its corner (1, 0.5, 3)
        assert np.allclose(r.x, box.hi, atol=1e-6)


def test_nan_fitness_never_wins() -> None:
    def f(x: np.ndarray) -> np.ndarray:
        v = sphere(x)
        v[::2] = np.nan
        return v

    for algo in ALGOS:
        _, r = run(algo, f, 3, 10, 5, 0)
        assert math.isfinite(r.f)


@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
@settings(max_examples=200, deadline=None)
def test_apply_bounds_lands_inside(v: list[float]) -> None:
    box = Box(np.array([0.0, -1.0, 10.0]), np.array([50.0, 1.0, 10.5]))
    x = np.array([v])
    for mode in ("clip", "reflect"):
        y, out = apply_bounds(x, box, mode)
        assert np.all(y >= box.lo) and np.all(y <= box.hi)
        inside = ~out[0]
        assert np.array_equal(y[0][inside], x[0][inside])


def test_reflect_mirrors_at_the_face() -> None:
    box = Box.uniform(0.0, 50.0, 2)
    y, out = apply_bounds(np.array([[52.0, -3.0]]), box, "reflect")
    assert np.allclose(y, [[48.0, 3.0]]) and out.all()


def test_pso_clip_zeroes_velocity_of_clipped_components() -> None:
    box = Box.uniform(0.0, 1.0, 4)
    opt = PSO(box, np.random.default_rng(0), PSOConfig(n_particles=8, v0_frac=5.0))
    x = opt.ask()
    opt.tell(x, sphere(x))
    x2 = opt.ask()
    at_face = (x2 == 0.0) | (x2 == 1.0)
    assert at_face.any()
    assert np.all(opt.v[at_face] == 0.0)


def test_mantegna_sigma_and_levy_tails() -> None:
    # eq (50) at beta = 1.5; Levy steps are heavy-tailed (far more mass beyond 10 than N(0,1)).
    assert mantegna_sigma_u(1.5) == pytest.approx(0.696574, rel=1e-5)
    s = levy_steps(np.random.default_rng(0), (200_000,), 1.5)
    assert np.mean(np.abs(s) > 10.0) > 0.005
    assert abs(np.median(s)) < 0.02


def test_cs_alternates_levy_and_discovery_and_counts_evaluations() -> None:
    cs = CuckooSearch(Box.uniform(-1, 1, 3), np.random.default_rng(0), CSConfig(n_nests=10))
    phases = []
    for _ in range(5):
        phases.append(cs.phase)
        x = cs.ask()
        cs.tell(x, sphere(x))
    assert phases == ["init", "levy", "discover", "levy", "discover"]


def test_tell_rejects_a_foreign_batch() -> None:
    for algo in ALGOS:
        opt = make_optimizer(algo, Box.uniform(0, 1, 2), np.random.default_rng(0), 5)
        x = opt.ask()
        with pytest.raises(ValueError):
            opt.tell(x + 0.1, sphere(x))


def test_bad_settings_are_refused_with_the_value() -> None:
    with pytest.raises(ValueError, match="n_particles = 1"):
        PSOConfig(n_particles=1)
    with pytest.raises(ValueError, match="pa = 1.5"):
        CSConfig(pa=1.5)
    with pytest.raises(ValueError, match="lo < hi"):
        Box.uniform(1.0, 1.0, 3)
    with pytest.raises(TypeError):
        make_optimizer("pso", Box.uniform(0, 1, 2), np.random.RandomState(0), 5)  # type: ignore[arg-type]
