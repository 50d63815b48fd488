"""The paper's model stepped for several vehicles side by side: the tuner's batched rollouts.

One vehicle's RK4 step (sim_plant.dynamics) is a chain of dependent operations, each
waiting on the one before, so a core runs it at a fraction of its width. Here the step is
taken for LANES vehicles at once, each operation a loop over the lanes that the compiler
turns into vector instructions.

The arithmetic is the one vehicle's, written for vector loops: its ``plus_inputs`` and
``ground_contact`` as they are; its eqs (10)-(15) (:func:`rigid_accelerations`) and its sine
series with the divisions as products with reciprocals, which a vector loop does several
times faster; sin and cos at the step's start by Cephes' polynomials (:func:`sin_cos_cephes`),
libm only for an angle they do not cover. A lane's numbers are therefore the one vehicle's
to rounding, not to the bit, and the tuner flies every candidate of the paper's loop through
the lanes, alone or in a batch; they depend on the lane's own inputs only, never on its
neighbours'.

Only the paper's loop fits the lanes: the Euler state (not P_RIGID_BODY), no motor lag, the
plus layout (:func:`lane_fits`); other airframes take the one-vehicle step.

The lanes live in one flat float64 array, the block (:func:`new_block`): row r, lane j at
``r * LANES + j``, the rows B_* below. One array with rows at constant offsets lets the
compiler see that no row overlaps another, which it must know to vectorize the loops.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common.airframe import (
    LAYOUT_PLUS,
    N_PARAMS,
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
    P_TAU_MOTOR,
)
from common.jit import inline_kernel, noalloc_kernel
from common.state_layout import N_RIGID, N_STATE, X_DPHI, X_OMEGA0, X_PHI, X_Z
from sim_plant.dynamics import (
    SMALL_ANGLE_RAD,
    clip,
    ground_contact,
    plus_inputs,
)
from sim_plant.params import D_AMP0, D_FREQ, D_KIND, D_T0, D_WIND, DIST_CONST, DIST_SINE, N_DIST

FloatArray = npt.NDArray[np.float64]

LANES = 16
"""Vehicles per block: two AVX-512 registers of float64 per operation (four of AVX2), so that
two independent chains keep the core busy while each waits on the one before; 8 and 32 ran
slower here (bench/RESULTS.md, session 22). The kernels that import it keep the value they
were compiled with in numba's cache: after a change, ``make warm`` (which clears it)."""

# Rows of the block: the state (X_* order); the rotor commands (rad/s); the airframe (P_*)
# and the disturbance (D_*) of each lane; the four stage derivatives and the stage state
# (rigid-body rows only: without lag the rotor speeds are the command); the rotor inputs
# (u1..u4, omega_r); sin and cos of phi, theta, psi at the step's start and at the stage;
# the disturbance's factor at the step's start, middle and end; 1/Ix, 1/Iy, 1/Iz, 1/m; the
# lane's time at the step's start (s: each lane flies its own clock); the stage's derivatives
# and disturbance factor, which the stage's functions read and write at fixed rows, so that
# each is compiled once and called at every stage.
B_X = 0
B_OMEGA_CMD = B_X + N_STATE
B_P = B_OMEGA_CMD + 4
B_DIST = B_P + N_PARAMS
B_K1 = B_DIST + N_DIST
B_K2 = B_K1 + N_RIGID
B_K3 = B_K2 + N_RIGID
B_K4 = B_K3 + N_RIGID
B_STAGE = B_K4 + N_RIGID
B_ROTOR = B_STAGE + N_RIGID
B_TRIG0 = B_ROTOR + 5
B_TRIG = B_TRIG0 + 6
B_DSCALE = B_TRIG + 6
B_INV = B_DSCALE + 3
B_T = B_INV + 4
B_K_NOW = B_T + 1
B_SCALE_NOW = B_K_NOW + N_RIGID
N_BLOCK_ROWS = B_SCALE_NOW + 1


def new_block() -> FloatArray:
    """An empty block of LANES vehicles."""
    return np.zeros(N_BLOCK_ROWS * LANES)


