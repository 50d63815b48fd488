"""Closed-loop rollouts on the paper's scenarios (issue 2's "what must be shown")."""

from __future__ import annotations

import numpy as np
import pytest

from common.airframe import QuadParams
from common.parameters import PAPER_CS_K, PAPER_CS_LAMBDA, PAPER_PSO_K, PAPER_PSO_LAMBDA
from fc.core.control import O_KCUR, ControllerConfig
from groundstation.tuning.metrics import (
    M_DIVERGED,
    M_F,
    M_ISE,
    M_MP,
    M_RES,
    M_T_DIV,
    M_TV,
    N_METRICS,
)
from groundstation.tuning.rollout import TR_OUT
from groundstation.tuning.scenarios import circle_land, hover
from groundstation.tuning.sim import evaluate_batch, simulate
from sim_plant.params import Disturbance

PSO = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
CS = np.array(PAPER_CS_LAMBDA + PAPER_CS_K)
pytestmark = pytest.mark.usefixtures("kernels_warm")


def test_hover_with_paper_pso_gains_matches_table3() -> None:
    r = simulate(hover(), PSO)
    m = r.metrics
    assert not r.diverged
    for axis in (3, 4, 5):
        assert m[M_MP + axis] < 0.1  # overshoot under 0.1 % on x, y, z
    assert m[M_ISE + 4] == pytest.approx(2.3509, rel=0.15)  # Table III, y
    assert m[M_ISE + 5] == pytest.approx(1.5974, rel=0.15)  # Table III, z
    final = r.trace[-1, 1:17]
    np.testing.assert_allclose(final[3:6], (1.0, 2.0, 2.0), atol=1e-3)


def test_hover_with_paper_cs_gains_is_reported_as_diverged() -> None:
    # Honest report: with rotor speeds clipped to [0, 400] rad/s the Table II CS gains lose
    # attitude control at once (an independent prototype saw the same).
    r = simulate(hover(), CS)
    m = r.metrics
    assert r.diverged and m[M_DIVERGED] == 1.0
    assert 0.0 < m[M_T_DIV] < 1.0
    assert np.isfinite(m[M_F]) and m[M_F] > 1000.0  # graded penalty, not NaN
    assert np.isfinite(r.trace).all()


def test_graded_penalty_prefers_later_divergence() -> None:
    rng = np.random.default_rng(7)
    g = rng.uniform(0, 50, (64, 12))
    m = evaluate_batch(hover(), g)
    div = m[m[:, M_DIVERGED] > 0.5]
    assert len(div) > 3
    order = np.argsort(div[:, M_T_DIV])
    assert np.all(np.diff(div[order, M_F] - div[order][:, M_ISE:M_ISE + 6].sum(1)) <= 1e-9)


def test_batched_rollout_equals_single_for_random_gains() -> None:
    rng = np.random.default_rng(3)
    g = np.vstack([PSO, rng.uniform(0, 50, (5, 12)), rng.uniform(0, 5, (2, 12)) + PSO])
    scn = hover(Disturbance("paper"))
    batch = evaluate_batch(scn, g)
    single = np.stack([simulate(scn, gi).metrics for gi in g])
    assert batch.shape == (len(g), N_METRICS)
    np.testing.assert_array_equal(batch, single)


def test_robust_batch_uses_one_plant_per_row() -> None:
    plants = [QuadParams(), QuadParams().scaled(mass=1.2)]
    m = evaluate_batch(hover(), np.vstack([PSO, PSO]), plants=plants)
    heavy = simulate(hover(), PSO, plant=plants[1]).metrics
    np.testing.assert_array_equal(m[1], heavy)
    assert m[0, M_ISE + 5] != m[1, M_ISE + 5]


def test_control_rate_is_a_parameter() -> None:
    slow = simulate(hover(), PSO, ControllerConfig(rate_hz=250.0)).metrics
    fast = simulate(hover(), PSO, ControllerConfig(rate_hz=1000.0)).metrics
    assert not slow[M_DIVERGED] and not fast[M_DIVERGED]
    # The step response is dominated by the position loop: the rate barely changes it.
    assert slow[M_ISE + 5] == pytest.approx(fast[M_ISE + 5], rel=0.02)
    with pytest.raises(ValueError, match="whole number"):
        simulate(hover(), PSO, ControllerConfig(rate_hz=300.0))


def test_pid_baseline_flies_the_hover_scenario() -> None:
    kp = [400, 400, 100, 4, 4, 6]
    ki = [0, 0, 0, 0.5, 0.5, 1.0]
    kd = [40, 40, 20, 4, 4, 5]
    r = simulate(hover(), np.array(kp + ki + kd, float), ControllerConfig(kind="pid"))
    assert not r.diverged
    np.testing.assert_allclose(r.trace[-1, 4:7], (1.0, 2.0, 2.0), atol=0.05)
    assert r.metrics[M_F] < 10.0


def test_adaptive_gains_stay_bounded_and_reduce_the_residual() -> None:
    scn = hover(Disturbance("paper"), duration_s=120.0)
    fixed = simulate(scn, PSO, ControllerConfig(switching="sat"))
    cfg = ControllerConfig(switching="sat", adaptive=True)
    adapt = simulate(scn, PSO, cfg)
    assert not fixed.diverged and not adapt.diverged
    k = adapt.trace[:, TR_OUT + O_KCUR:TR_OUT + O_KCUR + 6]
    upper = np.maximum(cfg.ad_kmax, PSO[6:])
    assert np.all(k >= 0.0) and np.all(k <= upper + 1e-12)
    # The position residuals under A sin(0.5 t) (A = 1 m/s^2) fall by at least 2x ...
    res_fixed = fixed.metrics[M_RES + 3:M_RES + 6]
    res_adapt = adapt.metrics[M_RES + 3:M_RES + 6]
    assert np.all(res_adapt < 0.5 * res_fixed)
    # ... but do not converge to zero, as the paper claims; they stay above 1 cm.
    assert np.all(res_adapt > 0.01)


def test_adaptive_with_sign_switching_holds_on_this_plant() -> None:
    # It used to diverge (t = 1.75 s): the adapted position k acted through sgn and made the
    # desired attitude jump; the adapted excess now acts through the boundary layer
    # (fc.core.smc.adaptive_excess, issue 14; tests/unit/test_controllers.py).
    r = simulate(hover(Disturbance("paper")), PSO, ControllerConfig(adaptive=True))
    assert not r.diverged


def test_chattering_is_measured() -> None:
    sign = simulate(hover(), PSO).metrics
    sat = simulate(hover(), PSO, ControllerConfig(switching="sat", bl_phi=0.05)).metrics
    assert sat[M_TV] < 0.1 * sign[M_TV]


def test_circle_land_tracks_and_lands() -> None:
    for dist in ("off", "paper"):
        r = simulate(circle_land(Disturbance(dist)), PSO)
        assert not r.diverged
        x, ref = r.trace[:, 4:7], r.trace[:, 17:20]
        err = np.linalg.norm(x - ref, axis=1)
        assert err.max() < (0.05 if dist == "off" else 0.3)
        assert r.trace[-1, 6] < 0.02  # on the ground at the end
