"""The paper's nonlinear quadrotor (eqs 10-16 as docs/architecture.md section 4 corrects them), RK4
and ground.

Kernels are numba-compiled functions on plain float64 arrays, written once: the plant process
steps one vehicle with them, the tuner's batched rollout calls the same functions per candidate.

Frames and units: world ENU, Euler ZYX (phi, theta, psi), SI units, radians. State layout is
``common.state_layout.X_*``: 12 rigid-body states then the 4 actual rotor speeds (rad/s).

The model's own approximation (typo 6 of docs/architecture.md section 4): eqs (10)-(12) give the
Euler-angle second derivatives from body-frame torque balances, i.e. they treat d/dt of the Euler
rates as the body angular acceleration. We keep it in the paper's loop, because the controller is
derived from that model; it is fair near level only (at 90 deg of roll a pitch torque turns the
vehicle about the world's vertical, which the approximation books as pitch). ``P_RIGID_BODY``
reads the same torque balances as Euler's equations for the body rates (p, q, r) and turns
their derivatives into Euler accelerations exactly, d(eta')/dt = W^-1 (dw/dt - W' eta') with
w = W eta' (eq 6) (:func:`derivatives`, the accelerometer's). Integrated on the Euler state
that would be singular at 90 deg of pitch, so the rigid body's RK4 step (:func:`_rigid_step`)
integrates its attitude on (q, w) instead, regular everywhere (sim_plant.quaternion), the
translation with R(q), and writes the Euler angles and W^-1 w back: the X_* state stays
every reader's face (the wire, the FC, the sensors, the logs, the tuner's rollouts).

(q, w) is carried between steps in the scratch array's last row (W_CARRY) with the Euler face
it wrote, and used while the state still shows that face; a state written from outside (a
reset, the ground, a crash, a test) is what the next step starts from. Converting the face
back every step would be exact away from 90 deg but not at it: there roll and yaw, and the
Euler rates, are undefined or held (_COS_PITCH_MIN), and the body would pick up what the
face lost. The row is one the scratch already had (the rollouts allocate the same six rows),
so no caller and no layout changes. The stage is one compiled function called four times,
not inlined: inlining it made the rigid step 18 % faster and the plant's cold compile 8 s
(CPU) longer, against a 60 s budget for READY.
"""

from __future__ import annotations

import math

import numpy as np

from common.airframe import (
    LAYOUT_PLUS,
    P_B,
    P_D,
    P_FRICTION_LITERAL,
    P_G,
    P_IX,
    P_IY,
    P_IZ,
    P_JR,
    P_KFAX,
    P_KFAY,
    P_KFAZ,
    P_KFTX,
    P_KFTY,
    P_KFTZ,
    P_L,
    P_LAYOUT,
    P_M,
    P_OMEGA_MAX,
    P_RIGID_BODY,
    P_ROT_EX,
    P_ROT_EY,
    P_ROT_EZ,
    P_TAU_MOTOR,
)
from common.jit import inline_kernel, noalloc_kernel
from common.state_layout import (
    N_RIGID,
    N_STATE,
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_OMEGA0,
    X_PHI,
    X_PSI,
    X_THETA,
    X_X,
    X_Y,
    X_Z,
)
from sim_plant.params import D_AMP0, D_FREQ, D_KIND, D_T0, D_WIND, DIST_CONST, DIST_SINE
from sim_plant.quaternion import (
    euler_from_quat,
    quat_from_euler,
    quat_mul_exp,
    rotation_vector_rate,
)

# Rows of the RK4 scratch array (:func:`new_work`): the four stage derivatives and the stage
# state, then the rigid body's carried attitude (the rollouts allocate the same six rows).
W_K1, W_K2, W_K3, W_K4, W_STAGE, W_CARRY = 0, 1, 2, 3, 4, 5
N_WORK = 6
# Entries of the row W_CARRY: the rigid body's attitude quaternion (w, x, y, z; body FLU to
# world ENU) and body rates (p, q, r; rad/s), the six Euler entries of the state its last
# step wrote from them (X_EULER then X_EULER_RATE), and 1 once a step has written the row.
C_Q, C_W, C_FACE, C_VALID = 0, 4, 7, 13


