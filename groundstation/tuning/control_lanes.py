"""The paper's controller for LANES candidates side by side: the tuner's batched rollouts.

:func:`fc.core.control.controller_update` on the paper's loop (SMC, eq 38, with sgn or a
boundary layer, no adaptation, no tilt limit, the Euler attitude error, each rotor
clipped, the plus layout: :func:`lanes_control_fits`), written on rows of lanes
(sim_plant.lanes) so that each step of it is one vector loop: the position loop, eqs
(23)-(24)'s arguments (the yaw's sine and cosine by Cephes), then libm's asin and atan2 one
lane at a time, then the attitude loop and eq 16's mixer. Each lane has its own reference
(its candidate's clock). The law is fc.core.smc's ``smc_axis``, its switching a select. Its
numbers are controller_update's to rounding (Cephes; the compiler fuses multiplies with adds
differently in the two); every other configuration runs controller_update lane by lane
(groundstation.tuning.rollout_lanes).

Outputs go into a block of rows ``o[O_* * LANES + lane]`` (fc.core.control's O_* layout),
the gains come from a block ``g[G_* * LANES + lane]``, the state and the rotor commands
are the plant block's rows (sim_plant.lanes B_X, B_OMEGA_CMD).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common.airframe import LAYOUT_PLUS
from common.jit import inline_kernel, noalloc_kernel
from common.state_layout import (
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_PHI,
    X_PSI,
    X_THETA,
    X_X,
)
from fc.core.control import (
    ATT_EULER,
    C_ADAPT,
    C_ATT_ERR,
    C_B,
    C_BL_PHI,
    C_D,
    C_G,
    C_IX,
    C_IY,
    C_IZ,
    C_KIND,
    C_L,
    C_LAYOUT,
    C_M,
    C_MIXER,
    C_OMEGA_MAX,
    C_SW_MODE,
    C_TILT_MAX,
    G_1,
    G_2,
    KIND_SMC,
    N_OUT,
    O_ERR,
    O_KCUR,
    O_OMEGA,
    O_PHI_D,
    O_SAT,
    O_SURF,
    O_THETA_D,
    O_U,
    O_UEQ,
    O_USW,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
    wrap_pi,
)
from fc.core.mixer import MIX_CLIP
from fc.core.smc import SW_SAT, SW_SIGN
from sim_plant.lanes import B_OMEGA_CMD, B_X, LANES, sin_cos_cephes

FloatArray = npt.NDArray[np.float64]

# Rows of the scratch (:func:`new_control_work`): eq 24's arguments, then the desired roll
# and pitch and the yaw error, per lane.
CW_ASIN, CW_ATAN_Y, CW_ATAN_X, CW_LEVEL, CW_PHI_D, CW_THETA_D, CW_E_PSI = range(7)
N_CONTROL_WORK = 7


def lanes_control_fits(cfg: FloatArray) -> bool:
    """True if the controller config ``cfg`` is the paper's loop this module flies."""
    return bool(int(cfg[C_KIND]) == KIND_SMC and cfg[C_ADAPT] <= 0.5 and cfg[C_TILT_MAX] <= 0.0
                and int(cfg[C_ATT_ERR]) == ATT_EULER and int(cfg[C_MIXER]) == MIX_CLIP
                and cfg[C_LAYOUT] == LAYOUT_PLUS
                and int(cfg[C_SW_MODE]) in (SW_SIGN, SW_SAT))


def new_control_work() -> FloatArray:
    return np.zeros(N_CONTROL_WORK * LANES)


def new_output_block() -> FloatArray:
    return np.zeros(N_OUT * LANES)


@inline_kernel
def _law(axis, j, e, de, xdd_d, f, inv_b, g, sat, cfg, o):  # type: ignore[no-untyped-def]
    """Eq 38 on axis ``axis`` of lane j (fc.core.control._axis_law's SMC branch without
    adaptation: fc.core.smc.smc_axis) with sat(s/phi) if ``sat`` else sgn(s) (switching's
    two branches as one select, which a vector loop can take; its third, tanh, calls libm):
    the control, its parts into the output rows."""
    lam = g[(G_1 + axis) * LANES + j]
    k = g[(G_2 + axis) * LANES + j]
    s = de + lam * e
    u_eq = inv_b * (-f + xdd_d - 2.0 * lam * de - lam * lam * e)
    v = s / cfg[C_BL_PHI]
    sw_sat = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
    sw_sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    u_sw = -inv_b * k * (sw_sat if sat else sw_sign)
    o[(O_ERR + axis) * LANES + j] = e
    o[(O_SURF + axis) * LANES + j] = s
    o[(O_UEQ + axis) * LANES + j] = u_eq
    o[(O_USW + axis) * LANES + j] = u_sw
    o[(O_KCUR + axis) * LANES + j] = k
    return u_eq + u_sw


