"""The physical reference for the ISE: what the fastest reach the vehicle can make scores.

Per scenario and axis (yaw, x, y, z), the ISE of a time-optimal (bang-bang) tracker of the
axis's double integrator, e'' = a - r'' - d, with the acceleration a bounded by what the
rotors and the tilt allow (Pontryagin's minimum principle: the minimum-time control of a
double integrator with a bounded input is bang-bang with one switch on the switching curve;
Bryson & Ho, "Applied Optimal Control", 1975, section 7.3). A controller's ISE divided by it
reads as "how many times what is physically possible".

Bounds (the plant's own parameters, sim_plant.params.QuadParams):

- z: total thrust in [0, 4 b omega_max^2] (rotors clipped to [0, omega_max], as the mixer and
  the plant do), so a_z in [-g, 4 b omega_max^2 / m - g];
- x, y: the thrust tilted by at most ``tilt_max_rad`` while holding altitude, so
  |a_h| <= min(g tan(tilt), sqrt(T_max^2 / m^2 - g^2));
- yaw: the drag torque with hover thrust kept, |U4| <= 4 d min(omega_h^2, omega_max^2 -
  omega_h^2) (two rotors up, two down), over I_z.

Assumptions, each of which makes the reference a lower bound (optimistic): every axis gets
the whole bound at once (x, y and z do not share the thrust); attitude and rotor speed change
instantly (no rotational dynamics, no motor lag); the disturbance d(t) is known exactly and
cancelled (it only shifts the bounds); the aerodynamic drag -K v is ignored. Roll and pitch
have no reference of their own (their desired angles are the controller's), so none here.

The tracker runs at ``dt_s`` (default 0.1 ms) with exact double-integrator steps and the ISE
integrated exactly over each step; for a step from rest it matches the closed form of
:func:`step_ise` (rest-to-rest bang-bang with asymmetric bounds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from common.airframe import QuadParams
from common.jit import kernel
from fc.core.control import N_REF, R_ACC, R_POS, R_YAW, R_YAW_ACC, R_YAW_RATE
from fc.core.guidance import reference_at
from groundstation.tuning.metrics import AXIS_NAMES, M_ISE
from groundstation.tuning.scenarios import Scenario
from sim_plant.dynamics import disturbance_scale

FloatArray = npt.NDArray[np.float64]

TILT_MAX_RAD = 1.5
"""Default tilt bound: the rollout's divergence limit on |phi|, |theta| (a run leaning further
is aborted), so the reference leans as far as any scored flight can."""
REFERENCE_AXES = ("yaw", "x", "y", "z")


@dataclass(frozen=True)
class Bounds:
    """Acceleration bounds per axis (lo < 0 < hi), m/s^2 (x, y, z) and rad/s^2 (yaw)."""

    lo: tuple[float, float, float, float]
    hi: tuple[float, float, float, float]


def acceleration_bounds(plant: QuadParams | None = None,
                        tilt_max_rad: float = TILT_MAX_RAD) -> Bounds:
    """The bounds above for ``plant`` (yaw, x, y, z)."""
    if not (0.0 < tilt_max_rad < 0.5 * math.pi):
        raise ValueError(f"tilt bound {tilt_max_rad!r} rad: expected 0 < tilt < pi/2")
    p = plant or QuadParams()
    g, m = p.g_mps2, p.mass_kg
    w2max = p.omega_max_radps ** 2
    t_max = 4.0 * p.b_ns2 * w2max
    if t_max <= m * g:
        raise ValueError(f"rotor limit {p.omega_max_radps} rad/s cannot lift {m} kg")
    a_up = t_max / m - g
    a_h = min(g * math.tan(tilt_max_rad), math.sqrt((t_max / m) ** 2 - g * g))
    w2h = m * g / (4.0 * p.b_ns2)
    a_yaw = 4.0 * p.d_nms2 * min(w2h, w2max - w2h) / p.iz_kgm2
    return Bounds((-a_yaw, -a_h, -a_h, -g), (a_yaw, a_h, a_h, a_up))


def step_ise(distance: float, a_toward: float, a_brake: float) -> float:
    """Closed form: ISE of the rest-to-rest time-optimal reach of ``distance`` accelerating at
    ``a_toward`` then braking at ``a_brake`` (both > 0), against the step reference."""
    d = abs(distance)
    if d == 0.0:
        return 0.0
    a1, a2 = a_toward, a_brake
    v = math.sqrt(2.0 * d * a1 * a2 / (a1 + a2))
    t1, t2 = v / a1, v / a2
    # Phase 1: e = d - a1 t^2 / 2; phase 2 (time u from the switch back to the end):
    # e = a2 u^2 / 2 (the remaining distance of a uniform deceleration to rest).
    ise1 = d * d * t1 - d * a1 * t1 ** 3 / 3.0 + a1 * a1 * t1 ** 5 / 20.0
    ise2 = a2 * a2 * t2 ** 5 / 20.0
    return ise1 + ise2


@kernel
def _track_axis(e0, de0, r_acc, d, lo, hi, dt):  # type: ignore[no-untyped-def]
    """ISE of the bang-bang tracker of e'' = a - r'' - d, a in [lo, hi], from (e0, de0)."""
    e, de = e0, de0
    ise = 0.0
    for k in range(r_acc.shape[0]):
        w_lo = lo - r_acc[k] - d[k]
        w_hi = hi - r_acc[k] - d[k]
        if w_lo >= 0.0 or w_hi <= 0.0:  # the reference outruns the vehicle: push toward it
            w = w_hi if e < 0.0 else w_lo
        else:
            # Switching curve: sigma = e + de|de| / (2 B), B the bound that stops de.
            sigma = e + de * de / (2.0 * -w_lo) if de > 0.0 else e - de * de / (2.0 * w_hi)
            if sigma > 0.0:
                w = w_lo
            elif sigma < 0.0:
                w = w_hi
            else:
                w = 0.0
            # Near rest at the origin, land on it this step rather than cross it.
            need = -(e + de * dt) / (0.5 * dt * dt)
            if abs(de) <= max(w_hi, -w_lo) * dt and w_lo <= need <= w_hi:
                w = need
        # Exact: e(t) = e + de t + w t^2 / 2 over the step; integral of e^2 in closed form.
        ise += (e * e * dt + e * de * dt ** 2 + (de * de + e * w) * dt ** 3 / 3.0
                + de * w * dt ** 4 / 4.0 + w * w * dt ** 5 / 20.0)
        e += de * dt + 0.5 * w * dt * dt
        de += w * dt
    return ise


@kernel
def _references(table, t_s, out):  # type: ignore[no-untyped-def]
    for k in range(t_s.shape[0]):
        reference_at(table, t_s[k], out[k])


@kernel
def _disturbance_scales(t_s, dist):  # type: ignore[no-untyped-def]
    out = np.empty(t_s.shape[0])
    for k in range(t_s.shape[0]):
        out[k] = disturbance_scale(t_s[k], dist)
    return out


def physical_ise(scn: Scenario, plant: QuadParams | None = None,
                 tilt_max_rad: float = TILT_MAX_RAD, dt_s: float = 1e-4) -> dict[str, float]:
    """ISE of the fastest physically possible reach, per axis (yaw, x, y, z), of ``scn``:
    from its initial state, against its reference, under its disturbance (m^2 s, rad^2 s)."""
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise ValueError(f"reference step {dt_s!r} s: expected a finite step > 0")
    b = acceleration_bounds(plant, tilt_max_rad)
    n = int(round(scn.duration_s / dt_s))
    t = np.arange(n) * dt_s
    refs = np.zeros((n, N_REF))
    ref = np.zeros(N_REF)
    _references(scn.table, t + 0.5 * dt_s, refs)  # each step's mid-point acceleration
    reference_at(scn.table, 0.0, ref)
    scale = _disturbance_scales(t + 0.5 * dt_s, scn.disturbance.as_array())
    amp = np.asarray(scn.disturbance.amplitude, dtype=np.float64)
    x0 = scn.x0
    out: dict[str, float] = {}
    # (axis name, state position index, state velocity index, reference column, disturbance)
    axes = (("yaw", 2, 8, R_YAW, 2), ("x", 3, 9, R_POS, 3), ("y", 4, 10, R_POS + 1, 4),
            ("z", 5, 11, R_POS + 2, 5))
    for j, (name, ip, iv, col, idist) in enumerate(axes):
        if name == "yaw":
            e0 = float(x0[ip] - ref[R_YAW])
            de0 = float(x0[iv] - ref[R_YAW_RATE])
            r_acc = refs[:, R_YAW_ACC]
        else:
            e0 = float(x0[ip] - ref[col])
            de0 = float(x0[iv] - ref[col + 3])
            r_acc = refs[:, R_ACC + (col - R_POS)]
        out[name] = _track_axis(e0, de0, np.ascontiguousarray(r_acc), amp[idist] * scale,
                                b.lo[j], b.hi[j], dt_s)
    return out


def ise_ratios(metrics_row: FloatArray, reference: dict[str, float],
               floor: float = 1e-9) -> dict[str, float]:
    """A run's ISE over the physical reference, per axis of ``reference`` (NaN where the
    reference is below ``floor``: a reference the vehicle can follow exactly, ratio undefined)."""
    out = {}
    for name, ref in reference.items():
        ise = float(metrics_row[M_ISE + AXIS_NAMES.index(name)])
        out[name] = ise / ref if ref > floor else math.nan
    return out