@inline_kernel
def clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


@inline_kernel
def disturbance_scale(t_s, dist):  # type: ignore[no-untyped-def]
    """The factor every amplitude of ``dist`` is multiplied by at time ``t_s``: sin(w (t + t0))
    for the paper's sine, 1 for a constant disturbance, 0 when off. A scalar, so the RK4
    stages need no scratch array for it."""
    kind = dist[D_KIND]
    if kind == DIST_SINE:
        return math.sin(dist[D_FREQ] * (t_s + dist[D_T0]))
    if kind == DIST_CONST:
        return 1.0
    return 0.0


@inline_kernel
def disturbance(t_s, dist, out):  # type: ignore[no-untyped-def]
    """Write d1..d6 at time ``t_s`` into ``out[0:6]`` (rad/s^2 for angles, m/s^2 for x, y, z)."""
    s = disturbance_scale(t_s, dist)
    for i in range(6):
        out[i] = dist[D_AMP0 + i] * s


@inline_kernel
def _rotor_inputs(x, omega_cmd, p, dx):  # type: ignore[no-untyped-def]
    """Rotor speeds in effect and what they give: (u1, u2, u3, u4, omega_r) by eq (16).

    omega_cmd: the four commanded rotor speeds (rad/s), clipped here to [0, omega_max]; with a
    motor lag (tau > 0) the actual speeds are the states x[X_OMEGA] and follow the command
    (their derivatives go into dx[X_OMEGA]), otherwise the clipped command is applied directly.
    """
    b, dk, wmax, tau = p[P_B], p[P_D], p[P_OMEGA_MAX], p[P_TAU_MOTOR]
    w1 = clip(omega_cmd[0], 0.0, wmax)
    w2 = clip(omega_cmd[1], 0.0, wmax)
    w3 = clip(omega_cmd[2], 0.0, wmax)
    w4 = clip(omega_cmd[3], 0.0, wmax)
    if tau > 0.0:
        dx[X_OMEGA0] = (w1 - x[X_OMEGA0]) / tau
        dx[X_OMEGA0 + 1] = (w2 - x[X_OMEGA0 + 1]) / tau
        dx[X_OMEGA0 + 2] = (w3 - x[X_OMEGA0 + 2]) / tau
        dx[X_OMEGA0 + 3] = (w4 - x[X_OMEGA0 + 3]) / tau
        w1 = clip(x[X_OMEGA0], 0.0, wmax)
        w2 = clip(x[X_OMEGA0 + 1], 0.0, wmax)
        w3 = clip(x[X_OMEGA0 + 2], 0.0, wmax)
        w4 = clip(x[X_OMEGA0 + 3], 0.0, wmax)
    else:
        dx[X_OMEGA0] = 0.0
        dx[X_OMEGA0 + 1] = 0.0
        dx[X_OMEGA0 + 2] = 0.0
        dx[X_OMEGA0 + 3] = 0.0
    if p[P_LAYOUT] == LAYOUT_PLUS:
        return plus_inputs(w1, w2, w3, w4, b, dk)
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    return _general_inputs(w1, w2, w3, w4, s1, s2, s3, s4, b, dk, p)


@inline_kernel
def plus_inputs(w1, w2, w3, w4, b, dk):  # type: ignore[no-untyped-def]
    """(u1, u2, u3, u4, omega_r) of the paper's plus layout from the rotor speeds in effect
    (rad/s): eq (16)."""
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    return (b * (s1 + s2 + s3 + s4), b * (s4 - s2), b * (s3 - s1),
            dk * (s1 - s2 + s3 - s4), w1 - w2 + w3 - w4)