def lane_fits(p: FloatArray) -> bool:
    """True if the airframe ``p`` (N_PARAMS) flies the loop the lanes take: the Euler
    state, no motor lag, the plus layout."""
    return bool(p[P_RIGID_BODY] <= 0.5 and p[P_TAU_MOTOR] <= 0.0 and p[P_LAYOUT] == LAYOUT_PLUS)


@inline_kernel
def column_of(b, row, lane):  # type: ignore[no-untyped-def]
    """Lane ``lane``'s entries of the rows from ``row`` on, a strided view (row + i is
    entry i)."""
    return b[row * LANES + lane::LANES]


@inline_kernel
def _rotor_lanes(b):  # type: ignore[no-untyped-def]
    """The rotor inputs of every lane (eq 16) from the commands clipped to [0, omega_max],
    and the reciprocals the derivatives multiply by (a vector division costs the lanes
    several multiplications' time; four per step instead of 24)."""
    for j in range(LANES):
        wmax = b[(B_P + P_OMEGA_MAX) * LANES + j]
        c = B_OMEGA_CMD * LANES + j
        u = plus_inputs(clip(b[c], 0.0, wmax), clip(b[c + LANES], 0.0, wmax),
                        clip(b[c + 2 * LANES], 0.0, wmax), clip(b[c + 3 * LANES], 0.0, wmax),
                        b[(B_P + P_B) * LANES + j], b[(B_P + P_D) * LANES + j])
        for i in range(5):
            b[(B_ROTOR + i) * LANES + j] = u[i]
        for i, k in enumerate((P_IX, P_IY, P_IZ, P_M)):
            b[(B_INV + i) * LANES + j] = 1.0 / b[(B_P + k) * LANES + j]


# sin and cos by Cephes (S. L. Moshier, netlib cephes/double/sin.c): reduction by pi/4 in
# three parts, minimax polynomials on [0, pi/4]; a relative error within 2.2e-16 (Cephes'
# own figure) up to |a| = 1.07e9. Written branch-free, so that the lanes' loop vectorises;
# beyond TRIG_REDUCTION_MAX libm takes over.
_SINCOF = (1.58962301576546568060E-10, -2.50507477628578072866E-8, 2.75573136213857245213E-6,
           -1.98412698295895385996E-4, 8.33333333332211858878E-3, -1.66666666666666307295E-1)
_COSCOF = (-1.13585365213876817300E-11, 2.08757008419747316778E-9,
           -2.75573141792967388112E-7, 2.48015872888517045348E-5,
           -1.38888888888730564116E-3, 4.16666666666665929218E-2)
_DP1, _DP2, _DP3 = 7.85398125648498535156E-1, 3.77489470793079817668E-8, 2.69515142907905952645E-15
_FOUR_OVER_PI = 1.27323954473516268615
TRIG_REDUCTION_MAX = 1.0e5
"""|angle| (rad) above which the lanes take sin and cos from libm."""


@inline_kernel
def _poly(zz, c):  # type: ignore[no-untyped-def]
    return ((((c[0] * zz + c[1]) * zz + c[2]) * zz + c[3]) * zz + c[4]) * zz + c[5]


