"""One controller update: position loop, desired attitude, attitude loop, mixer.

This is the function the FC process calls every tick and the tuner's rollout calls per
candidate; it is written once, as a numba kernel on flat arrays whose layouts are the
module constants below (and ``ControllerConfig.as_array`` builds the config array).

Frames: ENU world, Euler ZYX, SI units. Errors are e = X - X_d (eq 31).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.airframe import LAYOUT_GENERAL, LAYOUT_PLUS, QuadParams, allocation_matrix
from common.jit import inline_kernel, noalloc_kernel
from common.parameters import AttError, CtrlType, MixerMode, SwitchingMode
from common.state_layout import (
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_PHI,
    X_PSI,
    X_THETA,
    X_X,
    X_Y,
    X_Z,
)
from fc.core.ismc import ismc_axis
from fc.core.mixer import mix, mix_general
from fc.core.pid import INTEGRAL_LIMIT, pid_axis
from fc.core.smc import SW_SIGN, adapt_gain, adaptive_excess, smc_axis
from fc.core.sta import sta_axis

FloatArray = npt.NDArray[np.float64]

# The law the kernel runs and the switching function, by the values of CTRL_TYPE and
# SMC_SW_MODE (common.parameters; plain ints, which numba folds).
KIND_SMC, KIND_PID, KIND_STA, KIND_ISMC = (int(CtrlType.SMC), int(CtrlType.PID),
                                           int(CtrlType.STA), int(CtrlType.ISMC))
KINDS: dict[str, int] = {k.name.lower(): int(k) for k in CtrlType}
SWITCHING_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in SwitchingMode)
ATT_EULER, ATT_QUATERNION = int(AttError.EULER), int(AttError.QUATERNION)
ATT_ERROR_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in AttError)
MIXER_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in MixerMode)

# The six controlled axes, in the paper's order (common.parameters.AXES): the index i of the
# per-axis entries of the gains, controller state and output arrays.
AX_PHI, AX_THETA, AX_PSI, AX_X, AX_Y, AX_Z = 0, 1, 2, 3, 4, 5
N_AXES = 6

# Gains array (18): three gains per axis, the n-th of axis i at G_n + i. SMC uses lambda_1..6
# then k_1..6; PID uses kp_1..6, ki_1..6, kd_1..6; super-twisting lambda_1..6, k1_1..6,
# k2_1..6; integral SMC lambda_1..6, k_1..6, phi_1..6 (fc.core.controllers names the
# parameter of each slot).
G_1, G_2, G_3 = 0, N_AXES, 2 * N_AXES
N_GAINS = 3 * N_AXES
G_SMC_LAMBDA = slice(G_1, G_1 + N_AXES)
G_SMC_K = slice(G_2, G_2 + N_AXES)
N_SMC_GAINS = 2 * N_AXES  # an SMC's gains: lambda then k, the first two slots
G_SMC = slice(G_1, G_1 + N_SMC_GAINS)

# Controller configuration array.
C_KIND, C_SW_MODE, C_BL_PHI, C_ADAPT = 0, 1, 2, 3
C_AD_GAMMA, C_AD_EPS, C_AD_SIGMA, C_AD_KMAX = 4, 5, 6, 7
C_TILT_MAX, C_DT = 8, 9
C_IX, C_IY, C_IZ, C_M, C_L, C_B, C_D, C_G, C_OMEGA_MAX = 10, 11, 12, 13, 14, 15, 16, 17, 18
C_THR_MIN, C_THR_MAX = 19, 20  # collective thrust bounds of the tilt limiter, N
C_ATT_ERR = 21  # ATT_EULER or ATT_QUATERNION
C_MIXER = 22  # fc.core.mixer MIX_CLIP or MIX_DESATURATE
C_RATE_MAX = 23  # 3: the body-rate limits of the quaternion attitude loop (roll, pitch, yaw), rad/s
C_VEL_MAX_XY, C_VEL_MAX_UP, C_VEL_MAX_DN = 26, 27, 28  # the envelope's velocity limits, m/s
C_LAYOUT = 29  # common.airframe LAYOUT_PLUS (eq 16's mixer) or LAYOUT_GENERAL (C_ALLOC)
C_ALLOC = 30  # 16: the airframe's allocation matrix, row by rotor (fc.core.mixer.mix_general)
C_BRAKE_ACC = 46  # 3: the body angular accelerations the rate-limited attitude surfaces brake
# with (roll, pitch, yaw), rad/s^2 (:func:`_rate_limited`; 0: no braking curve)
N_CONFIG = 49

RATE_I_FACTOR_RADPS = math.radians(400.0)
"""The rate error at which the PID's rate loop stops integrating (PX4's RateControl)."""

BRAKE_SHARE = 0.5
"""The share of the airframe's largest angular acceleration about an axis (half the rotors
at full speed, half stopped) that the attitude surfaces plan to brake with: the rest is the
collective's and the other axes' while they turn."""

# Reference array (12), ENU: position, velocity, acceleration, yaw, yaw rate, yaw acceleration.
R_POS, R_VEL, R_ACC, R_YAW, R_YAW_RATE, R_YAW_ACC = 0, 3, 6, 9, 10, 11
N_REF = 12
R_POS_ENU = slice(R_POS, R_POS + 3)  # m
R_VEL_ENU = slice(R_VEL, R_VEL + 3)  # m/s
R_ACC_ENU = slice(R_ACC, R_ACC + 3)  # m/s^2

# Controller state (19): adapted k per axis; per axis the PID integral, the super-twisting v
# or the integral SMC's z; "started" flag; per axis "integral SMC z initialised" flags.
S_K, S_INT, S_STARTED, S_INIT = 0, 6, 12, 13
S_PREV_INT = 19  # the PID integrals before this tick (anti-windup of the thrust limiter)
N_CSTATE = 25

# Output array (41).
O_OMEGA = 0  # 4 commanded rotor speeds after the clip, rad/s
O_ERR = 4  # 6 tracking errors e (rad, m)
O_SURF = 10  # 6 sliding surfaces s (SMC) or error rates de (PID)
O_UEQ = 16  # 6 equivalent-control parts (U2, U3, U4, Ux, Uy, Uz)
O_USW = 22  # 6 switching parts
O_U = 28  # U1..U4 demanded (N, N m)
O_PHI_D, O_THETA_D = 32, 33
O_SAT = 34  # 1 if the mixer clipped a rotor
O_KCUR = 35  # 6 switching gains in use (adapted or tuned)
N_OUT = 41


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Controller switches and the nominal model it is derived from.

    ``switching``: "sign" (the paper), "sat" or "tanh" with boundary layer ``bl_phi``.
    ``kind``: the law (``fc.core.controllers``: smc, pid, sta, ismc).
    ``adaptive``: the section III.B law, k <- clip(k + dt gamma max(|s|-eps,0)
    - dt sigma (k - k0), 0, max(kmax, k0)); with sgn switching the adapted excess k - k0
    acts through sat(s/bl_phi) (``fc.core.smc.adaptive_excess``: with sgn on it the vehicle
    is lost in the hover step). ``tilt_max_rad``: the
    largest lean of the commanded thrust vector (MPC_TILTMAX_AIR), reached with vertical
    thrust first, as PX4's position controller: the vertical force is held within
    ``thr_min_frac``..``thr_max_frac`` (MPC_THR_MIN, MPC_THR_MAX) of full thrust, then the
    horizontal force is cut to the tilt and to what full thrust leaves. Full thrust is the
    weight over ``thr_hover_frac`` (MPC_THR_HOVER), as for an offboard thrust. 0 (the
    paper's controller, and the default of this class) disables the limiter and the bounds.
    ``att_error``: "euler" (eq 31 on the Euler angles, the paper's and this class's default)
    or "quaternion" (SMC_ATT_ERR; :func:`quaternion_attitude_error`). ``mixer``: "clip"
    (each rotor on its own, the paper's and this class's default) or "desaturate" (CA_DESAT;
    PX4's sequential desaturation, fc.core.mixer). ``rate_max_radps``: the body rates the
    quaternion attitude loop's surfaces ask for at most (MC_ROLLRATE_MAX, MC_PITCHRATE_MAX,
    MC_YAWRATE_MAX; 0: none), :func:`_rate_limited`. ``vel_max_mps``: with the tilt limit on,
    the velocities the position errors ask for at most (horizontal per axis, up, down; 0:
    none): MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN.
    ``model``: what the controller believes about the vehicle (robust tuning varies the
    plant, not this).
    """

    kind: str = "smc"
    switching: str = "sign"
    bl_phi: float = 0.05
    adaptive: bool = False
    ad_gamma: float = 0.5
    ad_eps: float = 0.02
    ad_sigma: float = 0.02
    ad_kmax: float = 3.0
    tilt_max_rad: float = 0.0
    thr_min_frac: float = 0.12
    thr_max_frac: float = 1.0
    thr_hover_frac: float = 0.5
    att_error: str = "euler"
    mixer: str = "clip"
    rate_max_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_max_mps: tuple[float, float, float] = (12.0, 3.0, 1.5)
    rate_hz: float = 500.0
    model: QuadParams = QuadParams()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"controller kind {self.kind!r}: expected one of "
                             f"{', '.join(KINDS)}")
        if self.switching not in SWITCHING_NAMES:
            raise ValueError(f"switching {self.switching!r}: expected sign, sat or tanh")
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ValueError(f"rate_hz {self.rate_hz!r} must be > 0")
        if self.switching != "sign" and not self.bl_phi > 0:
            raise ValueError("bl_phi must be > 0 with a boundary layer")
        if self.att_error not in ATT_ERROR_NAMES:
            raise ValueError(f"attitude error {self.att_error!r}: expected euler or quaternion")
        if self.mixer not in MIXER_NAMES:
            raise ValueError(f"mixer {self.mixer!r}: expected clip or desaturate")
        if not (0.0 <= self.thr_min_frac < self.thr_max_frac and self.thr_hover_frac > 0.0):
            raise ValueError(f"thrust bounds 0 <= {self.thr_min_frac!r} < "
                             f"{self.thr_max_frac!r} and hover {self.thr_hover_frac!r} > 0 "
                             "expected")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def as_array(self) -> FloatArray:
        c = np.zeros(N_CONFIG, dtype=np.float64)
        c[C_KIND] = KINDS[self.kind]
        c[C_SW_MODE] = int(SwitchingMode[self.switching.upper()])
        c[C_BL_PHI] = self.bl_phi
        c[C_ADAPT] = 1.0 if self.adaptive else 0.0
        c[C_AD_GAMMA], c[C_AD_EPS] = self.ad_gamma, self.ad_eps
        c[C_AD_SIGMA], c[C_AD_KMAX] = self.ad_sigma, self.ad_kmax
        c[C_TILT_MAX], c[C_DT] = self.tilt_max_rad, self.dt_s
        m = self.model
        c[C_IX], c[C_IY], c[C_IZ] = m.ix_kgm2, m.iy_kgm2, m.iz_kgm2
        c[C_M], c[C_L], c[C_B], c[C_D] = m.mass_kg, m.arm_m, m.b_ns2, m.d_nms2
        c[C_G], c[C_OMEGA_MAX] = m.g_mps2, m.omega_max_radps
        full_thrust_n = m.mass_kg * m.g_mps2 / self.thr_hover_frac
        c[C_THR_MIN] = self.thr_min_frac * full_thrust_n
        c[C_THR_MAX] = self.thr_max_frac * full_thrust_n
        c[C_ATT_ERR] = int(AttError[self.att_error.upper()])
        c[C_MIXER] = int(MixerMode[self.mixer.upper()])
        c[C_RATE_MAX:C_RATE_MAX + 3] = self.rate_max_radps
        c[C_VEL_MAX_XY], c[C_VEL_MAX_UP], c[C_VEL_MAX_DN] = self.vel_max_mps
        c[C_LAYOUT] = LAYOUT_PLUS if m.is_plus else LAYOUT_GENERAL
        c[C_ALLOC:C_ALLOC + 16] = allocation_matrix(m).ravel()
        if any(w > 0.0 for w in self.rate_max_radps):
            c[C_BRAKE_ACC:C_BRAKE_ACC + 3] = brake_acc_radps2(m)
        return c