@inline_kernel
def _general_inputs(w1, w2, w3, w4, s1, s2, s3, s4, b, dk, p):  # type: ignore[no-untyped-def]
    """(u1, u2, u3, u4, omega_r) of any rotor geometry, by the airframe's effectiveness rows
    (common.airframe): eq 16 generalised; omega_r sums the speeds signed by each rotor's
    spin, as eq 16's w1 - w2 + w3 - w4."""
    u2 = b * (p[P_ROT_EX] * s1 + p[P_ROT_EX + 1] * s2 + p[P_ROT_EX + 2] * s3
              + p[P_ROT_EX + 3] * s4)
    u3 = b * (p[P_ROT_EY] * s1 + p[P_ROT_EY + 1] * s2 + p[P_ROT_EY + 2] * s3
              + p[P_ROT_EY + 3] * s4)
    u4 = dk * (p[P_ROT_EZ] * s1 + p[P_ROT_EZ + 1] * s2 + p[P_ROT_EZ + 2] * s3
               + p[P_ROT_EZ + 3] * s4)
    omega_r = (math.copysign(w1, p[P_ROT_EZ]) + math.copysign(w2, p[P_ROT_EZ + 1])
               + math.copysign(w3, p[P_ROT_EZ + 2]) + math.copysign(w4, p[P_ROT_EZ + 3]))
    return b * (s1 + s2 + s3 + s4), u2, u3, u4, omega_r


# Below this |cos(theta)| the Euler rates' map is held at its value (pitch 89.99 deg).
_COS_PITCH_MIN = 1e-4


@inline_kernel
def _euler_accelerations(dphi, dtheta, dpsi, sphi, cphi, sth, cth, dx):  # type: ignore[no-untyped-def]
    """Turn the body angular accelerations in ``dx[X_DPHI:X_DPSI + 1]`` into the Euler
    angles' second derivatives: w = W(phi, theta) eta' (eq 6) differentiated,
    dw/dt = W eta'' + W' eta', solved for eta''."""
    a = dx[X_DPHI] + dpsi * dtheta * cth
    bq = dx[X_DTHETA] + dtheta * dphi * sphi - dpsi * (dphi * cphi * cth - dtheta * sphi * sth)
    br = dx[X_DPSI] + dtheta * dphi * cphi + dpsi * (dphi * sphi * cth + dtheta * cphi * sth)
    c = cth if abs(cth) > _COS_PITCH_MIN else math.copysign(_COS_PITCH_MIN, cth)
    ddpsi = (bq * sphi + br * cphi) / c
    dx[X_DTHETA] = bq * cphi - br * sphi
    dx[X_DPSI] = ddpsi
    dx[X_DPHI] = a + ddpsi * sth


@inline_kernel
def _rigid_body_rates(x, sphi, cphi, sth, cth, p, dx):  # type: ignore[no-untyped-def]
    """With P_RIGID_BODY: the angular part of ``dx`` from :func:`_rigid_body`, read as the
    body rates' derivatives, turned into the Euler accelerations (the module says why)."""
    if p[P_RIGID_BODY] > 0.5:
        _euler_accelerations(x[X_DPHI], x[X_DTHETA], x[X_DPSI], sphi, cphi, sth, cth, dx)


@inline_kernel
def _body_accelerations(pr, qr, rr, u2, u3, u4, omega_r, amp, at, scale, p, dx):  # type: ignore[no-untyped-def]
    """dx[X_EULER_RATE] by eqs (10)-(12) for the body rates (p, q, r): p|p| friction (or the
    literal p^2 behind a flag) and the gyroscopic term; d1..d3 = amp[at:at + 3] * scale
    (rad/s^2)."""
    ix, iy, iz = p[P_IX], p[P_IY], p[P_IZ]
    l, jr = p[P_L], p[P_JR]
    if p[P_FRICTION_LITERAL] > 0.5:
        fp, fq, fr = pr * pr, qr * qr, rr * rr
    else:
        fp, fq, fr = pr * abs(pr), qr * abs(qr), rr * abs(rr)
    d1, d2, d3 = amp[at] * scale, amp[at + 1] * scale, amp[at + 2] * scale
    dx[X_DPHI] = (qr * rr * (iy - iz) - qr * jr * omega_r - p[P_KFAX] * fp + l * u2) / ix + d1
    dx[X_DTHETA] = (rr * pr * (iz - ix) + pr * jr * omega_r - p[P_KFAY] * fq + l * u3) / iy + d2
    dx[X_DPSI] = (pr * qr * (ix - iy) - p[P_KFAZ] * fr + u4) / iz + d3


