"""Setpoint shaping: an external position / velocity / yaw target turned, tick by tick, into a
reference the vehicle can follow (position, velocity, acceleration feed-forward, yaw, yaw
rate), in the controller's reference layout (``fc.core.control`` R_* offsets).

What is chosen, and why: a cascade of saturated proportional laws, each level bounded by the
square-root ("bang-bang braking") curve of the level below, as in PX4's ``PositionSmoothing``
and ``VelocitySmoothing`` (PX4-Autopilot ``src/lib/motion_planning``; the jerk-limited,
time-optimal idea of Kroeger and Wahl, "Online trajectory generation", IEEE T-RO 26(1), 2010):

- desired velocity  v_d = v_ff + dir(e_p) min(V, sqrt(2 a_b |e_p|), K_p |e_p|)
  (horizontal as a vector, vertical as a scalar, with separate up/down speeds);
- desired acceleration  a_d = dir(e_v) min(A, sqrt(2 J |e_v|), K_v |e_v|), e_v = v_d - v;
- the acceleration moves towards a_d by at most J dt per tick (the jerk limit);
- velocity and position integrate it; the speed is finally held within V.

The square-root bounds make each level brake in time for the next: a_b = A/2 leaves half the
acceleration for the jerk-limited onset, so a step of any size arrives without overshoot of
the speed limits. Unlike PX4's full jerk-limited trajectory this does not compute a time-
optimal profile; it is a per-tick law of a few scalar operations, which is what a per-tick
controller reference needs. Yaw: the error wrapped to (-pi, pi], a rate ``K_yaw e`` bounded
by the yaw-rate limit (MPC_YAWRAUTO_MAX) plus any yaw-rate feed-forward.

Pure: no I/O, no clock; plain floats (no numba: one call per control tick).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fc.core.control import (
    R_ACC,
    R_ACC_ENU,
    R_POS,
    R_POS_ENU,
    R_VEL,
    R_VEL_ENU,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
)

FloatArray = npt.NDArray[np.float64]

K_POS = 0.5
"""Position gain of the linear region near the target, 1/s."""
K_VEL = 2.0
"""Velocity gain of the linear region, 1/s (with K_POS: critically damped, (s + 1)^2)."""
K_YAW = 2.0
"""Yaw gain of the linear region, 1/s."""
TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """``a`` wrapped to (-pi, pi]."""
    r = math.remainder(a, TWO_PI)  # [-pi, pi]
    return math.pi if r <= -math.pi else r


@dataclass(frozen=True, slots=True)
class ShapingLimits:
    """The envelope a shaped reference stays within (PX4's MPC_* parameters, SI units)."""

    xy_vel_max_mps: float = 12.0
    z_vel_up_mps: float = 3.0
    z_vel_dn_mps: float = 1.5
    acc_hor_mps2: float = 3.0
    acc_up_mps2: float = 4.0
    acc_dn_mps2: float = 3.0
    jerk_mps3: float = 4.0
    yaw_rate_max_radps: float = math.radians(45.0)

    def __post_init__(self) -> None:
        for name in self.__slots__:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"shaping limit {name} = {v!r}: must be finite and > 0")


EMERGENCY_FACTOR = 1.3
"""PX4 FlightTaskAuto::_checkEmergencyBraking: faster than this times MPC_XY_VEL_MAX
(horizontal), MPC_Z_VEL_MAX_UP or MPC_Z_VEL_MAX_DN, a plan or a shaped target brakes to a
stop first..."""
EMERGENCY_ACC_MPS2 = 9.80665
"""...at 1 g on every axis and a jerk of 9.80665 m/s^3 (FlightTaskAuto::_updateTrajConstraints:
"allow 1g of acceleration in 1s on all axes for fast braking")..."""
EMERGENCY_STOPPED_MPS = 0.01
"""...until below this on every axis ("the vehicle has come to a full stop")."""


