"""The plant model (docs/architecture.md section 4): equilibrium, symmetry, integrator order,
ground."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.airframe import QuadParams
from sim_plant.dynamics import derivatives, new_work, rk4_step
from sim_plant.params import Disturbance, initial_state

P = QuadParams()
PA = P.as_array()
NO_DIST = Disturbance().as_array()


def accel(x: np.ndarray, omega: np.ndarray, p: np.ndarray = PA) -> np.ndarray:
    dx = np.zeros(16)
    derivatives(x, omega, np.zeros(6), p, dx)
    return dx


@given(yaw=st.floats(-3.0, 3.0), z=st.floats(0.5, 50.0))
@settings(max_examples=30, deadline=None)
def test_hover_rotor_speed_gives_zero_acceleration(yaw: float, z: float) -> None:
    x = initial_state((1.0, -2.0, z), yaw)
    dx = accel(x, np.full(4, P.hover_omega_radps))
    np.testing.assert_allclose(dx[6:12], 0.0, atol=1e-12)
    assert P.hover_omega_radps == pytest.approx(231.1, abs=0.1)


def fly(omega: np.ndarray, seconds: float, dt: float = 1e-3, x0: np.ndarray | None = None,
        p: np.ndarray = PA) -> np.ndarray:
    x = initial_state((0.0, 0.0, 10.0)) if x0 is None else x0.copy()
    w = new_work()
    for k in range(int(round(seconds / dt))):
        rk4_step(x, omega, k * dt, dt, p, NO_DIST, w)
    return x


def test_symmetric_roll_inputs_give_mirrored_motion() -> None:
    h = P.hover_omega_radps
    right = fly(np.array([h, h - 2.0, h, h + 2.0]), 0.5)
    left = fly(np.array([h, h + 2.0, h, h - 2.0]), 0.5)
    assert right[0] > 0.01  # U2 = b (w4^2 - w2^2) > 0 rolls positive
    assert left[0] == pytest.approx(-right[0], rel=1e-9)
    assert left[4] == pytest.approx(-right[4], rel=1e-6)  # y mirrored
    assert left[5] == pytest.approx(right[5], rel=1e-12)  # same height
    assert right[4] < 0.0  # a positive roll accelerates towards -y (eq 14)


def test_symmetric_pitch_inputs_give_mirrored_motion() -> None:
    h = P.hover_omega_radps
    fwd = fly(np.array([h - 2.0, h, h + 2.0, h]), 0.5)
    back = fly(np.array([h + 2.0, h, h - 2.0, h]), 0.5)
    assert fwd[1] > 0.01 and fwd[3] > 0.0  # positive pitch accelerates towards +x (eq 13)
    assert back[1] == pytest.approx(-fwd[1], rel=1e-9)
    assert back[3] == pytest.approx(-fwd[3], rel=1e-6)


def test_yaw_torque_sign_and_no_tilt() -> None:
    h = P.hover_omega_radps
    x = fly(np.array([h + 5.0, h - 5.0, h + 5.0, h - 5.0]), 0.5)
    assert x[2] > 0.0  # U4 = d (w1^2 - w2^2 + w3^2 - w4^2) > 0
    assert abs(x[0]) < 1e-9 and abs(x[1]) < 1e-9


def test_rk4_error_shrinks_about_16_times_when_step_halves() -> None:
    h = P.hover_omega_radps
    omega = np.array([h + 3.0, h - 1.0, h + 0.5, h + 2.0])
    x0 = initial_state((0.0, 0.0, 20.0), 0.3)
    x0[6:9] = (0.5, -0.3, 0.2)
    ref = fly(omega, 1.0, dt=1e-4, x0=x0)
    e1 = np.abs(fly(omega, 1.0, dt=0.02, x0=x0) - ref)[:12].max()
    e2 = np.abs(fly(omega, 1.0, dt=0.01, x0=x0) - ref)[:12].max()
    assert 12.0 < e1 / e2 < 20.0


def test_rotor_speeds_are_clipped_before_forces() -> None:
    x = initial_state((0.0, 0.0, 5.0))
    a_max = accel(x, np.full(4, P.omega_max_radps))[11]
    a_over = accel(x, np.full(4, 5 * P.omega_max_radps))[11]
    assert a_over == a_max
    assert accel(x, np.full(4, -100.0))[11] == pytest.approx(-P.g_mps2)


def test_ground_holds_the_vehicle_at_rest() -> None:
    x = fly(np.zeros(4), 2.0, x0=initial_state())
    np.testing.assert_array_equal(x[3:12], 0.0)
    # Below-hover thrust still rests; an idle drop from 1 m lands and stops at z = 0.
    x = fly(np.full(4, 150.0), 2.0, x0=initial_state((0.0, 0.0, 1.0)))
    assert x[5] == 0.0 and x[11] == 0.0


def test_ground_releases_when_thrust_exceeds_weight() -> None:
    x = fly(np.full(4, P.hover_omega_radps * 1.1), 0.5, x0=initial_state())
    assert x[5] > 0.1 and x[11] > 0.0


def test_motor_lag_delays_the_rotors() -> None:
    p = QuadParams(tau_motor_s=0.05).as_array()
    x0 = initial_state((0.0, 0.0, 10.0))
    x = fly(np.full(4, 300.0), 0.05, x0=x0, p=p)
    assert x[12] == pytest.approx(300.0 * (1 - math.exp(-1)), rel=1e-3)
    x = fly(np.full(4, 300.0), 0.05, x0=x0)
    assert x[12] == 300.0


def test_paper_disturbance_enters_the_accelerations() -> None:
    from sim_plant.dynamics import disturbance

    out = np.zeros(6)
    disturbance(math.pi, Disturbance("paper", (1, 2, 3, 4, 5, 6)).as_array(), out)
    np.testing.assert_allclose(out, np.array([1, 2, 3, 4, 5, 6]) * math.sin(0.5 * math.pi))
    disturbance(1.0, Disturbance("constant", (1, 2, 3, 4, 5, 6)).as_array(), out)
    np.testing.assert_allclose(out, [1, 2, 3, 4, 5, 6])


def test_literal_friction_flag_changes_sign_preservation() -> None:
    x = initial_state((0.0, 0.0, 10.0))
    x[6] = -10.0  # rolling at -10 rad/s
    h = np.full(4, P.hover_omega_radps)
    assert accel(x, h)[6] > 0  # p|p| friction opposes the motion
    lit = QuadParams(friction_literal=True).as_array()
    assert accel(x, h, lit)[6] < 0  # the printed p^2 form pushes the same way


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        QuadParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match="ix_kgm2"):
        QuadParams(ix_kgm2=float("nan"))
    with pytest.raises(ValueError, match="disturbance kind"):
        Disturbance("gusty")


def _reference_rk4(x: np.ndarray, omega: np.ndarray, t: float, h: float, p: np.ndarray,
                   dist: np.ndarray) -> np.ndarray:
    """Textbook RK4 over :func:`derivatives` (sin/cos from libm at every stage)."""
    from sim_plant.dynamics import disturbance

    def f(xx: np.ndarray, tt: float) -> np.ndarray:
        d6, dx = np.zeros(6), np.zeros(16)
        disturbance(tt, dist, d6)
        derivatives(xx, omega, d6, p, dx)
        return dx

    k1 = f(x, t)
    k2 = f(x + 0.5 * h * k1, t + 0.5 * h)
    k3 = f(x + 0.5 * h * k2, t + 0.5 * h)
    k4 = f(x + h * k3, t + h)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.4, 1.4), min_size=3, max_size=3),
       st.lists(st.floats(-30.0, 30.0), min_size=3, max_size=3),
       st.floats(0.0, 50.0), st.booleans(), st.booleans())
def test_rk4_step_equals_textbook_rk4(angles: list[float], rates: list[float], t: float,
                                      sine: bool, lag: bool) -> None:
    """The step's shortcuts (rotor inputs formed once, stage sines and cosines by the
    addition formulas, scalar disturbance factors) change nothing beyond rounding, for
    slow and fast rotation (the fast case takes the libm path)."""
    p = (P if not lag else QuadParams(tau_motor_s=0.02)).as_array()
    dist = Disturbance("paper", (0.3, -0.2, 0.1, 0.5, -0.4, 0.2)).as_array() if sine \
        else NO_DIST
    x = initial_state((1.0, -2.0, 3.0))
    x[0:3], x[6:9] = angles, rates
    x[9:12] = (0.5, -1.0, 0.2)
    x[12:16] = (390.0, 399.0, 385.0, 395.0)
    omega = np.array([380.0, 398.0, 392.0, 399.5])
    want = _reference_rk4(x.copy(), omega, t, 1e-3, p, dist)
    got = x.copy()
    rk4_step(got, omega, t, 1e-3, p, dist, new_work())
    if not lag:
        want[12:16] = omega  # without lag the stored rotor speeds are the applied ones
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_rk4_advance_is_n_steps_and_flags_a_non_finite_state() -> None:
    from sim_plant.dynamics import rk4_advance

    dist = Disturbance("paper").as_array()
    x0 = initial_state((0.0, 0.0, 2.0))
    x0[6] = 0.3
    omega = np.array([230.0, 228.0, 231.0, 229.0])
    a, b = x0.copy(), x0.copy()
    w = new_work()
    assert rk4_advance(a, omega, 0.004, 2, 1e-3, PA, dist, w)
    rk4_step(b, omega, 0.004, 1e-3, PA, dist, w)
    rk4_step(b, omega, 0.005, 1e-3, PA, dist, w)
    np.testing.assert_array_equal(a, b)
    a[7] = math.nan
    assert not rk4_advance(a, omega, 0.0, 2, 1e-3, PA, dist, w)


def _world_momentum(x: np.ndarray, p: QuadParams) -> np.ndarray:
    """The body's angular momentum in the ENU world frame (kg m^2/s)."""
    phi, th, psi = x[0], x[1], x[2]
    cf, sf, ct, st_, cp, sp = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                               math.cos(psi), math.sin(psi))
    r = np.array([[cp * ct, cp * st_ * sf - sp * cf, cp * st_ * cf + sp * sf],
                  [sp * ct, sp * st_ * sf + cp * cf, sp * st_ * cf - cp * sf],
                  [-st_, ct * sf, ct * cf]])
    w = np.array([x[6] - x[8] * st_, x[7] * cf + x[8] * sf * ct, -x[7] * sf + x[8] * cf * ct])
    return r @ (np.diag([p.ix_kgm2, p.iy_kgm2, p.iz_kgm2]) @ w)


@pytest.mark.parametrize("rigid", [True, False])
def test_the_rigid_body_keeps_its_angular_momentum_without_torque(rigid: bool) -> None:
    """SIM_RIGID_BODY 1 is a rigid body: tumbling torque-free (equal rotors, no friction or
    gyroscopic term) its world-frame angular momentum stays what it was; the paper's
    Euler-acceleration model (typo 6) does not keep it."""
    p = QuadParams(rigid_body=rigid, kfax=0.0, kfay=0.0, kfaz=0.0, jr_kgm2=0.0)
    x = initial_state((0.0, 0.0, 100.0))
    x[0:3] = (0.3, 0.2, 0.1)
    x[6:9] = (3.0, -2.0, 5.0)
    l0 = _world_momentum(x, p)
    work, cmd = new_work(), np.full(4, p.hover_omega_radps)
    for k in range(2000):
        rk4_step(x, cmd, k * 1e-3, 1e-3, p.as_array(), NO_DIST, work)
    drift = np.linalg.norm(_world_momentum(x, p) - l0) / np.linalg.norm(l0)
    assert (drift < 1e-6) if rigid else (drift > 1e-2)
