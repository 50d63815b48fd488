"""The cascaded PID baseline, one axis at a time, for the paper's PID comparison on our plant.

u/b = xdd_d - f - kp e - ki int(e) - kd de, with the integral clamped (anti-windup); the same
position-to-attitude mapping and mixer as the SMC follow it (fc.core.control).
"""

from __future__ import annotations

from common.jit import inline_kernel

INTEGRAL_LIMIT = 2.0
"""Clamp of each integral state (m s or rad s): keeps a saturated start from winding up."""


@inline_kernel
def pid_axis(e, de, integral, xdd_d, f, inv_b, kp, ki, kd, dt):  # type: ignore[no-untyped-def]
    """Returns (u, new_integral); the integral advances by e dt (forward Euler)."""
    integral = integral + e * dt
    if integral > INTEGRAL_LIMIT:
        integral = INTEGRAL_LIMIT
    elif integral < -INTEGRAL_LIMIT:
        integral = -INTEGRAL_LIMIT
    u = inv_b * (-f + xdd_d - kp * e - ki * integral - kd * de)
    return u, integral