def brake_acc_radps2(m: QuadParams) -> tuple[float, float, float]:
    """BRAKE_SHARE of the largest body angular acceleration (roll, pitch, yaw) the model's
    rotors give, rad/s^2: per axis, the rotors that push it at full speed and the others
    stopped (eq 16's torques: l b w^2 per unit of the effectiveness row, d w^2 for yaw)."""
    e = m.effectiveness()
    w2 = m.omega_max_radps ** 2
    half = [0.5 * float(np.abs(e[row]).sum()) * w2 for row in (1, 2, 3)]
    return (BRAKE_SHARE * m.arm_m * m.b_ns2 * half[0] / m.ix_kgm2,
            BRAKE_SHARE * m.arm_m * m.b_ns2 * half[1] / m.iy_kgm2,
            BRAKE_SHARE * m.d_nms2 * half[2] / m.iz_kgm2)


@noalloc_kernel
def allocate(u1, u2, u3, u4, cfg, out):  # type: ignore[no-untyped-def]
    """Rotor speeds for (U1..U4) into out[O_OMEGA:], by the airframe's layout (eq 16's closed
    form, or its allocation matrix), and out[O_SAT] 1 if the demand did not fit."""
    if cfg[C_LAYOUT] == LAYOUT_PLUS:
        clipped = mix(u1, u2, u3, u4, cfg[C_B], cfg[C_D], cfg[C_OMEGA_MAX], out, O_OMEGA,
                      int(cfg[C_MIXER]))
    else:
        clipped = mix_general(u1, u2, u3, u4, cfg[C_B], cfg[C_D], cfg[C_OMEGA_MAX], cfg,
                              C_ALLOC, out, O_OMEGA, int(cfg[C_MIXER]))
    out[O_SAT] = 1.0 if clipped else 0.0


