"""The rigid body's attitude as a unit quaternion: the kernels of its singularity-free step
(sim_plant.dynamics, ``P_RIGID_BODY``).

q = (w, x, y, z) turns body FLU vectors into world ENU ones, R(q) = Rz(psi) Ry(theta) Rx(phi)
for the Euler ZYX angles of the state (common.state_layout). One RK4 step integrates the
attitude as a rotation vector t from the step's start, q(t) = q0 (x) exp(t), whose rate
is dexp^-1 of the body rates (:func:`rotation_vector_rate`): t stays within a few hundredths of
a radian, far from the map's own singularity at |t| = 2 pi, so the step is regular at every
attitude, and q0 (x) exp(t) is a unit quaternion to rounding (Munthe-Kaas RK, 4th order as the
translational part). The Euler state is then written from q (:func:`euler_face`).
"""

from __future__ import annotations

import math

from common.jit import inline_kernel

# Below this |t| (rad) exp(t) and dexp^-1 come from short series (truncation < 1e-19).
_SERIES_RAD = 0.1
# Below this cos(theta) the pitch is taken as exactly +-90 deg and roll as it was: roll and
# yaw alone are undefined there, their atan2 would return rounding (atan2 error ~ 1e-16 / c).
_GIMBAL_COS = 1e-8
_TWO_PI = 2.0 * math.pi


@inline_kernel
def quat_from_euler(phi, theta, psi):  # type: ignore[no-untyped-def]
    """The unit quaternion (w, x, y, z) of the Euler ZYX angles (rad)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp)


@inline_kernel
def quat_mul_exp(q0, q1, q2, q3, t0, t1, t2):  # type: ignore[no-untyped-def]
    """q (x) exp(t): q turned further by the rotation vector t (rad, body frame)."""
    n2 = t0 * t0 + t1 * t1 + t2 * t2
    if n2 < _SERIES_RAD * _SERIES_RAD:
        s = 0.25 * n2  # (|t| / 2)^2
        c = 1.0 - s / 2.0 * (1.0 - s / 12.0 * (1.0 - s / 30.0 * (1.0 - s / 56.0)))
        k = 0.5 * (1.0 - s / 6.0 * (1.0 - s / 20.0 * (1.0 - s / 42.0 * (1.0 - s / 72.0))))
    else:
        n = math.sqrt(n2)
        c, k = math.cos(0.5 * n), math.sin(0.5 * n) / n
    e1, e2, e3 = k * t0, k * t1, k * t2
    return (q0 * c - q1 * e1 - q2 * e2 - q3 * e3,
            q0 * e1 + q1 * c + q2 * e3 - q3 * e2,
            q0 * e2 + q2 * c + q3 * e1 - q1 * e3,
            q0 * e3 + q3 * c + q1 * e2 - q2 * e1)


@inline_kernel
def rotation_vector_rate(t0, t1, t2, p, q, r):  # type: ignore[no-untyped-def]
    """dt/dt of q0 (x) exp(t) turning at the body rates (p, q, r): dexp^-1_t (w) =
    w + t x w / 2 + c(|t|) t x (t x w), c = (1 - (|t|/2) cot(|t|/2)) / |t|^2."""
    n2 = t0 * t0 + t1 * t1 + t2 * t2
    if n2 < _SERIES_RAD * _SERIES_RAD:
        c = 1.0 / 12.0 + n2 / 720.0 + n2 * n2 / 30240.0
    else:
        n = math.sqrt(n2)
        c = (1.0 - 0.5 * n / math.tan(0.5 * n)) / n2
    a0, a1, a2 = t1 * r - t2 * q, t2 * p - t0 * r, t0 * q - t1 * p  # t x w
    b0, b1, b2 = t1 * a2 - t2 * a1, t2 * a0 - t0 * a2, t0 * a1 - t1 * a0  # t x (t x w)
    return p + 0.5 * a0 + c * b0, q + 0.5 * a1 + c * b1, r + 0.5 * a2 + c * b2


@inline_kernel
def _near(a, ref):  # type: ignore[no-untyped-def]
    """The angle a + 2 pi k nearest ``ref`` (rad)."""
    return ref + (a - ref) - _TWO_PI * math.floor((a - ref + math.pi) / _TWO_PI)


@inline_kernel
def _branch_nearest(phi, theta, psi, phi0, theta0, psi0):  # type: ignore[no-untyped-def]
    """Of the two Euler triples of one attitude, (phi, theta, psi) and (phi + pi,
    pi - theta, psi + pi), each angle taken modulo 2 pi, the one nearest the previous
    (phi0, theta0, psi0), and -1 if it is the second (else 1): the state's angles stay
    continuous through 90 deg of pitch and round the loop, as the Euler integration had
    them."""
    a0, a1, a2 = _near(phi, phi0), _near(theta, theta0), _near(psi, psi0)
    da = (a0 - phi0) ** 2 + (a1 - theta0) ** 2 + (a2 - psi0) ** 2
    if da < 0.25 * math.pi * math.pi:  # the other's roll is more than pi / 2 away
        return a0, a1, a2, 1.0
    b0 = _near(phi + math.pi, phi0)
    b1 = _near(math.pi - theta, theta0)
    b2 = _near(psi + math.pi, psi0)
    db = (b0 - phi0) ** 2 + (b1 - theta0) ** 2 + (b2 - psi0) ** 2
    if db < da:
        return b0, b1, b2, -1.0
    return a0, a1, a2, 1.0


@inline_kernel
def euler_from_quat(q0, q1, q2, q3, phi0, theta0, psi0):  # type: ignore[no-untyped-def]
    """The Euler ZYX angles (rad) of the unit quaternion q, on the branch nearest the
    previous angles (phi0, theta0, psi0), and the sines and cosines of roll and pitch:
    (phi, theta, psi, sin phi, cos phi, sin theta, cos theta). Pitch by atan2 against the
    horizontal part of the body's z axis (asin would lose half the digits near 90 deg); at
    90 deg itself (|cos(theta)| < _GIMBAL_COS) roll stays as it was and yaw takes the rest."""
    r31 = 2.0 * (q1 * q3 - q0 * q2)
    r32 = 2.0 * (q2 * q3 + q0 * q1)
    r33 = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    cth = math.sqrt(r32 * r32 + r33 * r33)
    theta = math.atan2(-r31, cth)
    if cth > _GIMBAL_COS:
        phi = math.atan2(r32, r33)
        psi = math.atan2(2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
        phi, theta, psi, sign = _branch_nearest(phi, theta, psi, phi0, theta0, psi0)
        # the second branch turns roll by pi and mirrors pitch about 90 deg
        return (phi, theta, psi, sign * r32 / cth, sign * r33 / cth, -r31, sign * cth)
    # R12, R22 are sin, cos of phi - psi at +90 deg and -sin, cos of phi + psi at -90
    r12 = 2.0 * (q1 * q2 - q0 * q3)
    r22 = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    psi = phi0 - math.atan2(r12, r22) if theta > 0.0 else math.atan2(-r12, r22) - phi0
    phi, theta, psi, _ = _branch_nearest(phi0, theta, psi, phi0, theta0, psi0)
    return (phi, theta, psi, math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta))