@inline_kernel
def _translation(x, r13, r23, r33, u1, amp, at, scale, we, wn, wu, p, dx):  # type: ignore[no-untyped-def]
    """dx of position and velocity, eqs (13)-(15): the thrust u1 along the body's up axis
    (r13, r23, r33), the third column of R, rotated once (typos 1-3), and the drag on the
    velocity relative to the air (we, wn, wu; m/s, ENU), -K_ft (v - w); d4..d6 =
    amp[at + 3:at + 6] * scale (m/s^2)."""
    m = p[P_M]
    d4, d5, d6 = amp[at + 3] * scale, amp[at + 4] * scale, amp[at + 5] * scale
    dx[X_X] = x[X_DX]
    dx[X_Y] = x[X_DY]
    dx[X_Z] = x[X_DZ]
    dx[X_DX] = (r13 * u1 - p[P_KFTX] * (x[X_DX] - we)) / m + d4
    dx[X_DY] = (r23 * u1 - p[P_KFTY] * (x[X_DY] - wn)) / m + d5
    dx[X_DZ] = -p[P_G] + (r33 * u1 - p[P_KFTZ] * (x[X_DZ] - wu)) / m + d6


@inline_kernel
def _rigid_body(x, u1, u2, u3, u4, omega_r, sphi, cphi, sth, cth, spsi, cpsi, amp, at, scale,  # type: ignore[no-untyped-def]
                we, wn, wu, p, dx):
    """dx[X_RIGID] from the state, the rotor inputs, the sines and cosines of the angles, the
    disturbance (d_i = amp[at + i] * scale) and the wind (we, wn, wu; m/s, ENU): eqs
    (10)-(15) with p|p| friction (or the literal p^2 behind a flag), gyroscopic term, the
    thrust rotated once (typos 1-3, 5) and the drag on the velocity relative to the air,
    -K_ft (v - w) (zero wind gives the paper's -K_ft v exactly).

    sim_plant.lanes has these equations again, written for vector loops
    (``rigid_accelerations``); this copy stays as it was, since the same operations
    arranged otherwise let the compiler fuse other multiplies with adds, and the plant's
    flights would move in the last bit. tests/unit/test_lanes.py holds the two together."""
    ix, iy, iz = p[P_IX], p[P_IY], p[P_IZ]
    l, m, jr = p[P_L], p[P_M], p[P_JR]
    dphi, dtheta, dpsi = x[X_DPHI], x[X_DTHETA], x[X_DPSI]
    # Body rates from Euler rates (eq 6 with the missing c(theta) restored).
    pr = dphi - dpsi * sth
    qr = dtheta * cphi + dpsi * sphi * cth
    rr = -dtheta * sphi + dpsi * cphi * cth
    if p[P_FRICTION_LITERAL] > 0.5:
        fp, fq, fr = pr * pr, qr * qr, rr * rr
    else:
        fp, fq, fr = pr * abs(pr), qr * abs(qr), rr * abs(rr)

    d1, d2, d3 = amp[at] * scale, amp[at + 1] * scale, amp[at + 2] * scale
    d4, d5, d6 = amp[at + 3] * scale, amp[at + 4] * scale, amp[at + 5] * scale

    dx[X_PHI] = dphi
    dx[X_THETA] = dtheta
    dx[X_PSI] = dpsi
    dx[X_X] = x[X_DX]
    dx[X_Y] = x[X_DY]
    dx[X_Z] = x[X_DZ]
    # eqs (10)-(12)
    dx[X_DPHI] = (qr * rr * (iy - iz) - qr * jr * omega_r - p[P_KFAX] * fp + l * u2) / ix + d1
    dx[X_DTHETA] = (rr * pr * (iz - ix) + pr * jr * omega_r - p[P_KFAY] * fq + l * u3) / iy + d2
    dx[X_DPSI] = (pr * qr * (ix - iy) - p[P_KFAZ] * fr + u4) / iz + d3
    # eqs (13)-(15)
    dx[X_DX] = ((cpsi * sth * cphi + spsi * sphi) * u1 - p[P_KFTX] * (x[X_DX] - we)) / m + d4
    dx[X_DY] = ((spsi * sth * cphi - cpsi * sphi) * u1 - p[P_KFTY] * (x[X_DY] - wn)) / m + d5
    dx[X_DZ] = -p[P_G] + (cth * cphi * u1 - p[P_KFTZ] * (x[X_DZ] - wu)) / m + d6


