"""The plant's lockstep state step as one compiled call (issue 23 item 1, docs/architecture.md
section 8): after the FC's answer, the physics advanced, the sensors sampled and the next
state datagram framed, the same numbers and bytes as the separate calls
(sim_plant.plant ``Plant.advance`` then ``Plant.packets``); and the rotor commands taken by
one call of their own (``Plant.command``), as common.hil.rotor_commands takes them. Each
callee is a compiled function of its own, called (not inlined) with its own flags (the
physics' fastmath ones too), and none is passed a constant, which would compile it again.
What the kernel does not do it says by its return, and the plant's Python does it as
before: a crash (the code is returned, the state as the physics left it, not sampled) or a
value the framer declines. A GPS fix due is framed with the step
(common.hil_sensors.gps_values_into).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from common.hil import step_packets_into
from common.hil_sensors import gps_values_into
from common.jit import exact_kernel
from common.measurements import M_UPDATED, UPD_GPS
from common.state_layout import N_ROTORS
from sim_plant.crash import CRASH_NONE, advance_checked
from sim_plant.sensors import sensors_sample, true_acceleration

FloatArray = npt.NDArray[np.float64]

# What :func:`step_and_frame` returns below 0 (an end offset >= 0: the datagram framed).
DECLINED = -1  # a value that does not fit its field: the plant packs field by field
CRASHED = -100  # CRASHED - code: the step crashed (sim_plant.crash's CRASH_* code)


@exact_kernel
def rotor_commands_into(c0: float, c1: float, c2: float, c3: float, armed: bool,
                        omega_max_radps: float, omega: FloatArray) -> None:
    """common.hil.rotor_commands of a HIL_ACTUATOR_CONTROLS' first four controls into
    ``omega`` (rad/s), to the bit: min(max(c, 0), 1) * omega_max as Python's min and max
    order their arguments (max(-0.0, 0.0) is -0.0); disarmed or not finite, 0."""
    cs = (c0, c1, c2, c3)
    for k in range(N_ROTORS):
        c = cs[k]
        if not armed or not math.isfinite(c):
            omega[k] = 0.0
            continue
        lo = 0.0 if 0.0 > c else c
        omega[k] = (1.0 if 1.0 < lo else lo) * omega_max_radps


@exact_kernel
def step_and_frame(x: FloatArray, x_prev: FloatArray, omega: FloatArray, t0_s: float,
                   n: int, dt_s: float, p: FloatArray, dist: FloatArray, work: Any,
                   t_s: float, accel_scratch: FloatArray, accel: FloatArray,
                   home_alt_m: float, prof: FloatArray, ss: FloatArray, rng: Any,
                   meas: FloatArray, out: Any, layout: Any, t_us: int, geo: FloatArray,
                   fix: FloatArray, exact: bool, sensor_last: bool, seq: int, sysid: int,
                   compid: int, v: FloatArray) -> int:
    """``n`` physics steps of ``dt_s`` from ``t0_s`` (sim_plant.crash.advance_checked), the
    sensors' sample at ``t_s`` (sim_plant.sensors) and the step's datagram at time ``t_us``
    framed into ``out`` from sequence number ``seq`` (common.hil.step_packets_into), a fix
    due among it (its values in ``fix``): its end offset, or DECLINED, CRASHED - code
    (module docstring)."""
    code = advance_checked(x, x_prev, omega, t0_s, n, dt_s, p, dist, work)
    if code != CRASH_NONE:
        return CRASHED - int(code)
    true_acceleration(x, omega, t_s, p, dist, accel_scratch, accel)
    sensors_sample(x, accel, t_s, home_alt_m, prof, ss, rng, meas)
    with_gps = (int(meas[M_UPDATED]) & UPD_GPS) != 0  # a run-time bool: no literal False
    if with_gps and not gps_values_into(meas, geo, fix):
        return DECLINED
    end = step_packets_into(out, layout, x, t_us, geo, meas, fix, with_gps, exact,
                            sensor_last, seq, sysid, compid, v)
    return int(end) if end >= 0 else DECLINED