@inline_kernel
def _position_lanes(b, g, sat, cfg, r, o, w):  # type: ignore[no-untyped-def]
    """The position loop (eq 38 on x, y, z: f4 = f5 = 0, f6 = -g, b4..6 = 1/m) and eq (23)'s
    U1 into ``o``; eq (24)'s arguments into ``w`` (fc.core.control.desired_attitude), the
    sine and cosine of the yaw by Cephes (sim_plant.lanes)."""
    m, grav = cfg[C_M], cfg[C_G]
    for j in range(LANES):
        p = (B_X + X_X) * LANES + j
        v = (B_X + X_DX) * LANES + j
        rp, rv, ra = R_POS * LANES + j, R_VEL * LANES + j, R_ACC * LANES + j
        ux = _law(3, j, b[p] - r[rp], b[v] - r[rv], r[ra], 0.0, m, g, sat, cfg, o)
        uy = _law(4, j, b[p + LANES] - r[rp + LANES], b[v + LANES] - r[rv + LANES],
                  r[ra + LANES], 0.0, m, g, sat, cfg, o)
        uz = _law(5, j, b[p + 2 * LANES] - r[rp + 2 * LANES], b[v + 2 * LANES] - r[rv + 2 * LANES],
                  r[ra + 2 * LANES], -grav, m, g, sat, cfg, o)
        sp, cp = sin_cos_cephes(r[R_YAW * LANES + j])
        u1 = math.sqrt(ux * ux + uy * uy + uz * uz)
        arg = (ux * sp - uy * cp) / u1
        w[CW_ASIN * LANES + j] = -1.0 if arg < -1.0 else (1.0 if arg > 1.0 else arg)
        w[CW_ATAN_Y * LANES + j] = ux * cp + uy * sp
        w[CW_ATAN_X * LANES + j] = uz
        w[CW_LEVEL * LANES + j] = 1.0 if u1 < 1e-9 else 0.0
        o[O_U * LANES + j] = u1


@inline_kernel
def _attitude_targets(b, r, w):  # type: ignore[no-untyped-def]
    """Eq (24)'s roll and pitch (level for a vanishing force) and the wrapped yaw error, lane
    by lane: the calls into libm."""
    for j in range(LANES):
        if w[CW_LEVEL * LANES + j] > 0.5:
            phi_d, theta_d = 0.0, 0.0
        else:
            phi_d = math.asin(w[CW_ASIN * LANES + j])
            theta_d = math.atan2(w[CW_ATAN_Y * LANES + j], w[CW_ATAN_X * LANES + j])
        w[CW_PHI_D * LANES + j] = phi_d
        w[CW_THETA_D * LANES + j] = theta_d
        w[CW_E_PSI * LANES + j] = wrap_pi(b[(B_X + X_PSI) * LANES + j] - r[R_YAW * LANES + j])


@inline_kernel
def _attitude_lanes(b, g, sat, cfg, r, o, w):  # type: ignore[no-untyped-def]
    """The attitude loop (eq 38 with f and b of eqs 29-30, fc.core.control.attitude_loop's
    Euler branch) and eq 16's mixer, each rotor clipped (fc.core.mixer.mix)."""
    ix, iy, iz, arm = cfg[C_IX], cfg[C_IY], cfg[C_IZ], cfg[C_L]
    for j in range(LANES):
        dphi = b[(B_X + X_DPHI) * LANES + j]
        dtheta = b[(B_X + X_DTHETA) * LANES + j]
        dpsi = b[(B_X + X_DPSI) * LANES + j]
        phi_d, theta_d = w[CW_PHI_D * LANES + j], w[CW_THETA_D * LANES + j]
        f1 = dpsi * dtheta * (iy - iz) / ix
        f2 = dphi * dpsi * (iz - ix) / iy
        f3 = dtheta * dphi * (ix - iy) / iz
        u2 = _law(0, j, b[(B_X + X_PHI) * LANES + j] - phi_d, dphi - 0.0, 0.0, f1, ix / arm,
                  g, sat, cfg, o)
        u3 = _law(1, j, b[(B_X + X_THETA) * LANES + j] - theta_d, dtheta - 0.0, 0.0, f2,
                  iy / arm, g, sat, cfg, o)
        u4 = _law(2, j, w[CW_E_PSI * LANES + j], dpsi - r[R_YAW_RATE * LANES + j],
                  r[R_YAW_ACC * LANES + j], f3, iz, g, sat, cfg, o)
        o[(O_U + 1) * LANES + j] = u2
        o[(O_U + 2) * LANES + j] = u3
        o[(O_U + 3) * LANES + j] = u4
        o[O_PHI_D * LANES + j] = phi_d
        o[O_THETA_D * LANES + j] = theta_d
        _mix_lane(j, o[O_U * LANES + j], u2, u3, u4, cfg, o, b)


@inline_kernel
def _mix_lane(j, u1, u2, u3, u4, cfg, o, b):  # type: ignore[no-untyped-def]
    """Eq 16 inverted for lane j, each w^2 clipped to [0, omega_max^2]: the rotor speeds
    into the output rows and the plant's command rows, O_SAT 1 if one was clipped."""
    bt, dk, wmax = cfg[C_B], cfg[C_D], cfg[C_OMEGA_MAX]
    base = u1 / (4.0 * bt)
    pitch = u3 / (2.0 * bt)
    roll = u2 / (2.0 * bt)
    yaw = u4 / (4.0 * dk)
    wmax2 = wmax * wmax
    sq = (base - pitch + yaw, base - roll - yaw, base + pitch + yaw, base + roll - yaw)
    clipped = 0.0
    for i in range(4):
        v = sq[i]
        if v < 0.0 or v > wmax2:
            clipped = 1.0
        v = 0.0 if v < 0.0 else (wmax2 if v > wmax2 else v)
        w = math.sqrt(v)
        o[(O_OMEGA + i) * LANES + j] = w
        b[(B_OMEGA_CMD + i) * LANES + j] = w
    o[O_SAT * LANES + j] = clipped


@noalloc_kernel
def control_lanes(b, g, cfg, r, o, w):  # type: ignore[no-untyped-def]
    """One update of the paper's controller for every lane of the plant block ``b`` towards
    its reference, the rows ``r[R_* * LANES + lane]``: outputs into ``o``, rotor commands
    into ``b``; ``w``: scratch (:func:`new_control_work`)."""
    sat = int(cfg[C_SW_MODE]) == SW_SAT
    _position_lanes(b, g, sat, cfg, r, o, w)
    _attitude_targets(b, r, w)
    _attitude_lanes(b, g, sat, cfg, r, o, w)