@inline_kernel
def sin_cos_cephes(a):  # type: ignore[no-untyped-def]
    """(sin(a), cos(a)) for |a| <= TRIG_REDUCTION_MAX, without a branch."""
    x = abs(a)
    y = math.floor(x * _FOUR_OVER_PI)
    y = y + (y - 2.0 * math.floor(0.5 * y))  # to the even octant above
    q = y - 8.0 * math.floor(0.125 * y)  # 0, 2, 4 or 6
    z = ((x - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * (zz * _poly(zz, _SINCOF))
    pc = 1.0 - 0.5 * zz + zz * zz * _poly(zz, _COSCOF)
    odd = q == 2.0 or q == 6.0  # the octants where sin is the cosine's polynomial
    s = pc if odd else ps
    c = ps if odd else pc
    s = -s if q >= 4.0 else s
    c = -c if q == 2.0 or q == 4.0 else c
    return (-s if a < 0.0 else s), c


@inline_kernel
def _trig_lanes(b):  # type: ignore[no-untyped-def]
    """sin and cos of each lane's three angles at the step's start (a vector loop; libm for
    an angle beyond TRIG_REDUCTION_MAX, after)."""
    for i in range(3):
        for j in range(LANES):
            s, c = sin_cos_cephes(b[(B_X + X_PHI + i) * LANES + j])
            b[(B_TRIG0 + 2 * i) * LANES + j] = s
            b[(B_TRIG0 + 2 * i + 1) * LANES + j] = c
    for i in range(3):
        for j in range(LANES):
            a = b[(B_X + X_PHI + i) * LANES + j]
            if not abs(a) <= TRIG_REDUCTION_MAX:  # NaN too
                b[(B_TRIG0 + 2 * i) * LANES + j] = math.sin(a)
                b[(B_TRIG0 + 2 * i + 1) * LANES + j] = math.cos(a)


@inline_kernel
def _shifted_trig_lanes(b, f):  # type: ignore[no-untyped-def]
    """sin and cos at the stage's angles x + f k (rows B_STAGE, k the rows B_K_NOW): by the
    series from the step's start (a vector loop), then libm for the rare lane whose angle
    moved more than SMALL_ANGLE_RAD: ``sim_plant.dynamics._sin_cos_shifted`` lane by lane."""
    for i in range(3):
        for j in range(LANES):
            s, c = _series_lane(b[(B_TRIG0 + 2 * i) * LANES + j],
                                b[(B_TRIG0 + 2 * i + 1) * LANES + j],
                                f * b[(B_K_NOW + X_PHI + i) * LANES + j])
            b[(B_TRIG + 2 * i) * LANES + j] = s
            b[(B_TRIG + 2 * i + 1) * LANES + j] = c
    for i in range(3):
        for j in range(LANES):
            if abs(f * b[(B_K_NOW + X_PHI + i) * LANES + j]) > SMALL_ANGLE_RAD:
                a = b[(B_STAGE + X_PHI + i) * LANES + j]
                b[(B_TRIG + 2 * i) * LANES + j] = math.sin(a)
                b[(B_TRIG + 2 * i + 1) * LANES + j] = math.cos(a)


@inline_kernel
def _series_lane(s0, c0, delta):  # type: ignore[no-untyped-def]
    """sim_plant.dynamics._sin_cos_shifted's series with its divisions by constants as products
    with their reciprocals (within an ulp of it in terms below 1e-6)."""
    d2 = delta * delta
    sd = delta * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)))
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@inline_kernel
def _lane_model(b, j):  # type: ignore[no-untyped-def]
    """Lane j's airframe entries as :func:`rigid_accelerations` takes them: (l, Jr, K_fax,
    K_fay, K_faz, K_ftx, K_fty, K_ftz, g, literal friction flag, Ix, Iy, Iz)."""
    at = B_P * LANES + j
    return (b[at + P_L * LANES], b[at + P_JR * LANES], b[at + P_KFAX * LANES],
            b[at + P_KFAY * LANES], b[at + P_KFAZ * LANES], b[at + P_KFTX * LANES],
            b[at + P_KFTY * LANES], b[at + P_KFTZ * LANES], b[at + P_G * LANES],
            b[at + P_FRICTION_LITERAL * LANES], b[at + P_IX * LANES], b[at + P_IY * LANES],
            b[at + P_IZ * LANES])


