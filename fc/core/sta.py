"""Super-twisting sliding-mode control of one axis (a second-order sliding mode), scalar
kernels.

Law (Levant, "Sliding order and sliding accuracy in sliding mode control", Int. J. Control
58(6), 1993; Shtessel, Edwards, Fridman & Levant, "Sliding Mode Control and Observation",
Birkhaeuser 2014, ch. 4, eqs 4.1-4.3): on the paper's surface s = de + lambda e (eq 33) of an
axis X'' = f + b u + d,

    u = u_eq + (1/b) (-k1 |s|^(1/2) sign(s) + v),    dv/dt = -k2 sign(s),

with u_eq the equivalent part of the paper's law (eq 38, ``fc.core.smc.smc_axis``), so that
ds/dt = -lambda s - k1 |s|^(1/2) sign(s) + v + d. The control is continuous (the
discontinuity sits under the integral v), v converges to -d in finite time, and s and ds/dt
reach zero in finite time for |dd/dt| <= L with, for example, k2 > L and k1 >= 1.5 sqrt(L)
(Shtessel et al. 2014, section 4.2; Moreno & Osorio's Lyapunov conditions are weaker).

Discrete form, at the control period T (forward Euler on v, zero-order hold on u):

    s_k = de_k + lambda e_k
    u_k = u_eq,k + (1/b) (-k1 sqrt(|s_k|) sign(s_k) + v_k)
    v_{k+1} = v_k - T k2 sign(s_k)

Its accuracy (the chattering order) is second order in T: |s| = O(T^2) and |ds/dt| = O(T)
(Levant 1993, theorem 3), against |s| = O(T) for the first-order SMC with sign(s).
"""

from __future__ import annotations

import math

from common.jit import inline_kernel


@inline_kernel
def sign(s):  # type: ignore[no-untyped-def]
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@inline_kernel
def sta_axis(e, de, v, xdd_d, f, inv_b, lam, k1, k2, dt):  # type: ignore[no-untyped-def]
    """One tick of the super-twisting law. Returns (s, u_eq, u_sw, v_next), u = u_eq + u_sw."""
    s = de + lam * e
    u_eq = inv_b * (-f + xdd_d - 2.0 * lam * de - lam * lam * e)
    sg = sign(s)
    u_sw = inv_b * (-k1 * math.sqrt(abs(s)) * sg + v)
    return s, u_eq, u_sw, v - dt * k2 * sg
