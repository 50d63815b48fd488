"""When a simulated flight ends as a crash, and the vehicle the crash leaves (the plant lives on).

The model (sim_plant.dynamics) is the paper's rigid body in free air above a ground that
holds it up: it knows nothing of a quadrotor that tumbles, hits the ground or flies where
its drag terms mean nothing. A state step that leaves that envelope ends the flight as a
crash, decided after every state step (:func:`advance_checked`) from the states before and
after it, in this order:

- ``CRASH_NONFINITE``: a state that is not finite (a diverging controller, or a test's
  injection, ``quad-plant --inject-nan-at-s``).
- ``CRASH_TILT``: on the paper's model, tilt past 90 deg, the body's up axis below the horizon
  (cos(phi) cos(theta) < 0, the R33 entry of the ZYX rotation), where its Euler-angle
  accelerations mean nothing. The rigid body (SIM_RIGID_BODY 1) flies on upside down;
  ``CRASH_TIPPED``: it reaches the ground leaning past 60 deg.
- ``CRASH_IMPACT``: the ground reached faster than ``CRASH_IMPACT_MPS`` (the drop from half
  a metre): the model's ground stops any fall dead, a real airframe breaks.
- ``CRASH_RATE``: a body rate past ``CRASH_RATE_RADPS`` (2000 deg/s, the full scale of the
  MEMS gyros flight controllers carry: beyond it no real FC knows its attitude).
- ``CRASH_SPEED``: faster than ``CRASH_SPEED_MPS``: the model's drag is linear and small,
  and says nothing of a vehicle faster than any multicopter of its class flies.

After a crash the plant (sim_plant.plant) holds :func:`crashed_state`: at rest and level on
the ground below the last state reported before the crash, yaw kept, rotors stopped; the
model has no fall or impact to simulate, so the vehicle is put down there at once. The
rotor commands are ignored until the FC has disarmed and armed again; then the vehicle
flies again from where it lies.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common.airframe import P_RIGID_BODY
from common.jit import kernel, noalloc_kernel
from common.state_layout import (
    N_STATE,
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_PHI,
    X_PSI,
    X_THETA,
    X_VEL,
    X_X,
    X_Y,
    X_Z,
)
from sim_plant.dynamics import body_rates, rk4_advance
from sim_plant.params import initial_state

FloatArray = npt.NDArray[np.float64]

CRASH_NONE, CRASH_NONFINITE, CRASH_TILT, CRASH_IMPACT, CRASH_RATE, CRASH_SPEED, CRASH_TIPPED = \
    range(7)
TIPPED_TILT_RAD = math.radians(60.0)
"""The rigid body (SIM_RIGID_BODY 1) crashes on tilt only on the ground: reaching it leaning
past this (a quadrotor's arms then strike the ground)."""
CRASH_IMPACT_MPS = 3.0
CRASH_RATE_RADPS = 35.0
CRASH_SPEED_MPS = 50.0


@kernel
def crash_code(x_prev, x, rigid_body=False):  # type: ignore[no-untyped-def]
    """Why the step from ``x_prev`` to the finite state ``x`` (sim_plant.params X_* layout)
    ends the flight: one of the ``CRASH_*`` codes, ``CRASH_NONE`` while it flies on. The
    paper's model (``rigid_body`` False) is invalid past 90 deg of tilt (CRASH_TILT); the
    rigid body flies any attitude and crashes on one only reaching the ground
    (CRASH_TIPPED). The body rates are those of the Euler rates (eq 6)."""
    sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    dphi, dtheta, dpsi = x[X_DPHI], x[X_DTHETA], x[X_DPSI]
    p = dphi - dpsi * sth  # body rates from Euler rates (eq 6, as the dynamics do)
    q = dtheta * cphi + dpsi * sphi * cth
    r = -dtheta * sphi + dpsi * cphi * cth
    return crash_code_at_rate(x_prev, x, rigid_body, max(abs(p), abs(q), abs(r)))


@kernel
def crash_code_at_rate(x_prev, x, rigid_body, rate_radps):  # type: ignore[no-untyped-def]
    """:func:`crash_code` with the largest body rate ``rate_radps`` (rad/s) given: the rigid
    body's own, which at 90 deg of pitch its Euler rates do not carry."""
    if not rigid_body and math.cos(x[X_PHI]) * math.cos(x[X_THETA]) < 0.0:
        return CRASH_TILT
    if rigid_body and x[X_Z] <= 0.0 and \
            math.cos(x_prev[X_PHI]) * math.cos(x_prev[X_THETA]) < math.cos(TIPPED_TILT_RAD):
        return CRASH_TIPPED
    if x[X_Z] <= 0.0 and x_prev[X_DZ] < -CRASH_IMPACT_MPS:
        return CRASH_IMPACT
    if rate_radps > CRASH_RATE_RADPS:
        return CRASH_RATE
    speed2 = x[X_DX] * x[X_DX] + x[X_DY] * x[X_DY] + x[X_DZ] * x[X_DZ]
    if speed2 > CRASH_SPEED_MPS * CRASH_SPEED_MPS:
        return CRASH_SPEED
    return CRASH_NONE


@noalloc_kernel
def advance_checked(x, x_prev, omega_cmd, t0_s, n, dt_s, p, dist, work):  # type: ignore[no-untyped-def]
    """``x_prev`` := ``x``, then :func:`sim_plant.dynamics.rk4_advance` of ``x`` (``n``
    steps of ``dt_s`` from ``t0_s``, the command held); returns the step's ``CRASH_*``
    code (one call from Python per state step, as before). The rigid body is judged on the
    body rates it integrates (sim_plant.dynamics.body_rates), the paper's model on eq 6."""
    for i in range(N_STATE):
        x_prev[i] = x[i]
    if not rk4_advance(x, omega_cmd, t0_s, n, dt_s, p, dist, work):
        return CRASH_NONFINITE
    if p[P_RIGID_BODY] > 0.5:
        pr, qr, rr = body_rates(x, work)
        return crash_code_at_rate(x_prev, x, True, max(abs(pr), abs(qr), abs(rr)))
    return crash_code(x_prev, x, False)


def crash_reason(code: int, x_prev: FloatArray, x: FloatArray) -> str:
    """The crash ``code`` of the step from ``x_prev`` to ``x`` in words, with the value that
    ended the flight and its limit (at most 43 characters: it travels in a STATUSTEXT)."""
    if code == CRASH_NONFINITE:
        return "state not finite"
    if code == CRASH_TILT:
        up_z = math.cos(x[X_PHI]) * math.cos(x[X_THETA])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
        return f"tilt {tilt:.0f} deg past 90 deg"
    if code == CRASH_TIPPED:
        up_z = math.cos(x_prev[X_PHI]) * math.cos(x_prev[X_THETA])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, up_z))))
        return f"tipped over on the ground at {tilt:.0f} deg"
    if code == CRASH_IMPACT:
        return f"hit the ground at {-x_prev[X_DZ]:.1f} m/s (> {CRASH_IMPACT_MPS:g})"
    if code == CRASH_RATE:
        sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
        sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
        rates = (x[X_DPHI] - x[X_DPSI] * sth, x[X_DTHETA] * cphi + x[X_DPSI] * sphi * cth,
                 -x[X_DTHETA] * sphi + x[X_DPSI] * cphi * cth)
        return f"body rate {max(map(abs, rates)):.0f} rad/s (> {CRASH_RATE_RADPS:g})"
    if code == CRASH_SPEED:
        return f"speed {math.sqrt(float(x[X_VEL] @ x[X_VEL])):.0f} m/s (> {CRASH_SPEED_MPS:g})"
    raise ValueError(f"crash code {code!r}: not a crash")


def crashed_state(x_prev: FloatArray) -> FloatArray:
    """The vehicle after a crash: at rest and level on the ground below ``x_prev`` (the last
    state reported before it), yaw kept, rotors stopped."""
    return initial_state((float(x_prev[X_X]), float(x_prev[X_Y]), 0.0), float(x_prev[X_PSI]))
