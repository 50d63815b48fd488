"""The layout of the FC's per-tick controller record (DEBUG_FLOAT_ARRAY "SMC" in the tlog).

One place for both the writer (fc.process) and the readers (quad-sitl reports), so the two
cannot drift. Units: rad, m, s, N; frames as in the core (ENU, Euler ZYX).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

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


def record(armed: bool, mode: tuple[int, int], x: FloatArray, ref: FloatArray,
           out: FloatArray) -> list[float]:
    """The floats of one tick, from the controller's state and output arrays."""
    main_mode, sub_mode = mode
    data = [1.0 if armed else 0.0, float(main_mode), float(sub_mode)]
    data += x[X_RIGID].tolist()
    data += ref.tolist()
    data += out[O_ERR:O_SURF + N_AXES].tolist()
    data += out[O_USW:O_SAT + 1].tolist()
    data += out[O_OMEGA:O_OMEGA + N_ROTORS].tolist()
    return data


def columns(rows: FloatArray) -> dict[str, FloatArray]:
    """Split an (n, >= WIDTH) array of records into named column blocks."""
    return {name: rows[:, sl] for name, sl in OFFSETS.items()}