def emergency_limits(v0: Sequence[float] | FloatArray, lim: ShapingLimits) -> ShapingLimits | None:
    """The limits a stop from ``v0`` (ENU m/s) may use when it is far beyond the speed
    limits (PX4's emergency braking), else None. Never below the limits in force."""
    vz = float(v0[2])
    if math.hypot(v0[0], v0[1]) <= EMERGENCY_FACTOR * lim.xy_vel_max_mps and \
            -EMERGENCY_FACTOR * lim.z_vel_dn_mps <= vz <= EMERGENCY_FACTOR * lim.z_vel_up_mps:
        return None
    g = EMERGENCY_ACC_MPS2
    return dataclasses.replace(lim, acc_hor_mps2=max(g, lim.acc_hor_mps2),
                               acc_up_mps2=max(g, lim.acc_up_mps2),
                               acc_dn_mps2=max(g, lim.acc_dn_mps2),
                               jerk_mps3=max(g, lim.jerk_mps3))


BRAKE_JERK_S = 0.375
"""The braking acceleration of the position level at most this times the jerk limit (s)."""


def _toward(err: float, vmax: float, acc: float, gain: float) -> float:
    """The magnitude of a saturated, square-root-braked correction of ``err`` (>= 0)."""
    return min(vmax, math.sqrt(2.0 * acc * err), gain * err)


def _speed_to_stop(dist: float, vmax: float, acc: float, jerk: float) -> float:
    """The speed from which ``dist`` (>= 0) suffices to stop, braking at ``acc`` reached
    with ``jerk``: v^2 / 2a + v a / 2j = dist solved for v (the trapezoidal-acceleration
    stopping distance), within ``vmax`` and the linear law K_POS dist."""
    # The cascade below (velocity loop, then the jerk limit) lags the braking it is asked
    # for; with a small jerk against the acceleration the position overshot by metres
    # (J 1.5 m/s^3, A 6.5 m/s^2). Braking no harder than BRAKE_JERK_S * J keeps every
    # combination of the parameters' bounds within 2 cm (tests/unit/test_shaping.py), and
    # leaves PX4's defaults (A/2 = 1.5, J = 4) as they were.
    acc = min(acc, BRAKE_JERK_S * jerk)
    lag = acc / (2.0 * jerk)
    v = acc * (math.sqrt(lag * lag + 2.0 * dist / acc) - lag)
    return min(vmax, v, K_POS * dist)


