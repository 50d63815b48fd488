"""The flight controller's tick on a planned reference, in one compiled call (issue 23 item 1;
docs/architecture.md section 8): what fc.vehicle.flight.Flight.tick does, armed on a plan
(a mission, a take-off, a landing, a hold, a return), the case every lockstep flight ticks
through. The landed test, the reference (fc.core.guidance.reference_at), the controller
(fc.core.control.controller_update) and the battery model, each the same code as the
Python around them runs on its other paths: the reference and the controller are their own
kernels, called from here with their own compile flags, and the landed test and the
battery are exact (no fastmath), so the numbers are those of the Python, to the bit.

The battery's state is a float64 array of N_BATTERY (BAT_* below): the charge used (mAh)
and the current (A).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from common.jit import exact_kernel, exact_twin
from common.state_layout import X_DZ, X_Z
from fc.core.control import O_OMEGA, controller_update
from fc.core.guidance import reference_at

FloatArray = npt.NDArray[np.float64]

BAT_CONSUMED_MAH = 0
BAT_CURRENT_A = 1
N_BATTERY = 2

# On the ground: below this height (m) and hardly moving vertically (m/s).
LANDED_Z_M = 0.05
LANDED_VZ_MPS = 0.15


def new_battery_state(idle_a: float) -> FloatArray:
    """A full pack at rest: no charge used, the idle current flowing."""
    b = np.zeros(N_BATTERY)
    b[BAT_CURRENT_A] = idle_a
    return b


@exact_twin
def grounded(x: FloatArray) -> bool:
    """State ``x`` is on the ground: below LANDED_Z_M, hardly moving vertically (Python
    callers run its ``py_func``)."""
    return bool(x[X_Z] < LANDED_Z_M and abs(x[X_DZ]) < LANDED_VZ_MPS)


@exact_kernel
def battery_update(batt: FloatArray, idle_a: float, load_a: float, dt_s: float,
                   omega_radps: FloatArray, at: int, omega_max_radps: float) -> None:
    """One tick of the pack model (fc.vehicle.flight.Battery) on the rotor speeds at
    ``omega_radps[at:at + 4]``: current_a = idle_a + load_a * sum((omega_i / omega_max)^2)."""
    a, b = omega_radps[at], omega_radps[at + 1]
    c, d = omega_radps[at + 2], omega_radps[at + 3]
    load = (a * a + b * b + c * c + d * d) / (omega_max_radps * omega_max_radps)
    batt[BAT_CURRENT_A] = idle_a + load_a * load
    batt[BAT_CONSUMED_MAH] += batt[BAT_CURRENT_A] * dt_s / 3.6


@exact_kernel
def plan_tick(table: FloatArray, t_s: float, ref: FloatArray, gains: FloatArray,
              cfg: FloatArray, x: FloatArray, cstate: FloatArray, out: FloatArray,
              batt: FloatArray, idle_a: float, load_a: float, dt_s: float,
              omega_max_radps: float) -> bool:
    """One armed tick on the plan ``table`` at sim ``t_s``: the reference into ``ref``, the
    controller's outputs into ``out`` (its state ``cstate``), the battery ``batt`` on the
    rotor speeds commanded. True: the state ``x`` was on the ground (taken first)."""
    on_ground = grounded(x)
    reference_at(table, t_s, ref)
    controller_update(gains, cfg, ref, x, cstate, out)
    battery_update(batt, idle_a, load_a, dt_s, out, O_OMEGA, omega_max_radps)
    return bool(on_ground)
