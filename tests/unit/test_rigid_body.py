"""The rigid body (SIM_RIGID_BODY 1) integrates its attitude on (q, w) and is regular at every
attitude, 90 deg of pitch included (sim_plant.dynamics, sim_plant.quaternion): torque-free
tumbling keeps its angular momentum and energy, a pitch loop follows its closed form without
a crash report, and the Euler state stays the state's public face (continuous, its rates
W^-1 w)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.airframe import QuadParams
from common.frames import euler_to_quat, quat_to_rot, rot_zyx
from sim_plant.crash import CRASH_NONE, advance_checked
from sim_plant.dynamics import C_Q, C_W, W_CARRY, new_work, rk4_step
from sim_plant.params import Disturbance, initial_state

NO_DIST = Disturbance().as_array()
DT_S = 1e-3


def _face_rates(x: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) from the state's Euler rates (eq 6)."""
    sf, cf, st, ct = math.sin(x[0]), math.cos(x[0]), math.sin(x[1]), math.cos(x[1])
    return np.array([x[6] - x[8] * st, x[7] * cf + x[8] * sf * ct, -x[7] * sf + x[8] * cf * ct])


def test_torque_free_tumbling_through_90_deg_keeps_momentum_and_energy() -> None:
    """Three distinct inertias, spun near the intermediate axis: the body flips over and over
    (the tennis-racket effect), through 90 deg of pitch, for 20 s. Measured at 1 kHz: the
    momentum drifts 6e-12, the energy 2e-13 (relative), the Euler face's rates give the
    integrated ones to 2e-14; the Euler-state integration it replaces blew up on this
    tumble (the state not finite after 9.3 s)."""
    p = QuadParams(rigid_body=True, kfax=0.0, kfay=0.0, kfaz=0.0, jr_kgm2=0.0,
                   ix_kgm2=5e-3, iy_kgm2=7.5e-3, iz_kgm2=1.1e-2)
    inertia = np.diag([p.ix_kgm2, p.iy_kgm2, p.iz_kgm2])
    x = initial_state((0.0, 0.0, 1e6))
    x[6:9] = (0.2, 6.0, 0.3)
    l0 = rot_zyx(x[0], x[1], x[2]) @ inertia @ _face_rates(x)
    e0 = 0.5 * _face_rates(x) @ inertia @ _face_rates(x)
    work, cmd, pa = new_work(), np.full(4, p.hover_omega_radps), p.as_array()
    drift_l = drift_e = face_err = 0.0
    cos_min = 1.0
    for k in range(20000):
        rk4_step(x, cmd, k * DT_S, DT_S, pa, NO_DIST, work)
        w = work[W_CARRY, C_W:C_W + 3]
        r = quat_to_rot(work[W_CARRY, C_Q:C_Q + 4])
        np.testing.assert_allclose(rot_zyx(x[0], x[1], x[2]), r, atol=1e-9)
        drift_l = max(drift_l, float(np.linalg.norm(r @ inertia @ w - l0) / np.linalg.norm(l0)))
        drift_e = max(drift_e, abs(0.5 * w @ inertia @ w - e0) / e0)
        face_err = max(face_err, float(np.linalg.norm(_face_rates(x) - w) / np.linalg.norm(w)))
        cos_min = min(cos_min, abs(math.cos(x[1])))
    assert cos_min < 5e-3  # within 0.3 deg of 90 deg of pitch
    assert drift_l < 1e-10 and drift_e < 1e-11
    assert face_err < 1e-9


def test_a_pitch_loop_at_220_deg_s_follows_the_closed_form() -> None:
    """PX4's default pitch rate limit, 220 deg/s, round the loop on the paper's
    airframe with its rotors equal (no torque but the friction): q' = -Kfay q|q| / Iy, so
    q(t) = q0 / (1 + a t) and theta(t) = theta0 + q0 ln(1 + a t) / a with a = Kfay q0 / Iy;
    no crash is reported at 90 deg or anywhere, roll and yaw stay 0 and pitch runs on
    continuously past 90, 180, 360 and 450 deg."""
    p = QuadParams(rigid_body=True)
    q0 = math.radians(220.0)
    x = initial_state((0.0, 0.0, 100.0))
    x[7] = q0
    x[12:16] = p.hover_omega_radps
    x_prev, work, cmd, pa = x.copy(), new_work(), np.full(4, p.hover_omega_radps), p.as_array()
    a = p.kfay * q0 / p.iy_kgm2
    t = 0.0
    while t < 3.0:
        assert advance_checked(x, x_prev, cmd, t, 2, DT_S, pa, NO_DIST, work) == CRASH_NONE
        t += 2 * DT_S
        theta = q0 * math.log1p(a * t) / a
        assert x[1] == pytest.approx(theta, abs=1e-10)
        assert abs(x[0]) < 1e-12 and abs(x[2]) < 1e-12
        assert x[7] == pytest.approx(q0 / (1.0 + a * t), abs=1e-10)
    assert x[1] > 2.5 * math.pi  # round the loop and past 90 deg again


def test_the_carried_attitude_yields_to_a_written_state() -> None:
    """(q, w) is carried from step to step only while the state is what the last step wrote:
    a state written from outside (a reset, a test) is what the next step starts from."""
    pa = QuadParams(rigid_body=True).as_array()
    cmd = np.array([240.0, 230.0, 235.0, 228.0])
    x = initial_state((0.0, 0.0, 10.0))
    x[6:9] = (1.0, -2.0, 0.5)
    work = new_work()
    for k in range(50):
        rk4_step(x, cmd, k * DT_S, DT_S, pa, NO_DIST, work)
    x[0:3], x[6:9] = (0.4, -0.3, 2.0), (0.3, 0.2, -0.1)
    fresh = x.copy()
    rk4_step(x, cmd, 0.0, DT_S, pa, NO_DIST, work)
    rk4_step(fresh, cmd, 0.0, DT_S, pa, NO_DIST, new_work())
    np.testing.assert_array_equal(x, fresh)
    # one step of 1 ms from the written attitude: turned by under a milliradian
    assert abs(work[W_CARRY, C_Q:C_Q + 4] @ euler_to_quat(0.4, -0.3, 2.0)) > 1.0 - 1e-6
