"""The layout of the FC's per-tick controller record (DEBUG_FLOAT_ARRAY "SMC" in the tlog).

One place for both the writer (fc.process) and the readers (quad-sitl reports), so the two
cannot drift. Units: rad, m, s, N; frames as in the core (ENU, Euler ZYX).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from common.jit import exact_kernel, exact_twin
from common.state_layout import N_RIGID, N_ROTORS, X_RIGID
from fc.core.control import N_AXES, N_REF, O_ERR, O_OMEGA, O_SAT, O_SURF, O_USW

FloatArray = npt.NDArray[np.float64]
RECORD_NAME = "SMC"
# The tlog's message types a reader of the flight needs: the records (DEBUG_FLOAT_ARRAY, the
# plant's STATE64 among them) and the FC's texts; the rest it passes over by id.
TLOG_TYPES = ("DEBUG_FLOAT_ARRAY", "STATUSTEXT")

# (name, width) in order.
FIELDS: tuple[tuple[str, int], ...] = (
    ("armed", 1), ("main_mode", 1), ("sub_mode", 1),
    ("x", N_RIGID),  # state the controller saw: phi theta psi x y z and their rates
    ("ref", N_REF),  # reference (fc.core.control R_* layout)
    ("err", N_AXES), ("surf", N_AXES),  # tracking errors and sliding surfaces
    # switching parts, U1..U4, phi_d theta_d (fc.core.control O_USW to O_SAT)
    ("usw", N_AXES), ("u", 4), ("angles_d", 2), ("sat", 1),
    ("omega", N_ROTORS),  # rotor speed commands after the clip, rad/s
)
WIDTH = sum(w for _, w in FIELDS)
OFFSETS: dict[str, slice] = {}
_o = 0
for _name, _w in FIELDS:
    OFFSETS[_name] = slice(_o, _o + _w)
    _o += _w
assert WIDTH <= 58  # DEBUG_FLOAT_ARRAY's capacity


@exact_twin
def record_into(armed: bool, main_mode: int, sub_mode: int, x: FloatArray, ref: FloatArray,
                ctrl_out: FloatArray, v: FloatArray, v0: int) -> None:
    """The floats of one tick (FIELDS' order) at ``v[v0:v0 + WIDTH]``, from the controller's
    state and output arrays: the log record's one definition, for Python (:func:`record`)
    and for the FC's compiled record packet (fc.vehicle.record)."""
    v[v0] = 1.0 if armed else 0.0
    v[v0 + 1] = float(main_mode)
    v[v0 + 2] = float(sub_mode)
    k = v0 + 3
    for i in range(X_RIGID.start, X_RIGID.stop):
        v[k] = x[i]
        k += 1
    for i in range(N_REF):
        v[k] = ref[i]
        k += 1
    for lo, hi in ((O_ERR, O_SURF + N_AXES), (O_USW, O_SAT + 1), (O_OMEGA, O_OMEGA + N_ROTORS)):
        for i in range(lo, hi):
            v[k] = ctrl_out[i]
            k += 1


@exact_kernel
def _record_values(armed: bool, main_mode: int, sub_mode: int, x: FloatArray, ref: FloatArray,
                   ctrl_out: FloatArray, v: FloatArray) -> None:
    record_into(armed, main_mode, sub_mode, x, ref, ctrl_out, v, 0)


def record(armed: bool, mode: tuple[int, int], x: FloatArray, ref: FloatArray,
           out: FloatArray) -> list[float]:
    """The floats of one tick, from the controller's state and output arrays."""
    v = np.empty(WIDTH)
    _record_values(bool(armed), int(mode[0]), int(mode[1]), _f64(x), _f64(ref), _f64(out), v)
    return v.tolist()


def _f64(a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def columns(rows: FloatArray) -> dict[str, FloatArray]:
    """Split an (n, >= WIDTH) array of records into named column blocks."""
    return {name: rows[:, sl] for name, sl in OFFSETS.items()}