class Shaper:
    """The shaped reference's state (ENU position, velocity, acceleration; yaw, yaw rate)
    and one :meth:`step` per control tick. ``braking``: PX4's emergency braking in force
    (its limits), from a state far beyond the speed limits, until stopped."""

    __slots__ = ("lim", "pos", "vel", "acc", "yaw", "yaw_rate", "braking")

    def __init__(self, limits: ShapingLimits | None = None) -> None:
        self.lim = limits or ShapingLimits()
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.braking: ShapingLimits | None = None

    def reset(self, ref: FloatArray) -> None:
        """Start from reference ``ref`` (the layout of ``fc.core.control``), so the shaped
        reference continues the one flown until now. The velocity is kept whatever it is (a
        cut would be a step): beyond the limits it brakes to them, and beyond 1.3 times them
        to a stop at 1 g first (PX4's emergency braking, :func:`emergency_limits`)."""
        self.pos = [float(v) for v in ref[R_POS_ENU]]
        self.vel = [float(v) for v in ref[R_VEL_ENU]]
        self.acc = [float(v) for v in ref[R_ACC_ENU]]
        self.yaw = wrap_pi(float(ref[R_YAW]))
        self.yaw_rate = float(ref[R_YAW_RATE])
        self.braking = emergency_limits(self.vel, self.lim)
        lim = self.braking or self.lim
        self.acc[2] = min(max(self.acc[2], -lim.acc_dn_mps2), lim.acc_up_mps2)
        h = math.hypot(self.acc[0], self.acc[1])
        if h > lim.acc_hor_mps2:
            self.acc[0] *= lim.acc_hor_mps2 / h
            self.acc[1] *= lim.acc_hor_mps2 / h
        rmax = self.lim.yaw_rate_max_radps
        self.yaw_rate = min(max(self.yaw_rate, -rmax), rmax)

    def _clamp_velocity(self, h_was: float, vz_was: float) -> None:
        """The speed within the limits, or, beyond them, no faster than it was (``h_was``
        horizontal, ``vz_was`` vertical, m/s) before this tick: it brakes, never steps."""
        lim = self.lim
        v = self.vel
        h = math.hypot(v[0], v[1])
        # A speed clamped last tick reads back up to an ulp above the limit: not "beyond".
        h_max = h_was if h_was > lim.xy_vel_max_mps * (1.0 + 1e-9) else lim.xy_vel_max_mps
        if h > h_max:
            v[0] *= h_max / h
            v[1] *= h_max / h
        v[2] = min(max(v[2], min(-lim.z_vel_dn_mps, vz_was)), max(lim.z_vel_up_mps, vz_was))

    def step(self, dt_s: float, pos_t: FloatArray | None, vel_ff: FloatArray | None,
             yaw_t: float, yaw_rate_ff: float, ref: FloatArray,
             xy_speed_mps: float = math.inf, acc_ff: FloatArray | None = None) -> None:
        """Advance by ``dt_s`` towards position ``pos_t`` (ENU m; None: velocity control)
        with velocity ``vel_ff`` (ENU m/s: the feed-forward with a position, the target
        without one; None: zero), yaw ``yaw_t`` (ENU rad; NaN: none, turn at the rate) and
        yaw rate ``yaw_rate_ff`` (rad/s); writes the reference into ``ref``.
        ``xy_speed_mps``: a lower horizontal speed for this target (a goto's speed);
        ``acc_ff``: an acceleration feed-forward (ENU m/s^2), added within the limits.
        Emergency braking (far beyond the speed limits) stops first, whatever the target."""
        if self.braking is None:  # PX4 checks every update (a limit lowered in flight too)
            self.braking = emergency_limits(self.vel, self.lim)
        if self.braking is not None:
            self._accelerate(dt_s, (0.0, 0.0, 0.0), self.braking, None)
            if max(abs(v) for v in self.vel) < EMERGENCY_STOPPED_MPS:
                self.braking = None
        else:
            vxy = min(self.lim.xy_vel_max_mps, xy_speed_mps)
            self._accelerate(dt_s, self._desired_velocity(pos_t, vel_ff, vxy), self.lim,
                             acc_ff)
        self._turn(dt_s, yaw_t, yaw_rate_ff)
        p, v, a = self.pos, self.vel, self.acc
        ref[R_POS], ref[R_POS + 1], ref[R_POS + 2] = p
        ref[R_VEL], ref[R_VEL + 1], ref[R_VEL + 2] = v
        ref[R_ACC], ref[R_ACC + 1], ref[R_ACC + 2] = a
        ref[R_YAW] = self.yaw
        ref[R_YAW_RATE] = self.yaw_rate
        ref[R_YAW_ACC] = 0.0

    def _desired_velocity(self, pos_t: FloatArray | None, vel_ff: FloatArray | None,
                          vxy: float) -> tuple[float, float, float]:
        """The velocity wanted (ENU m/s): the feed-forward plus the braked approach to
        ``pos_t``, within ``vxy`` horizontally and the vertical limits."""
        lim = self.lim
        p = self.pos
        vdx, vdy, vdz = (0.0, 0.0, 0.0) if vel_ff is None else (
            float(vel_ff[0]), float(vel_ff[1]), float(vel_ff[2]))
        if pos_t is not None:
            ex, ey, ez = float(pos_t[0]) - p[0], float(pos_t[1]) - p[1], float(pos_t[2]) - p[2]
            eh = math.hypot(ex, ey)
            if eh > 0.0:
                s = _speed_to_stop(eh, vxy, 0.5 * lim.acc_hor_mps2, lim.jerk_mps3) / eh
                vdx += s * ex
                vdy += s * ey
            if ez > 0.0:
                vdz += _speed_to_stop(ez, lim.z_vel_up_mps, 0.5 * lim.acc_dn_mps2, lim.jerk_mps3)
            elif ez < 0.0:
                vdz -= _speed_to_stop(-ez, lim.z_vel_dn_mps, 0.5 * lim.acc_up_mps2,
                                      lim.jerk_mps3)
        h = math.hypot(vdx, vdy)
        if h > vxy:
            vdx *= vxy / h
            vdy *= vxy / h
        vdz = min(max(vdz, -lim.z_vel_dn_mps), lim.z_vel_up_mps)
        return vdx, vdy, vdz

    def _accelerate(self, dt_s: float, vel_d: tuple[float, float, float],
                    lim: ShapingLimits, acc_ff: FloatArray | None) -> None:
        """One tick towards velocity ``vel_d``: the acceleration braked so the jerk limit can
        bring it to zero in time, moved by at most J dt, integrated (``lim``'s bounds)."""
        jerk = lim.jerk_mps3
        p, v, a = self.pos, self.vel, self.acc
        dvx, dvy, dvz = vel_d[0] - v[0], vel_d[1] - v[1], vel_d[2] - v[2]
        adx = ady = adz = 0.0
        dh = math.hypot(dvx, dvy)
        if dh > 0.0:
            s = _toward(dh, lim.acc_hor_mps2, 0.5 * jerk, K_VEL) / dh
            adx, ady = s * dvx, s * dvy
        if dvz > 0.0:
            adz = _toward(dvz, lim.acc_up_mps2, 0.5 * jerk, K_VEL)
        elif dvz < 0.0:
            adz = -_toward(-dvz, lim.acc_dn_mps2, 0.5 * jerk, K_VEL)
        if acc_ff is not None:
            adx, ady, adz = adx + float(acc_ff[0]), ady + float(acc_ff[1]), adz + float(acc_ff[2])
            dh = math.hypot(adx, ady)
            if dh > lim.acc_hor_mps2:
                adx, ady = adx * lim.acc_hor_mps2 / dh, ady * lim.acc_hor_mps2 / dh
            adz = min(max(adz, -lim.acc_dn_mps2), lim.acc_up_mps2)
        # Jerk limit: the acceleration moves towards the desired one by at most J dt.
        jx, jy, jz = adx - a[0], ady - a[1], adz - a[2]
        jn = math.sqrt(jx * jx + jy * jy + jz * jz)
        step_max = jerk * dt_s
        if jn > step_max:
            jx, jy, jz = jx * step_max / jn, jy * step_max / jn, jz * step_max / jn
        a[0] += jx
        a[1] += jy
        a[2] += jz
        h_was, vz_was = math.hypot(v[0], v[1]), v[2]
        for i in range(3):
            p[i] += dt_s * (v[i] + 0.5 * dt_s * a[i])
            v[i] += dt_s * a[i]
        self._clamp_velocity(h_was, vz_was)

    def _turn(self, dt_s: float, yaw_t: float, yaw_rate_ff: float) -> None:
        """One tick of yaw towards ``yaw_t`` (NaN: none) with the rate ``yaw_rate_ff``."""
        rmax = self.lim.yaw_rate_max_radps
        rate = yaw_rate_ff
        if math.isfinite(yaw_t):
            e = wrap_pi(yaw_t - self.yaw)
            rate += math.copysign(min(rmax, K_YAW * abs(e)), e)
        rate = min(max(rate, -rmax), rmax)
        self.yaw_rate = rate
        self.yaw = wrap_pi(self.yaw + rate * dt_s)