@inline_kernel
def rigid_accelerations(dphi, dtheta, dpsi, vx, vy, vz, rotor, trig, dist6, wind, model, inv):  # type: ignore[no-untyped-def]
    """(phi'', theta'', psi'', x'', y'', z'') of the rigid body:
    sim_plant.dynamics._rigid_body's eqs (10)-(15), scalars in and out for a vector loop,
    with the divisions by Ix, Iy, Iz and m as products with ``inv`` (their reciprocals).

    From the Euler rates and the velocity (m/s, ENU), ``rotor`` (u1, u2, u3, u4, omega_r),
    ``trig`` (sin, cos of phi, theta, psi), ``dist6`` (d1..d6), ``wind`` (m/s, ENU) and
    ``model`` (:func:`_lane_model`)."""
    l, jr, kfax, kfay, kfaz, kftx, kfty, kftz, g, literal, ix, iy, iz = model
    inv_ix, inv_iy, inv_iz, inv_m = inv
    u1, u2, u3, u4, omega_r = rotor
    sphi, cphi, sth, cth, spsi, cpsi = trig
    d1, d2, d3, d4, d5, d6 = dist6
    we, wn, wu = wind
    # Body rates from Euler rates (eq 6 with the missing c(theta) restored).
    pr = dphi - dpsi * sth
    qr = dtheta * cphi + dpsi * sphi * cth
    rr = -dtheta * sphi + dpsi * cphi * cth
    if literal > 0.5:
        fp, fq, fr = pr * pr, qr * qr, rr * rr
    else:
        fp, fq, fr = pr * abs(pr), qr * abs(qr), rr * abs(rr)
    return ((qr * rr * (iy - iz) - qr * jr * omega_r - kfax * fp + l * u2) * inv_ix + d1,  # (10)
            (rr * pr * (iz - ix) + pr * jr * omega_r - kfay * fq + l * u3) * inv_iy + d2,  # (11)
            (pr * qr * (ix - iy) - kfaz * fr + u4) * inv_iz + d3,  # (12)
            ((cpsi * sth * cphi + spsi * sphi) * u1 - kftx * (vx - we)) * inv_m + d4,  # (13)
            ((spsi * sth * cphi - cpsi * sphi) * u1 - kfty * (vy - wn)) * inv_m + d5,  # (14)
            -g + (cth * cphi * u1 - kftz * (vz - wu)) * inv_m + d6)  # (15)


@inline_kernel
def _scales_lanes(b, h):  # type: ignore[no-untyped-def]
    """The disturbance's factor at each lane's step start, middle and end
    (sim_plant.dynamics.disturbance_scale with the sine by Cephes: one vector loop)."""
    for m in range(3):
        f = 0.0 if m == 0 else (0.5 if m == 1 else 1.0)
        for j in range(LANES):
            t = b[B_T * LANES + j]
            t = t if m == 0 else t + f * h
            at = B_DIST * LANES + j
            kind = b[at + D_KIND * LANES]
            sine, _ = sin_cos_cephes(b[at + D_FREQ * LANES] * (t + b[at + D_T0 * LANES]))
            b[(B_DSCALE + m) * LANES + j] = (sine if kind == DIST_SINE else
                                             (1.0 if kind == DIST_CONST else 0.0))


@inline_kernel
def _lane_dist6(b, j, s):  # type: ignore[no-untyped-def]
    """Lane j's d1..d6 at the disturbance factor s."""
    a = (B_DIST + D_AMP0) * LANES + j
    return (b[a] * s, b[a + LANES] * s, b[a + 2 * LANES] * s, b[a + 3 * LANES] * s,
            b[a + 4 * LANES] * s, b[a + 5 * LANES] * s)


@noalloc_kernel
def _derivatives_lanes(b):  # type: ignore[no-untyped-def]
    """Rows B_K_NOW of every lane at the stage (rows B_STAGE, B_TRIG, B_SCALE_NOW): eqs
    (10)-(15), one vector loop."""
    xs, scale, dx = B_STAGE, B_SCALE_NOW, B_K_NOW
    for j in range(LANES):
        v = (xs + X_DPHI) * LANES + j
        r = B_ROTOR * LANES + j
        t = B_TRIG * LANES + j
        w = (B_DIST + D_WIND) * LANES + j
        n = B_INV * LANES + j
        a = rigid_accelerations(
            b[v], b[v + LANES], b[v + 2 * LANES], b[v + 3 * LANES], b[v + 4 * LANES],
            b[v + 5 * LANES],
            (b[r], b[r + LANES], b[r + 2 * LANES], b[r + 3 * LANES], b[r + 4 * LANES]),
            (b[t], b[t + LANES], b[t + 2 * LANES], b[t + 3 * LANES], b[t + 4 * LANES],
             b[t + 5 * LANES]),
            _lane_dist6(b, j, b[scale * LANES + j]),
            (b[w], b[w + LANES], b[w + 2 * LANES]), _lane_model(b, j),
            (b[n], b[n + LANES], b[n + 2 * LANES], b[n + 3 * LANES]))
        for i in range(6):
            b[(dx + i) * LANES + j] = b[v + i * LANES]
            b[(dx + X_DPHI + i) * LANES + j] = a[i]


