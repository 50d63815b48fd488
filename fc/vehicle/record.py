"""The FC's per-tick log record (DEBUG_FLOAT_ARRAY "SMC", fc.core.flightlog) framed by one
compiled call (issue 23): the same bytes as packing its fields (tests/protocol/
test_compiled.py), without a Python value per float. A value past float32's range makes the
kernel decline (-1), and the caller packs field by field, which keeps pymavlink's error."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from common.hil import DFA_DATA, N_DFA_VALUES, dfa_head_into, dfa_name_codes
from common.jit import exact_kernel
from common.mavlink import compiled
from common.state_layout import N_STATE
from fc.core import flightlog
from fc.core.control import N_OUT, N_REF

FloatArray = npt.NDArray[np.float64]

RECORD_NAME_BYTES = flightlog.RECORD_NAME.encode("ascii")
RECORD_NAME_CODES = dfa_name_codes(flightlog.RECORD_NAME)
RECORD_PAD = (0.0,) * (N_DFA_VALUES - DFA_DATA - flightlog.WIDTH)  # the unused floats
_T_RECORD = compiled.TYPE_INDEX["DEBUG_FLOAT_ARRAY"]


@exact_kernel
def record_packet_into(out: Any, layout: Any, t_us: int, armed: bool, main_mode: int,
                       sub_mode: int, x: FloatArray, ref: FloatArray, ctrl_out: FloatArray,
                       name_codes: FloatArray, seq: int, sysid: int, compid: int,
                       v: FloatArray) -> int:
    """The tick's record framed at ``out[0:]`` (``v``: scratch of N_DFA_VALUES): the end
    offset, or -1 (a value that does not fit its field)."""
    dfa_head_into(v, 0, t_us, name_codes)
    flightlog.record_into(armed, main_mode, sub_mode, x, ref, ctrl_out, v, DFA_DATA)
    return int(compiled.frame_into(out, 0, layout, _T_RECORD, v, 0, seq, sysid, compid))


def record_fields(t_us: int, armed: bool, mode: tuple[int, int], x: FloatArray,
                  ref: FloatArray, ctrl_out: FloatArray) -> tuple[Any, ...]:
    """The record's field values in wire order, for :meth:`Codec.pack_fields` (a signed link,
    or a value the kernel declines)."""
    return (t_us, 0, RECORD_NAME_BYTES, *flightlog.record(armed, mode, x, ref, ctrl_out),
            *RECORD_PAD)


class RecordFramer:
    """The buffers of :func:`record_packet_into`, kept from tick to tick."""

    def __init__(self) -> None:
        self.buf = np.zeros(compiled.PACKET_MAX, dtype=np.uint8)
        self.values = np.empty(N_DFA_VALUES)

    def frame(self, t_us: int, armed: bool, mode: tuple[int, int], x: FloatArray,
              ref: FloatArray, ctrl_out: FloatArray, seq: int, sysid: int,
              compid: int) -> tuple[bytes, int] | None:
        end = record_packet_into(self.buf, compiled.LAYOUT, t_us, bool(armed), int(mode[0]),
                                 int(mode[1]), x, ref, ctrl_out, RECORD_NAME_CODES, seq, sysid,
                                 compid, self.values)
        return None if end < 0 else (self.buf[:end].tobytes(), 1)

    def warm_up(self) -> None:
        """Load (or compile) the kernels, as the tick calls them: the packet's, and the
        field-by-field path's (a signed link takes it every tick)."""
        x, ref, ctrl_out = np.zeros(N_STATE), np.zeros(N_REF), np.zeros(N_OUT)
        self.frame(0, False, (0, 0), x, ref, ctrl_out, 0, 1, 1)
        record_fields(0, False, (0, 0), x, ref, ctrl_out)