@inline_kernel
def derivatives_in_wind(x, omega_cmd, d6, we, wn, wu, p, dx):  # type: ignore[no-untyped-def]
    """Time derivative of the state ``x`` (16) into ``dx`` (16), for rotor commands
    ``omega_cmd`` (4, rad/s), disturbances d1..d6 ``d6`` and the wind (we, wn, wu; m/s,
    ENU): eqs (10)-(16)."""
    u1, u2, u3, u4, omega_r = _rotor_inputs(x, omega_cmd, p, dx)
    sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    _rigid_body(x, u1, u2, u3, u4, omega_r, sphi, cphi, sth, cth, math.sin(x[X_PSI]),
                math.cos(x[X_PSI]), d6, 0, 1.0, we, wn, wu, p, dx)
    _rigid_body_rates(x, sphi, cphi, sth, cth, p, dx)


@inline_kernel
def derivatives(x, omega_cmd, d6, p, dx):  # type: ignore[no-untyped-def]
    """:func:`derivatives_in_wind` in still air."""
    derivatives_in_wind(x, omega_cmd, d6, 0.0, 0.0, 0.0, p, dx)


# Below this increment (rad) sin/cos of a stage's angle come from the step's start by the
# addition formulas with short series (truncation < 1e-16 relative); above it, from libm.
SMALL_ANGLE_RAD = 0.05


@inline_kernel
def _sin_cos_shifted(s0, c0, a, delta):  # type: ignore[no-untyped-def]
    """(sin(a), cos(a)) for a = a0 + delta, given s0 = sin(a0) and c0 = cos(a0).

    The RK4 stages move each angle by a fraction of a milliradian, so this replaces 18 of
    the step's 24 calls to sin/cos (the kernel's main cost) by a few multiplications."""
    if abs(delta) > SMALL_ANGLE_RAD:
        return math.sin(a), math.cos(a)
    d2 = delta * delta
    sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
    cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0))
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@inline_kernel
def _stage(x, xs, delta0, delta1, delta2, trig, lag, omega_cmd, rotor, dist, dscale, p,  # type: ignore[no-untyped-def]
           dx):
    """Derivatives at the RK4 stage state ``xs`` whose angles are x[X_EULER] + delta."""
    sphi, cphi = _sin_cos_shifted(trig[0], trig[1], xs[X_PHI], delta0)
    sth, cth = _sin_cos_shifted(trig[2], trig[3], xs[X_THETA], delta1)
    spsi, cpsi = _sin_cos_shifted(trig[4], trig[5], xs[X_PSI], delta2)
    if lag:
        u1, u2, u3, u4, omega_r = _rotor_inputs(xs, omega_cmd, p, dx)
    else:
        u1, u2, u3, u4, omega_r = rotor
        for i in range(X_OMEGA0, N_STATE):
            dx[i] = 0.0
    _rigid_body(xs, u1, u2, u3, u4, omega_r, sphi, cphi, sth, cth, spsi, cpsi, dist, D_AMP0,
                dscale, dist[D_WIND], dist[D_WIND + 1], dist[D_WIND + 2], p, dx)


@inline_kernel
def _face_is(x, carry):  # type: ignore[no-untyped-def]
    """True while the Euler entries of ``x`` are those the rigid body's last step wrote."""
    if carry[C_VALID] < 0.5:
        return False
    for i in range(3):
        if x[X_PHI + i] != carry[C_FACE + i] or x[X_DPHI + i] != carry[C_FACE + 3 + i]:
            return False
    return True


