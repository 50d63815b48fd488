"""Integral sliding-mode control of one axis, scalar kernel.

Law (Utkin & Shi, "Integral sliding mode in systems operating under uncertainty
conditions", Proc. 35th IEEE CDC, 1996, eqs 3-6): the control is a nominal part u0 plus a
discontinuous part u1; the sliding variable

    s = sigma(t) - sigma(0) - integral_0^t d(sigma)/dt |_(nominal, u = u0) dtau

is zero from t = 0 (no reaching phase), and on s = 0 the axis follows the nominal closed
loop exactly whatever the matched disturbance d, |d| < k. Here, on an axis X'' = f + b u + d
with error e = X - X_d: sigma = de + lambda e (the paper's surface, eq 33), u0 the
equivalent part of the paper's law (eq 38), under which e'' = -2 lambda de - lambda^2 e, so
the nominal d(sigma)/dt = -lambda sigma; and u1 = -(k/b) sw(s) with the paper's switching
function sw(s) = sat(s/phi) with the axis's own boundary layer phi (ISMC_PHI_*; phi = 0:
sign(s)). Then ds/dt = d - k sw(s); with the boundary layer, |s| <= phi once inside it, and
the residual of s under a disturbance |d| < k is about phi |d| / k.

Discrete form, at the control period T (forward Euler on the integral z, z_0 = -sigma_0):

    sigma_k = de_k + lambda e_k
    s_k = sigma_k + z_k,  then with phi > 0: s_k, z_k <- clip(s_k, -phi, phi), s_k - sigma_k
    u_k = u0_k - (k/b) sw(s_k)
    z_{k+1} = z_k + T lambda sigma_k

The clip is the integral's anti-windup (ours): when the rotors saturate (the hover step's
start) or the reference jumps, the axis cannot follow the nominal loop and z would integrate
the mismatch without bound, holding s outside the layer and the full -k/b push on long
after; re-anchoring z keeps s on the layer's edge instead, which changes nothing while
|s| <= phi (u_k is the same in that tick either way). It is Utkin & Shi's re-initialisation
z = -sigma + s at the tick the layer is left.
"""

from __future__ import annotations

from common.jit import inline_kernel
from fc.core.smc import SW_SAT, SW_SIGN, switching


@inline_kernel
def ismc_axis(e, de, z, xdd_d, f, inv_b, lam, k, phi, dt):  # type: ignore[no-untyped-def]
    """One tick of the integral SMC with integral state ``z``, boundary layer ``phi`` (0:
    sign). Returns (s, u0, u1, z_next)."""
    sigma = de + lam * e
    s = sigma + z
    if phi > 0.0:  # anti-windup: outside the layer z is re-anchored so that |s| = phi
        if s > phi:
            z = phi - sigma
            s = phi
        elif s < -phi:
            z = -phi - sigma
            s = -phi
    u0 = inv_b * (-f + xdd_d - 2.0 * lam * de - lam * lam * e)
    u1 = -inv_b * k * switching(s, SW_SAT if phi > 0.0 else SW_SIGN, phi)
    return s, u0, u1, z + dt * lam * sigma
