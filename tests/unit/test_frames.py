"""Frames: ENU/FLU <-> NED/FRD round trips, known values, geodesy."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from common import frames as fr

ang = st.floats(-math.pi + 1e-6, math.pi)
pitch = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)
pos = st.floats(-1e4, 1e4)


def _close_angle(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(fr.wrap_pi(a - b)) < tol


@given(ang, pitch, ang)
def test_attitude_round_trip_and_unit_norm(phi, theta, psi):
    q = fr.euler_enu_to_quat_ned(phi, theta, psi)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    back = fr.quat_ned_to_euler_enu(q)
    assert all(_close_angle(a, b, 1e-7) for a, b in zip(back, (phi, theta, psi), strict=True))


@given(ang, pitch, ang)
def test_quaternion_is_T_R_Tb(phi, theta, psi):
    """R_ned_frd = T R_enu_flu T_b: the derivation in the module docstring."""
    r_expected = fr.T_ENU_NED @ fr.rot_zyx(phi, theta, psi) @ fr.T_FRD_FLU
    np.testing.assert_allclose(fr.quat_to_rot(fr.euler_enu_to_quat_ned(phi, theta, psi)),
                               r_expected, atol=1e-12)


def test_known_values():
    # ENU yaw 90 deg points the nose north: NED yaw 0.
    r, p, y = fr.quat_to_euler(fr.euler_enu_to_quat_ned(0.0, 0.0, math.pi / 2))
    assert abs(y) < 1e-12 and abs(r) < 1e-12 and abs(p) < 1e-12
    # ENU yaw 0 (nose east) is NED yaw +90 deg.
    assert abs(fr.quat_to_euler(fr.euler_enu_to_quat_ned(0, 0, 0))[2] - math.pi / 2) < 1e-12
    # Positive roll (right wing down) stays positive.
    assert fr.quat_to_euler(fr.euler_enu_to_quat_ned(0.3, 0.0, 0.0))[0] > 0.29
    # Right wing (FRD +y) points down when rolled right: world NED z > 0.
    r_ned = fr.quat_to_rot(fr.euler_enu_to_quat_ned(0.3, 0.0, 0.0))
    assert (r_ned @ np.array([0.0, 1.0, 0.0]))[2] > 0
    # Positive core pitch tilts thrust (body up) towards +x east (eq 13): nose down in NED.
    assert fr.quat_to_euler(fr.euler_enu_to_quat_ned(0.0, 0.2, 0.0))[1] < 0
    assert (fr.rot_zyx(0.0, 0.2, 0.0) @ np.array([0, 0, 1.0]))[0] > 0


@given(pos, pos, pos)
def test_vector_round_trip(e, n, u):
    v = fr.enu_to_ned([e, n, u])
    assert tuple(v) == (n, e, -u)
    assert tuple(fr.ned_to_enu(v)) == (e, n, u)


@given(ang)
def test_yaw_round_trip(psi):
    assert _close_angle(fr.yaw_ned_to_enu(fr.yaw_enu_to_ned(psi)), psi)
    assert -math.pi < fr.yaw_enu_to_ned(psi) <= math.pi


def test_wrap_pi_edges():
    assert fr.wrap_pi(math.pi) == math.pi
    assert fr.wrap_pi(-math.pi) == math.pi
    assert abs(fr.wrap_pi(3 * math.pi / 2) + math.pi / 2) < 1e-12


@given(ang, pitch, st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_body_rates(phi, theta, dphi, dtheta, dpsi):
    p, q, r = fr.euler_rates_to_body_rates(phi, theta, dphi, dtheta, dpsi)
    back = fr.body_rates_to_euler_rates(phi, theta, p, q, r)
    np.testing.assert_allclose(back, (dphi, dtheta, dpsi), atol=1e-6)
    assert fr.body_rates_frd_to_flu(*fr.body_rates_flu_to_frd(p, q, r)) == (p, q, r)


def test_body_rates_match_quaternion_derivative():
    """FRD rates from the FLU ones equal the rates of R_ned_frd by finite differences."""
    e0, de, h = np.array([0.2, -0.1, 0.7]), np.array([0.3, -0.5, 0.4]), 1e-6
    r0 = fr.quat_to_rot(fr.euler_enu_to_quat_ned(*e0))
    r1 = fr.quat_to_rot(fr.euler_enu_to_quat_ned(*(e0 + h * de)))
    w = r0.T @ (r1 - r0) / h  # skew(omega_frd)
    omega_frd = np.array([w[2, 1], w[0, 2], w[1, 0]])
    rates_flu = fr.euler_rates_to_body_rates(e0[0], e0[1], *de)
    np.testing.assert_allclose(omega_frd, fr.body_rates_flu_to_frd(*rates_flu), atol=1e-5)


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-100, 500))
def test_geodetic_round_trip(e, n, u):
    home = fr.Home()
    lat, lon, alt = fr.enu_to_geodetic(e, n, u, home)
    back = fr.geodetic_to_enu(lat, lon, alt, home)
    np.testing.assert_allclose(back, (e, n, u), atol=1e-6)


def test_home_default_and_north():
    home = fr.Home()
    assert (home.lat_deg, home.lon_deg, home.alt_m) == (47.397742, 8.545594, 488.0)
    lat, lon, alt = fr.enu_to_geodetic(0.0, 111.0, 0.0, home)
    assert lat > home.lat_deg and abs(lon - home.lon_deg) < 1e-9