@inline_kernel
def _euler_body_rates(x):  # type: ignore[no-untyped-def]
    """(p, q, r) from the Euler rates of ``x`` (eq 6 with c(theta) restored; no division)."""
    sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    dphi, dtheta, dpsi = x[X_DPHI], x[X_DTHETA], x[X_DPSI]
    return (dphi - dpsi * sth, dtheta * cphi + dpsi * sphi * cth,
            -dtheta * sphi + dpsi * cphi * cth)


@inline_kernel
def body_rates(x, work):  # type: ignore[no-untyped-def]
    """(p, q, r) (rad/s, FLU body) of the state ``x``: the rigid body's own, carried in
    ``work``, while ``x`` is the state its last step wrote (exact at 90 deg of pitch, where the
    Euler rates are not); otherwise from the Euler rates."""
    carry = work[W_CARRY]
    if _face_is(x, carry):
        return carry[C_W], carry[C_W + 1], carry[C_W + 2]
    return _euler_body_rates(x)


@inline_kernel
def _load_attitude(x, carry):  # type: ignore[no-untyped-def]
    """(q, w) at the start of a rigid-body step: the carried pair while ``x`` is what the last
    step wrote, else from the Euler state (any outside write: a reset, the ground, a test)."""
    if _face_is(x, carry):
        return (carry[C_Q], carry[C_Q + 1], carry[C_Q + 2], carry[C_Q + 3], carry[C_W],
                carry[C_W + 1], carry[C_W + 2])
    q0, q1, q2, q3 = quat_from_euler(x[X_PHI], x[X_THETA], x[X_PSI])
    pr, qr, rr = _euler_body_rates(x)
    return q0, q1, q2, q3, pr, qr, rr


@inline_kernel
def _write_face(x, q0, q1, q2, q3, pr, qr, rr, phi0, theta0, psi0, carry):  # type: ignore[no-untyped-def]
    """Write the Euler angles of q (the branch nearest phi0, theta0, psi0) and the Euler
    rates W^-1 w into ``x``, and (q, w) with that face into ``carry``. Within _COS_PITCH_MIN
    of 90 deg the yaw rate is held as the Euler accelerations hold it (only the face: the
    next step starts from the carried w)."""
    phi, theta, psi, sphi, cphi, sth, cth = euler_from_quat(q0, q1, q2, q3, phi0, theta0, psi0)
    c = cth if abs(cth) > _COS_PITCH_MIN else math.copysign(_COS_PITCH_MIN, cth)
    dpsi = (qr * sphi + rr * cphi) / c
    x[X_PHI], x[X_THETA], x[X_PSI] = phi, theta, psi
    x[X_DPHI], x[X_DTHETA], x[X_DPSI] = pr + dpsi * sth, qr * cphi - rr * sphi, dpsi
    carry[C_Q], carry[C_Q + 1], carry[C_Q + 2], carry[C_Q + 3] = q0, q1, q2, q3
    carry[C_W], carry[C_W + 1], carry[C_W + 2] = pr, qr, rr
    for i in range(3):
        carry[C_FACE + i] = x[X_PHI + i]
        carry[C_FACE + 3 + i] = x[X_DPHI + i]
    carry[C_VALID] = 1.0


@noalloc_kernel
def _rigid_stage(xs, q0, q1, q2, q3, lag, omega_cmd, rotor, dist, dscale, p, dx):  # type: ignore[no-untyped-def]
    """Derivatives at a stage of :func:`_rigid_step`, whose state ``xs`` holds the rotation
    vector t from the step's start attitude q in the X_EULER slots and the body rates in
    X_EULER_RATE: dt/dt, eqs (10)-(12) as Euler's equations, eqs (13)-(15) with R(q exp t)."""
    if lag:
        u1, u2, u3, u4, omega_r = _rotor_inputs(xs, omega_cmd, p, dx)
    else:
        u1, u2, u3, u4, omega_r = rotor
        for i in range(X_OMEGA0, N_STATE):
            dx[i] = 0.0
    t0, t1, t2 = xs[X_PHI], xs[X_THETA], xs[X_PSI]
    pr, qr, rr = xs[X_DPHI], xs[X_DTHETA], xs[X_DPSI]
    dx[X_PHI], dx[X_THETA], dx[X_PSI] = rotation_vector_rate(t0, t1, t2, pr, qr, rr)
    _body_accelerations(pr, qr, rr, u2, u3, u4, omega_r, dist, D_AMP0, dscale, p, dx)
    a0, a1, a2, a3 = quat_mul_exp(q0, q1, q2, q3, t0, t1, t2)
    _translation(xs, 2.0 * (a1 * a3 + a0 * a2), 2.0 * (a2 * a3 - a0 * a1),
                 1.0 - 2.0 * (a1 * a1 + a2 * a2), u1, dist, D_AMP0, dscale, dist[D_WIND],
                 dist[D_WIND + 1], dist[D_WIND + 2], p, dx)


