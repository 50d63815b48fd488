"""The attitude and rate path: the SMC's attitude loop (eq 38 on roll, pitch, yaw, the same
law and gains as ``fc.core.control``) flown from an external attitude or body-rate setpoint
with a collective thrust, bypassing the position loop (offboard SET_ATTITUDE_TARGET).

- Attitude: the desired Euler angles (tilt-limited) with the rates given as feed-forward.
- Rates: the desired body rates are integrated into the attitude reference (the
  "rate-integrating" form of a rate loop for a second-order surface controller: the SMC's
  surface s = de + lambda e then tracks the rate, with e the integrated attitude error), so
  the same law, gains and mixer fly both.
- Thrust: a normalised thrust t in 0..1 is the collective U1 = t m g / MPC_THR_HOVER, so the
  vehicle hovers at t = MPC_THR_HOVER, as PX4's normalised thrust with its hover estimate.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common.frames import body_rates_to_euler_rates
from common.jit import noalloc_kernel
from common.state_layout import X_EULER
from fc.core.control import (
    AX_X,
    N_AXES,
    O_ERR,
    O_PHI_D,
    O_THETA_D,
    O_U,
    allocate,
    attitude_loop,
)
from fc.core.shaping import wrap_pi as wrap_pi_open

FloatArray = npt.NDArray[np.float64]

SLEW_RADPS = math.radians(90.0)
"""How fast a commanded roll or pitch step is slewed to (an attitude reference that jumps
would make the attitude loop overshoot the tilt limit)."""
PITCH_MAX_RAD = math.radians(85.0)
"""The largest pitch the attitude reference takes (the Euler-rate map's singularity is 90)."""
BRAKE_PER_S = 4.0
"""Rate path: the lean rate is at most this times the room left to the tilt limit, 1/s."""

# Attitude reference array (7): desired Euler angles, their rates (ENU, rad, rad/s), U1 (N).
A_PHI, A_THETA, A_PSI, A_DPHI, A_DTHETA, A_DPSI, A_U1 = 0, 1, 2, 3, 4, 5, 6
N_ATT = 7
A_EULER = slice(A_PHI, A_PSI + 1)


@noalloc_kernel
def attitude_update(gains, cfg, att, x, cstate, out):  # type: ignore[no-untyped-def]
    """One update of the attitude loop and mixer for state ``x`` and attitude reference
    ``att`` (N_ATT); writes ``out`` (``fc.core.control`` layout; the position-axis entries
    zero), updates ``cstate``."""
    for i in range(AX_X, N_AXES):  # the position axes
        out[O_ERR + i] = 0.0
    u2, u3, u4 = attitude_loop(att[A_PHI], att[A_THETA], att[A_PSI], att[A_DPHI],
                               att[A_DTHETA], att[A_DPSI], 0.0, x, gains, cfg, cstate, out)
    u1 = att[A_U1]
    out[O_U] = u1
    out[O_U + 1] = u2
    out[O_U + 2] = u3
    out[O_U + 3] = u4
    out[O_PHI_D] = att[A_PHI]
    out[O_THETA_D] = att[A_THETA]
    allocate(u1, u2, u3, u4, cfg, out)


def _tilt(phi: float, theta: float) -> float:
    return math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta))))


def limit_tilt(phi: float, theta: float, tilt_max_rad: float) -> tuple[float, float]:
    """Roll and pitch (wrapped) scaled down together so the tilt acos(cos phi cos theta) is at
    most ``tilt_max_rad`` (0: no limit); the scale found by bisection, always on the safe side."""
    phi, theta = wrap_pi_open(phi), wrap_pi_open(theta)
    if tilt_max_rad <= 0.0 or _tilt(phi, theta) <= tilt_max_rad:
        return phi, theta
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _tilt(mid * phi, mid * theta) > tilt_max_rad:
            hi = mid
        else:
            lo = mid
    return phi * lo, theta * lo


class AttitudeTarget:
    """The attitude reference an offboard SET_ATTITUDE_TARGET flies, one :meth:`step` a tick."""

    __slots__ = ("att", "euler", "rates_flu", "thrust", "rates_only", "active")

    def __init__(self) -> None:
        self.att = np.zeros(N_ATT)
        self.euler: tuple[float, float, float] | None = None
        self.rates_flu = (0.0, 0.0, 0.0)
        self.thrust = 0.0
        self.rates_only = False
        self.active = False  # False: the next setpoint starts from the vehicle's attitude

    def set(self, euler_enu: tuple[float, float, float] | None,
            rates_flu: tuple[float, float, float], thrust: float, x: FloatArray) -> None:
        """A new setpoint; entering the rate path starts the integrated attitude at ``x``'s."""
        if not self.active or (euler_enu is None and not self.rates_only):
            self.att[A_EULER] = x[X_EULER]
        self.active = True
        self.rates_only = euler_enu is None
        self.euler = euler_enu
        self.rates_flu = rates_flu
        self.thrust = thrust

    def step(self, dt_s: float, tilt_max_rad: float, weight_n: float,
             thr_hover: float) -> FloatArray:
        """The attitude reference (N_ATT) for this tick."""
        a = self.att
        if self.euler is None:
            phi, theta = float(a[A_PHI]), float(a[A_THETA])
        else:
            phi, theta = limit_tilt(self.euler[0], self.euler[1], tilt_max_rad)
        # The Euler-rate map is singular at a pitch of 90 deg: stay short of it (tilt limit off).
        theta = min(max(theta, -PITCH_MAX_RAD), PITCH_MAX_RAD)
        dphi, dtheta, dpsi = body_rates_to_euler_rates(phi, theta, *self.rates_flu)
        if self.euler is None:
            if tilt_max_rad > 0.0 and phi * dphi + theta * dtheta > 0.0:
                # Leaning further: brake the lean rate before the tilt limit.
                room = tilt_max_rad - _tilt(phi, theta)
                speed = math.hypot(dphi, dtheta)
                s = min(1.0, max(0.0, BRAKE_PER_S * room) / speed)
                dphi, dtheta = dphi * s, dtheta * s
            phi, theta = phi + dphi * dt_s, theta + dtheta * dt_s
            a[A_PSI] = wrap_pi_open(float(a[A_PSI]) + dpsi * dt_s)
        else:
            a[A_PSI] = self.euler[2]
        lim_phi, lim_theta = limit_tilt(phi, theta, tilt_max_rad)
        if (lim_phi, lim_theta) != (phi, theta):
            dphi = dtheta = 0.0  # at the limit: no rate feed-forward beyond it
        if self.euler is not None:  # an attitude step is slewed, not jumped to
            step = SLEW_RADPS * dt_s
            d_phi = min(max(lim_phi - a[A_PHI], -step), step)
            d_theta = min(max(lim_theta - a[A_THETA], -step), step)
            lim_phi, lim_theta = a[A_PHI] + d_phi, a[A_THETA] + d_theta
            if dt_s > 0.0:
                dphi, dtheta = dphi + d_phi / dt_s, dtheta + d_theta / dt_s
        a[A_PHI], a[A_THETA] = lim_phi, lim_theta
        a[A_DPHI], a[A_DTHETA], a[A_DPSI] = dphi, dtheta, dpsi
        a[A_U1] = self.thrust * weight_n / thr_hover
        return a