@noalloc_kernel
def _next_stage(b, f):  # type: ignore[no-untyped-def]
    """The next stage from the one just taken (rows B_K_NOW, k): its state x + f k in rows
    B_STAGE and its sines and cosines in rows B_TRIG."""
    for i in range(N_RIGID * LANES):
        b[B_STAGE * LANES + i] = b[B_X * LANES + i] + f * b[B_K_NOW * LANES + i]
    _shifted_trig_lanes(b, f)


@inline_kernel
def _copy_rows(b, src, dst, n):  # type: ignore[no-untyped-def]
    """Rows dst .. dst + n - 1 = rows src .. src + n - 1."""
    for i in range(n * LANES):
        b[dst * LANES + i] = b[src * LANES + i]


@inline_kernel
def _finish_lanes(b, h):  # type: ignore[no-untyped-def]
    """The RK4 sum, the rotor speeds in effect (the clipped command: no lag) and the ground,
    every lane."""
    for i in range(N_RIGID * LANES):
        b[B_X * LANES + i] += h / 6.0 * (b[B_K1 * LANES + i] + 2.0 * b[B_K2 * LANES + i]
                                         + 2.0 * b[B_K3 * LANES + i] + b[B_K4 * LANES + i])
    for i in range(4):
        for j in range(LANES):
            b[(B_X + X_OMEGA0 + i) * LANES + j] = clip(b[(B_OMEGA_CMD + i) * LANES + j], 0.0,
                                                       b[(B_P + P_OMEGA_MAX) * LANES + j])
    for j in range(LANES):
        if b[(B_X + X_Z) * LANES + j] <= 0.0:  # views made only on the ground
            ground_contact(column_of(b, B_X, j), column_of(b, B_OMEGA_CMD, j),
                           column_of(b, B_P, j))


@noalloc_kernel
def rk4_lanes(b, dt_s):  # type: ignore[no-untyped-def]
    """Advance every lane of the block ``b`` by one RK4 step of ``dt_s`` from its time (row
    B_T) with its command held: ``sim_plant.dynamics.rk4_step`` (the paper's model, no lag)
    lane by lane."""
    h = dt_s
    _rotor_lanes(b)
    _trig_lanes(b)
    _scales_lanes(b, h)
    _copy_rows(b, B_X, B_STAGE, N_RIGID)
    _copy_rows(b, B_TRIG0, B_TRIG, 6)
    _copy_rows(b, B_DSCALE, B_SCALE_NOW, 1)
    _derivatives_lanes(b)
    _copy_rows(b, B_K_NOW, B_K1, N_RIGID)
    _next_stage(b, 0.5 * h)
    _copy_rows(b, B_DSCALE + 1, B_SCALE_NOW, 1)
    _derivatives_lanes(b)
    _copy_rows(b, B_K_NOW, B_K2, N_RIGID)
    _next_stage(b, 0.5 * h)
    _derivatives_lanes(b)
    _copy_rows(b, B_K_NOW, B_K3, N_RIGID)
    _next_stage(b, h)
    _copy_rows(b, B_DSCALE + 2, B_SCALE_NOW, 1)
    _derivatives_lanes(b)
    _copy_rows(b, B_K_NOW, B_K4, N_RIGID)
    _finish_lanes(b, h)