@noalloc_kernel
def _rigid_step(x, omega_cmd, t_s, dt_s, p, dist, work):  # type: ignore[no-untyped-def]
    """The RK4 step of the rigid body on (q, w) (the module says why): over the step the
    X_EULER slots of ``x`` and of the stages hold the rotation vector from the start
    attitude, X_EULER_RATE the body rates; at its end the Euler face is written back."""
    k1, k2, k3, k4, xs = work[W_K1], work[W_K2], work[W_K3], work[W_K4], work[W_STAGE]
    carry = work[W_CARRY]
    h = dt_s
    lag = p[P_TAU_MOTOR] > 0.0
    q0, q1, q2, q3, pr, qr, rr = _load_attitude(x, carry)
    phi0, theta0, psi0 = x[X_PHI], x[X_THETA], x[X_PSI]
    x[X_PHI], x[X_THETA], x[X_PSI] = 0.0, 0.0, 0.0
    x[X_DPHI], x[X_DTHETA], x[X_DPSI] = pr, qr, rr
    rotor = _rotor_inputs(x, omega_cmd, p, k1)
    d_mid = disturbance_scale(t_s + 0.5 * h, dist)
    _rigid_stage(x, q0, q1, q2, q3, lag, omega_cmd, rotor, dist, disturbance_scale(t_s, dist),
                 p, k1)
    for i in range(N_STATE):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _rigid_stage(xs, q0, q1, q2, q3, lag, omega_cmd, rotor, dist, d_mid, p, k2)
    for i in range(N_STATE):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _rigid_stage(xs, q0, q1, q2, q3, lag, omega_cmd, rotor, dist, d_mid, p, k3)
    for i in range(N_STATE):
        xs[i] = x[i] + h * k3[i]
    _rigid_stage(xs, q0, q1, q2, q3, lag, omega_cmd, rotor, dist,
                 disturbance_scale(t_s + h, dist), p, k4)
    for i in range(N_STATE):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    a0, a1, a2, a3 = quat_mul_exp(q0, q1, q2, q3, x[X_PHI], x[X_THETA], x[X_PSI])
    n = 1.0 / math.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
    _write_face(x, a0 * n, a1 * n, a2 * n, a3 * n, x[X_DPHI], x[X_DTHETA], x[X_DPSI], phi0,
                theta0, psi0, carry)


@inline_kernel
def ground_contact(x, omega_cmd, p):  # type: ignore[no-untyped-def]
    """Keep the vehicle on or above z = 0: the ground pushes back and, while the thrust cannot
    lift the vehicle, holds it at rest and level (it stands on its legs)."""
    if x[X_Z] > 0.0:
        return
    x[X_Z] = 0.0
    if x[X_DZ] < 0.0:
        x[X_DZ] = 0.0
    wmax = p[P_OMEGA_MAX]
    lag = p[P_TAU_MOTOR] > 0.0
    thrust = 0.0
    for i in range(4):
        w = clip(x[X_OMEGA0 + i] if lag else omega_cmd[i], 0.0, wmax)
        thrust += p[P_B] * w * w
    if thrust * math.cos(x[X_PHI]) * math.cos(x[X_THETA]) <= p[P_M] * p[P_G]:
        x[X_PHI] = 0.0
        x[X_THETA] = 0.0
        for i in range(X_DPHI, N_RIGID):  # the Euler rates and the velocity
            x[i] = 0.0