def gains_array(lam: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
    """The 18-entry gains array of an SMC from its six lambdas and six k."""
    g = np.zeros(N_GAINS, dtype=np.float64)
    g[G_SMC_LAMBDA] = lam
    g[G_SMC_K] = k
    return g


def new_controller_state() -> FloatArray:
    return np.zeros(N_CSTATE, dtype=np.float64)


@inline_kernel
def wrap_pi(a):  # type: ignore[no-untyped-def]
    """Angle wrapped to [-pi, pi)."""
    if -math.pi <= a < math.pi:  # the usual case, without the cost of a float modulo
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@inline_kernel
def _axis_law(i, e, de, xdd_d, f, inv_b, gains, cfg, cstate, out):  # type: ignore[no-untyped-def]
    """Control u_i of axis i (0..5) by the configured law; fills the diagnostics of out."""
    # i as a run-time int (np.int64): numba compiles a called kernel once per value of a
    # constant argument, and the six axes' constants made six copies of every law.
    return _axis_law_at(np.int64(i), e, de, xdd_d, f, inv_b, gains, cfg, cstate, out)


@noalloc_kernel
def _axis_law_at(i, e, de, xdd_d, f, inv_b, gains, cfg, cstate, out):  # type: ignore[no-untyped-def]
    """:func:`_axis_law`'s body, compiled once."""
    dt = cfg[C_DT]
    kind = int(cfg[C_KIND])
    if kind == KIND_STA:
        s, u_eq, u_sw, cstate[S_INT + i] = sta_axis(e, de, cstate[S_INT + i], xdd_d, f, inv_b,
                                                    gains[G_1 + i], gains[G_2 + i],
                                                    gains[G_3 + i], dt)
        out[O_ERR + i] = e
        out[O_SURF + i] = s
        out[O_UEQ + i] = u_eq
        out[O_USW + i] = u_sw
        out[O_KCUR + i] = gains[G_2 + i]
        return u_eq + u_sw
    if kind == KIND_ISMC:
        lam = gains[G_1 + i]
        if cstate[S_INIT + i] < 0.5:  # z_0 = -sigma_0: s = 0 from the first tick
            cstate[S_INT + i] = -(de + lam * e)
            cstate[S_INIT + i] = 1.0
        s, u_eq, u_sw, cstate[S_INT + i] = ismc_axis(e, de, cstate[S_INT + i], xdd_d, f, inv_b,
                                                     lam, gains[G_2 + i], gains[G_3 + i], dt)
        out[O_ERR + i] = e
        out[O_SURF + i] = s
        out[O_UEQ + i] = u_eq
        out[O_USW + i] = u_sw
        out[O_KCUR + i] = gains[G_2 + i]
        return u_eq + u_sw
    if kind == KIND_PID:
        u, cstate[S_INT + i] = pid_axis(e, de, cstate[S_INT + i], xdd_d, f, inv_b,
                                        gains[G_1 + i], gains[G_2 + i], gains[G_3 + i], dt)
        out[O_ERR + i] = e
        out[O_SURF + i] = de
        out[O_UEQ + i] = u
        out[O_USW + i] = 0.0
        out[O_KCUR + i] = 0.0
        return u
    lam = gains[G_1 + i]
    k0 = gains[G_2 + i]
    k = cstate[S_K + i] if cfg[C_ADAPT] > 0.5 else k0
    mode = int(cfg[C_SW_MODE])
    if cfg[C_ADAPT] > 0.5 and mode == SW_SIGN:
        # The adapted excess k - k0 acts through the boundary layer, the tuned k0 through
        # sgn (fc.core.smc.adaptive_excess says why).
        s, u_eq, u_sw = smc_axis(e, de, xdd_d, f, inv_b, lam, k0, mode, cfg[C_BL_PHI])
        u_sw += adaptive_excess(s, k - k0, inv_b, cfg[C_BL_PHI])
    else:
        s, u_eq, u_sw = smc_axis(e, de, xdd_d, f, inv_b, lam, k, mode, cfg[C_BL_PHI])
    if cfg[C_ADAPT] > 0.5:
        cstate[S_K + i] = adapt_gain(k, k0, s, dt, cfg[C_AD_GAMMA], cfg[C_AD_EPS],
                                     cfg[C_AD_SIGMA], cfg[C_AD_KMAX])
    out[O_ERR + i] = e
    out[O_SURF + i] = s
    out[O_UEQ + i] = u_eq
    out[O_USW + i] = u_sw
    out[O_KCUR + i] = k
    return u_eq + u_sw


@inline_kernel
def desired_attitude(ux, uy, uz, psi_d):  # type: ignore[no-untyped-def]
    """(U1, phi_d, theta_d) of the force (ux, uy, uz) (N, ENU) at yaw psi_d: eqs (23)-(24);
    a vanishing force gives level."""
    u1 = math.sqrt(ux * ux + uy * uy + uz * uz)
    if u1 < 1e-9:
        return u1, 0.0, 0.0
    sp, cp = math.sin(psi_d), math.cos(psi_d)
    arg = (ux * sp - uy * cp) / u1
    arg = -1.0 if arg < -1.0 else (1.0 if arg > 1.0 else arg)
    return u1, math.asin(arg), math.atan2(ux * cp + uy * sp, uz)  # eq (24)


@inline_kernel
def quat_from_euler(phi, theta, psi):  # type: ignore[no-untyped-def]
    """(w, x, y, z) of the ZYX rotation Rz(psi) Ry(theta) Rx(phi), body to ENU world."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


@inline_kernel
def quaternion_attitude_error(phi, theta, psi, phi_d, theta_d, psi_d):  # type: ignore[no-untyped-def]
    """The attitude error as a body-axis vector (rad): q_e = q_d^-1 q, e = 2 sgn(q_e0) q_e,v
    (PX4's AttitudeControl, ``2 qe.canonical().imag()``). |e| = 2 sin(angle / 2) about the
    shortest rotation, so it turns the short way round and vanishes only at the desired
    attitude; near it e equals the Euler-angle differences of eq 31 to first order, which
    is why the paper's laws and gains carry over to it."""
    w, xq, yq, zq = quat_from_euler(phi, theta, psi)
    wd, xd, yd, zd = quat_from_euler(phi_d, theta_d, psi_d)
    # conj(q_d) (x) q
    we = wd * w + xd * xq + yd * yq + zd * zq
    xe = wd * xq - xd * w - yd * zq + zd * yq
    ye = wd * yq + xd * zq - yd * w - zd * xq
    ze = wd * zq - xd * yq + yd * xq - zd * w
    k = 2.0 if we >= 0.0 else -2.0
    return k * xe, k * ye, k * ze


@inline_kernel
def _body_rates(phi, theta, dphi, dtheta, dpsi):  # type: ignore[no-untyped-def]
    """Body rates (p, q, r) from Euler rates at (phi, theta): eq 6, c(theta) restored."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (dphi - dpsi * sth, dtheta * cphi + dpsi * sphi * cth,
            -dtheta * sphi + dpsi * cphi * cth)


@inline_kernel
def _braking_rate(e, lam, acc):  # type: ignore[no-untyped-def]
    """(w, dw/de): the rate an error ``e`` asks for, lambda e near the target and, beyond
    acc / lambda^2, sqrt(2 acc |e| - (acc / lambda)^2) (continuous with its slope): the rate
    from which the axis still stops at the target braking at ``acc`` (the square-root
    controller of ArduPilot's AC_AttitudeControl, ``sqrt_controller``)."""
    e_lin = acc / (lam * lam)
    if abs(e) <= e_lin:
        return lam * e, lam
    w = math.sqrt(2.0 * acc * abs(e) - (acc / lam) * (acc / lam))
    return (w if e > 0.0 else -w), acc / w


@inline_kernel
def _rate_limited(i, e, de, xdd_d, w_max, acc, gains, cfg):  # type: ignore[no-untyped-def]
    """(e, xdd_d) for axis ``i`` of a sliding-mode law (SMC, super-twisting, integral SMC,
    whose nominal loop is the SMC's) with its surface's rate
    demand held within ``w_max`` (as PX4's attitude loop limits the rates it asks of its
    rate loop, MC_*RATE_MAX, and its position loop the velocities, MPC_*_VEL_MAX). On
    s = de + lambda e the error asks for a rate of lambda e: far from the target (a
    recovery, a fast swing of the desired tilt, a position far off) that is more than the
    actuators can brake, and a saturated law overshoots. So the surface takes the error
    through a smooth saturation, e_c = e_max tanh(e / e_max) with e_max = w_max / lambda,
    and the law's 2 lambda de becomes lambda (de + de_c), de_c = d/dt e_c (eq 38 derived on
    s = de + lambda e_c): on s = 0 the axis turns at no more than w_max, and the law is
    continuous; near the target (|e| << e_max) it is the paper's. With ``acc`` > 0 (the
    attitude axes) the rate asked for is also one the axis can brake from at ``acc``
    (:func:`_braking_rate`): lambda e_c = w_max tanh(w(e) / w_max). On s = 0 the braking
    is then at most ``acc``, where lambda w_max / 2.6 would be needed with the tanh alone
    (325 rad/s^2 in roll for the paper's gains at 720 deg/s: the airframe has 146, and a
    swing of the desired tilt from 28 deg one way to 42 the other overshot to 51)."""
    kind = int(cfg[C_KIND])
    lam = gains[G_1 + i]
    if w_max <= 0.0 or kind == KIND_PID or not lam > 0.0:
        return e, xdd_d
    if acc > 0.0:
        w, dw = _braking_rate(e, lam, acc)
        th = math.tanh(w / w_max)
        de_c = de * (1.0 - th * th) * dw / lam
        return w_max * th / lam, xdd_d + lam * (de - de_c)
    e_max = w_max / lam
    th = math.tanh(e / e_max)
    de_c = de * (1.0 - th * th)
    return e_max * th, xdd_d + lam * (de - de_c)


@inline_kernel
def _pid_cascade(i, e, de, xdd_d, f, inv_b, w_max, acc, gains, cfg, cstate, out):  # type: ignore[no-untyped-def]
    """u of body axis ``i`` by the PID as PX4's attitude cascade flies it, on the quaternion
    error ``e`` and the body-rate error ``de``:

    - the attitude loop is a P loop (PX4's AttitudeControl::update, ``rate_setpoint =
      eq.emult(_proportional_gain)``, then constrained to the rate limits): it asks for the
      rate w_sp = -P e, P = kp / kd, held within ``w_max`` (MC_*RATE_MAX) and to a rate the
      axis can brake from at ``acc`` (:func:`_braking_rate`);
    - the rate loop (RateControl::update): u/b = xdd_d - f - kd (de - w_sp) - ki I, with I the
      integral of the rate error over P, advanced with RateControl::updateIntegral's I-term
      factor max(0, 1 - (rate error / 400 deg/s)^2) and clamped at INTEGRAL_LIMIT. So it does
      not wind up while the axis turns at the rate asked for (a recovery, a large swing of
      the desired tilt), where the integral of the attitude error would.

    Near the target this is the paper loop's PID (u/b = xdd_d - f - kp e - kd de - ki int e)
    with ki / P more on e, as the rate loop's integral of de adds e."""
    kp, ki, kd = gains[G_1 + i], gains[G_2 + i], gains[G_3 + i]
    if not kd > 0.0:  # no rate loop to cascade into: the PID as it is
        return _axis_law(i, e, de, xdd_d, f, inv_b, gains, cfg, cstate, out)
    p_att = kp / kd
    w = p_att * e
    if acc > 0.0:
        w, _ = _braking_rate(e, p_att, acc)
    w = min(max(w, -w_max), w_max)  # -w_sp
    rate_err = de + w
    fac = rate_err / RATE_I_FACTOR_RADPS
    fac = max(0.0, 1.0 - fac * fac)
    integral = cstate[S_INT + i] + fac * rate_err / p_att * cfg[C_DT]
    integral = min(max(integral, -INTEGRAL_LIMIT), INTEGRAL_LIMIT)
    cstate[S_INT + i] = integral
    u = inv_b * (-f + xdd_d - kd * rate_err - ki * integral)
    out[O_ERR + i] = e
    out[O_SURF + i] = de
    out[O_UEQ + i] = u
    out[O_USW + i] = 0.0
    out[O_KCUR + i] = 0.0
    return u


@inline_kernel
def _body_axis(i, e, de, xdd_d, f, inv_b, gains, cfg, cstate, out):  # type: ignore[no-untyped-def]
    """u of body axis ``i`` (AX_PHI..AX_PSI) on the quaternion error: the PID as PX4's cascade
    once the rate limits are on (:func:`_pid_cascade`), the other laws on their
    rate-limited surfaces (:func:`_rate_limited`)."""
    w_max, acc = cfg[C_RATE_MAX + i], cfg[C_BRAKE_ACC + i]
    if int(cfg[C_KIND]) == KIND_PID and w_max > 0.0:
        return _pid_cascade(i, e, de, xdd_d, f, inv_b, w_max, acc, gains, cfg, cstate, out)
    e, xdd_d = _rate_limited(i, e, de, xdd_d, w_max, acc, gains, cfg)
    return _axis_law(i, e, de, xdd_d, f, inv_b, gains, cfg, cstate, out)


@noalloc_kernel
def attitude_loop(phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d, ddpsi_d, x, gains, cfg,  # type: ignore[no-untyped-def]
                  cstate, out):
    """(U2, U3, U4) towards the desired attitude (Euler, rad) and its rates (rad/s) with
    the yaw acceleration ``ddpsi_d``: eq 38 with f and b of eqs 29-30 (l in b1 and b2) on
    the error C_ATT_ERR names. Euler: eq 31 on the angles and their rates, the paper's.
    Quaternion: the same laws per body axis on :func:`quaternion_attitude_error` and the
    body-rate error, f from Euler's equations in the body rates (eq 29 with p, q, r for the
    Euler rates: the rigid body that eqs 10-12 describe)."""
    ix, iy, iz = cfg[C_IX], cfg[C_IY], cfg[C_IZ]
    l = cfg[C_L]  # noqa: E741 (the paper's arm length)
    dphi, dtheta, dpsi = x[X_DPHI], x[X_DTHETA], x[X_DPSI]
    if int(cfg[C_ATT_ERR]) == ATT_QUATERNION:
        e1, e2, e3 = quaternion_attitude_error(x[X_PHI], x[X_THETA], x[X_PSI], phi_d, theta_d,
                                               psi_d)
        p, q, r = _body_rates(x[X_PHI], x[X_THETA], dphi, dtheta, dpsi)
        pd, qd, rd = _body_rates(phi_d, theta_d, dphi_d, dtheta_d, dpsi_d)
        # The yaw acceleration asked for, about the body axes (world z seen from the body).
        sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
        sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
        a1, a2, a3 = -ddpsi_d * sth, ddpsi_d * sphi * cth, ddpsi_d * cphi * cth
        u2 = _body_axis(AX_PHI, e1, p - pd, a1, q * r * (iy - iz) / ix, ix / l, gains, cfg,
                        cstate, out)
        u3 = _body_axis(AX_THETA, e2, q - qd, a2, p * r * (iz - ix) / iy, iy / l, gains, cfg,
                        cstate, out)
        u4 = _body_axis(AX_PSI, e3, r - rd, a3, p * q * (ix - iy) / iz, iz, gains, cfg,
                        cstate, out)
        return u2, u3, u4
    # Euler: f1 = dpsi dtheta a1, f2 = dphi dpsi a2, f3 = dtheta dphi a3 (eq 29).
    f1 = dpsi * dtheta * (iy - iz) / ix
    f2 = dphi * dpsi * (iz - ix) / iy
    f3 = dtheta * dphi * (ix - iy) / iz
    u2 = _axis_law(AX_PHI, x[X_PHI] - phi_d, dphi - dphi_d, 0.0, f1, ix / l, gains, cfg,
                   cstate, out)
    u3 = _axis_law(AX_THETA, x[X_THETA] - theta_d, dtheta - dtheta_d, 0.0, f2, iy / l, gains,
                   cfg, cstate, out)
    u4 = _axis_law(AX_PSI, wrap_pi(x[X_PSI] - psi_d), dpsi - dpsi_d, ddpsi_d, f3, iz, gains,
                   cfg, cstate, out)
    return u2, u3, u4


@inline_kernel
def _envelope_position_loop(x, ref, gains, cfg, cstate, out):  # type: ignore[no-untyped-def]
    """(Ux, Uy, Uz) of the position loop in the envelope: eq 38 on x, y, z (f4 = f5 = 0,
    f6 = -g, b4..6 = 1/m) with the velocity each error asks for held within C_VEL_MAX_XY
    (per axis) and C_VEL_MAX_UP / C_VEL_MAX_DN (:func:`_rate_limited`)."""
    m, g = cfg[C_M], cfg[C_G]
    ex, dex = x[X_X] - ref[R_POS], x[X_DX] - ref[R_VEL]
    ey, dey = x[X_Y] - ref[R_POS + 1], x[X_DY] - ref[R_VEL + 1]
    ez, dez = x[X_Z] - ref[R_POS + 2], x[X_DZ] - ref[R_VEL + 2]
    ex, ax = _rate_limited(AX_X, ex, dex, ref[R_ACC], cfg[C_VEL_MAX_XY], 0.0, gains, cfg)
    ey, ay = _rate_limited(AX_Y, ey, dey, ref[R_ACC + 1], cfg[C_VEL_MAX_XY], 0.0, gains, cfg)
    v_z = cfg[C_VEL_MAX_DN] if ez > 0.0 else cfg[C_VEL_MAX_UP]  # above the target: descend
    ez, az = _rate_limited(AX_Z, ez, dez, ref[R_ACC + 2], v_z, 0.0, gains, cfg)
    ux = _axis_law(AX_X, ex, dex, ax, 0.0, m, gains, cfg, cstate, out)
    uy = _axis_law(AX_Y, ey, dey, ay, 0.0, m, gains, cfg, cstate, out)
    uz = _axis_law(AX_Z, ez, dez, az, -g, m, gains, cfg, cstate, out)
    return ux, uy, uz


@inline_kernel
def _thrust_along_body_z(ux, uy, uz, x, cfg):  # type: ignore[no-untyped-def]
    """The collective as the commanded force's share along the body's thrust axis, at
    least C_THR_MIN (Lee, Leok and McClamroch, "Geometric tracking control of a quadrotor
    UAV on SE(3)", CDC 2010, eq 15: f = U . R e3): equal to |U| once the attitude is the
    desired one; while it is still turning (a recovery, upside down) the rotors do not
    push the vehicle where the thrust axis points instead."""
    sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    spsi, cpsi = math.sin(x[X_PSI]), math.cos(x[X_PSI])
    b3x = cpsi * sth * cphi + spsi * sphi  # R e3, as eqs 13-15 rotate the thrust
    b3y = spsi * sth * cphi - cpsi * sphi
    return max(cfg[C_THR_MIN], ux * b3x + uy * b3y + uz * cth * cphi)


@inline_kernel
def _limit_thrust_vector(ux, uy, uz, cfg, cstate):  # type: ignore[no-untyped-def]
    """The commanded force (N, ENU) within the envelope, vertical thrust first (PX4's
    ``PositionControl::_velocityControl``): uz within [C_THR_MIN, C_THR_MAX], then the
    horizontal force cut so the vector leans at most C_TILT_MAX and stays within C_THR_MAX.
    So uz >= C_THR_MIN > 0: the desired attitude never points the thrust down or divides by
    a vanishing thrust. The PID's integral on a limited axis keeps its last value while the
    limit holds (anti-windup by conditional integration); the sliding-mode laws' states
    (super-twisting v, integral SMC z) are left to their laws."""
    t_min, t_max = cfg[C_THR_MIN], cfg[C_THR_MAX]
    pid = int(cfg[C_KIND]) == KIND_PID
    uz_lim = min(max(uz, t_min), t_max)
    if pid and uz_lim != uz:
        cstate[S_INT + AX_Z] = cstate[S_PREV_INT + AX_Z]
    h = math.sqrt(ux * ux + uy * uy)
    h_max = min(uz_lim * math.tan(cfg[C_TILT_MAX]), math.sqrt(t_max * t_max - uz_lim * uz_lim))
    if h > h_max:
        scale = h_max / h
        ux *= scale
        uy *= scale
        if pid:
            cstate[S_INT + AX_X] = cstate[S_PREV_INT + AX_X]
            cstate[S_INT + AX_Y] = cstate[S_PREV_INT + AX_Y]
    return ux, uy, uz_lim


@noalloc_kernel
def controller_update(gains, cfg, ref, x, cstate, out):  # type: ignore[no-untyped-def]
    """One update of the full controller for state ``x`` (16, ENU) and reference ``ref`` (12).

    Position loop (eq 38 on x, y, z) gives the virtual controls Ux, Uy, Uz; eqs (23)-(24) give
    U1 and the desired roll and pitch (their derivatives taken as zero, as the paper is
    silent); the attitude loop gives U2, U3, U4 (eq 38 with f and b of eqs 29-30, l in
    b1 and b2); the mixer gives rotor speeds. Writes ``out`` (N_OUT), updates ``cstate``.
    """
    if cstate[S_STARTED] < 0.5:
        for i in range(N_AXES):
            cstate[S_K + i] = gains[G_2 + i]
            cstate[S_INT + i] = 0.0
            cstate[S_INIT + i] = 0.0
        cstate[S_STARTED] = 1.0
    m, g = cfg[C_M], cfg[C_G]
    if cfg[C_TILT_MAX] > 0.0 and int(cfg[C_KIND]) == KIND_PID:
        for i in range(AX_X, AX_Z + 1):
            cstate[S_PREV_INT + i] = cstate[S_INT + i]

    psi_d = ref[R_YAW]
    if cfg[C_TILT_MAX] > 0.0:
        ux, uy, uz = _envelope_position_loop(x, ref, gains, cfg, cstate, out)
        ux, uy, uz_lim = _limit_thrust_vector(ux, uy, uz, cfg, cstate)
        u1, phi_d, theta_d = desired_attitude(ux, uy, uz_lim, psi_d)
        if int(cfg[C_ATT_ERR]) == ATT_QUATERNION:
            u1 = _thrust_along_body_z(ux, uy, uz_lim, x, cfg)
    else:  # the paper's loop. Position loop: f4 = f5 = 0, f6 = -g, b4..6 = 1/m.
        ux = _axis_law(AX_X, x[X_X] - ref[R_POS], x[X_DX] - ref[R_VEL], ref[R_ACC], 0.0, m,
                       gains, cfg, cstate, out)
        uy = _axis_law(AX_Y, x[X_Y] - ref[R_POS + 1], x[X_DY] - ref[R_VEL + 1], ref[R_ACC + 1],
                       0.0, m, gains, cfg, cstate, out)
        uz = _axis_law(AX_Z, x[X_Z] - ref[R_POS + 2], x[X_DZ] - ref[R_VEL + 2], ref[R_ACC + 2],
                       -g, m, gains, cfg, cstate, out)
        u1, phi_d, theta_d = desired_attitude(ux, uy, uz, psi_d)

    u2, u3, u4 = attitude_loop(phi_d, theta_d, psi_d, 0.0, 0.0, ref[R_YAW_RATE],
                               ref[R_YAW_ACC], x, gains, cfg, cstate, out)

    out[O_U] = u1
    out[O_U + 1] = u2
    out[O_U + 2] = u3
    out[O_U + 3] = u4
    out[O_PHI_D] = phi_d
    out[O_THETA_D] = theta_d
    allocate(u1, u2, u3, u4, cfg, out)