@noalloc_kernel
def rk4_step(x, omega_cmd, t_s, dt_s, p, dist, work):  # type: ignore[no-untyped-def]
    """Advance ``x`` in place by one fixed RK4 step of ``dt_s`` with the command held (and the
    wind in ``dist[D_WIND:D_WIND + 3]`` held over the step): the paper's model on its Euler
    state, the rigid body (P_RIGID_BODY) on its quaternion (:func:`_rigid_step`).

    ``work`` is scratch of shape (N_WORK, N_STATE) (rows W_*: k1..k4 and the stage state;
    the last row, W_CARRY, the rigid body's attitude from step to step), so a step allocates
    nothing. Rotor speeds are clipped before forces are formed; without motor lag the stored
    rotor speeds are the applied (clipped) ones.
    """
    if p[P_RIGID_BODY] > 0.5:
        _rigid_step(x, omega_cmd, t_s, dt_s, p, dist, work)
    else:
        _euler_step(x, omega_cmd, t_s, dt_s, p, dist, work)
    if p[P_TAU_MOTOR] <= 0.0:
        wmax = p[P_OMEGA_MAX]
        for i in range(4):
            x[X_OMEGA0 + i] = clip(omega_cmd[i], 0.0, wmax)
    ground_contact(x, omega_cmd, p)


@noalloc_kernel
def _euler_step(x, omega_cmd, t_s, dt_s, p, dist, work):  # type: ignore[no-untyped-def]
    """The RK4 step of the paper's model (eqs 10-12 as Euler accelerations, typo 6)."""
    k1 = work[W_K1]
    k2 = work[W_K2]
    k3 = work[W_K3]
    k4 = work[W_K4]
    xs = work[W_STAGE]
    n = N_STATE
    h = dt_s
    lag = p[P_TAU_MOTOR] > 0.0
    # Without motor lag the rotor inputs are the same at every stage: formed once.
    rotor = _rotor_inputs(x, omega_cmd, p, k1)
    s0, c0 = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    s1, c1 = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    s2, c2 = math.sin(x[X_PSI]), math.cos(x[X_PSI])
    trig = (s0, c0, s1, c1, s2, c2)
    d_start = disturbance_scale(t_s, dist)
    d_mid = disturbance_scale(t_s + 0.5 * h, dist)
    d_end = disturbance_scale(t_s + h, dist)
    _rigid_body(x, rotor[0], rotor[1], rotor[2], rotor[3], rotor[4], s0, c0, s1, c1, s2, c2,
                dist, D_AMP0, d_start, dist[D_WIND], dist[D_WIND + 1], dist[D_WIND + 2], p, k1)
    for i in range(n):
        xs[i] = x[i] + 0.5 * h * k1[i]
    _stage(x, xs, 0.5 * h * k1[X_PHI], 0.5 * h * k1[X_THETA], 0.5 * h * k1[X_PSI], trig, lag,
           omega_cmd, rotor, dist, d_mid, p, k2)
    for i in range(n):
        xs[i] = x[i] + 0.5 * h * k2[i]
    _stage(x, xs, 0.5 * h * k2[X_PHI], 0.5 * h * k2[X_THETA], 0.5 * h * k2[X_PSI], trig, lag,
           omega_cmd, rotor, dist, d_mid, p, k3)
    for i in range(n):
        xs[i] = x[i] + h * k3[i]
    _stage(x, xs, h * k3[X_PHI], h * k3[X_THETA], h * k3[X_PSI], trig, lag, omega_cmd, rotor,
           dist, d_end, p, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def new_work() -> np.ndarray:
    """Scratch space for :func:`rk4_step`."""
    return np.zeros((N_WORK, N_STATE), dtype=np.float64)


@noalloc_kernel
def rk4_advance(x, omega_cmd, t0_s, n, dt_s, p, dist, work):  # type: ignore[no-untyped-def]
    """``n`` RK4 steps of ``dt_s`` from time ``t0_s`` with the command held (one call from
    Python per control period instead of one per step); False if the state is no longer
    finite."""
    for j in range(n):
        rk4_step(x, omega_cmd, t0_s + j * dt_s, dt_s, p, dist, work)
    for i in range(N_STATE):
        if not math.isfinite(x[i]):
            return False
    return True
