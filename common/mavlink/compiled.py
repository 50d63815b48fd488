"""The per-tick packets framed by compiled code (issue 23): pymavlink's MAVLink 2 bytes from a
vector of field values, with no Python call per field or per packet.

Each per-tick type (``codec._FAST_TYPES``) has one row of :data:`LAYOUT`, read once from
pymavlink's struct format: its id, CRC_EXTRA, payload size and, for every value of its
payload in wire order (an array element or a character of a string one each), the value's
kind (:data:`KINDS`) and byte offset. A kernel is handed ``LAYOUT`` as an argument rather
than reading it as a global, so numba's on-disk cache never holds a stale copy.

:func:`frame_into` writes what :meth:`Codec.pack_fields` writes: the v2 header, the payload
with its trailing zeros trimmed (one byte kept), CRC-16/MCRF4XX over both and CRC_EXTRA.
Where a value does not fit its field (a float past float32's range, an integer off its
type's range or not whole, anything past 2^53 in a 64-bit field) it writes nothing and
returns -1: the caller then packs by the general path, which keeps pymavlink's rules and
errors (tests/protocol/test_compiled.py checks both against pymavlink).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import numpy.typing as npt

from common.jit import exact_function, exact_kernel, exact_twin
from common.mavlink.codec import _FAST_TYPES
from common.mavlink.dialect import mavlink

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

KINDS = "fdBbHhIiQq"
"""The value kinds by index: struct's codes (float32, float64, then the integers)."""
K_F32, K_F64 = 0, 1
_SIZE = np.array([4, 8, 1, 1, 2, 2, 4, 4, 8, 8], dtype=np.int64)
_SIGNED = np.array([0, 0, 0, 1, 0, 1, 0, 1, 0, 1], dtype=np.int64)
_HEADER_LEN = 10  # MAVLink 2, unsigned
_CRC_LEN = 2
PACKET_MAX = _HEADER_LEN + 255 + _CRC_LEN
PACKET_OVERHEAD = _HEADER_LEN + _CRC_LEN  # an unsigned packet's bytes besides its payload

# LAYOUT columns: id, CRC_EXTRA, payload size, number of values, then (kind, offset) pairs.
L_ID, L_CRC_EXTRA, L_SIZE, L_VALUES, L_SLOTS = 0, 1, 2, 3, 4


def _groups(fmt: str) -> list[tuple[int, str]]:
    """(count, struct code) of each item of a little-endian struct format ("10s": 10, s)."""
    return [(int(n or 1), code) for n, code in re.findall(r"(\d*)([a-zA-Z])", fmt.lstrip("<"))]


def _slots(groups: list[tuple[int, str]]) -> list[tuple[int, int]]:
    """(kind, byte offset) of every value of a struct format's items."""
    out, at = [], 0
    for n, code in groups:
        kind = KINDS.index("B" if code in "sc" else code)
        for _ in range(n):
            out.append((kind, at))
            at += int(_SIZE[kind])
    return out


def _layout() -> tuple[IntArray, dict[str, int], dict[str, list[tuple[int, str]]]]:
    rows, groups = [], {}
    for name in _FAST_TYPES:
        cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
        groups[name] = _groups(cls.unpacker.format)
        slots = _slots(groups[name])
        rows.append([int(cls.id), int(cls.crc_extra), int(cls.unpacker.size), len(slots),
                     *(v for slot in slots for v in slot)])
    table = np.zeros((len(rows), max(map(len, rows))), dtype=np.int64)
    for i, row in enumerate(rows):
        table[i, :len(row)] = row
    return table, {name: i for i, name in enumerate(_FAST_TYPES)}, groups


LAYOUT, TYPE_INDEX, _GROUPS = _layout()
"""One row per per-tick type; ``TYPE_INDEX[name]`` is its row (``_GROUPS[name]``: its struct
format's items, for :func:`fields_from_values`)."""


def n_values(name: str) -> int:
    """How many values a message of type ``name`` has in :data:`LAYOUT`."""
    return int(LAYOUT[TYPE_INDEX[name], L_VALUES])


def fields_from_values(name: str, values: FloatArray) -> tuple[Any, ...]:
    """The field values of ``name`` in wire order as :meth:`Codec.pack_fields` takes them
    (integers as int, a string as bytes) from a kernel's value vector. Raises as ``int``
    does on a value an integer field cannot take (NaN: ValueError, inf: OverflowError),
    as ``round`` would where the vector's producer rounded."""
    vals = values[:n_values(name)].tolist()
    out: list[Any] = []
    at = 0
    for n, code in _GROUPS[name]:
        if code == "s":
            out.append(bytes(int(v) for v in vals[at:at + n]).rstrip(b"\0"))
        elif code in "fd":
            out.extend(vals[at:at + n])
        else:
            out.extend(int(v) for v in vals[at:at + n])
        at += n
    return tuple(out)


# --- the kernels -----------------------------------------------------------------------------

@exact_twin
def _crc_accumulate(crc: int, byte: int) -> int:
    """CRC-16/MCRF4XX (X.25) of one more byte, as pymavlink's x25crc."""
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@exact_twin
def _put(out: Any, at: int, kind: int, v: float) -> bool:
    """Value ``v`` as ``kind`` at ``out[at:]``; False (nothing written) if it does not fit."""
    if kind == K_F32:
        f = np.float32(v)
        if math.isinf(f) and not math.isinf(v):
            return False  # struct's OverflowError
        out[at:at + 4].view(np.float32)[0] = f
        return True
    if kind == K_F64:
        out[at:at + 8].view(np.float64)[0] = v
        return True
    size = _SIZE[kind]
    bits = 8 * size
    lo = -(2.0 ** (bits - 1)) if _SIGNED[kind] else 0.0
    hi = min(2.0 ** (bits - _SIGNED[kind]) - 1.0, 2.0 ** 53)
    if not (lo <= v <= hi) or v != math.floor(v):  # NaN fails the first test
        return False
    iv = np.int64(v)
    for k in range(size):
        out[at + k] = (iv >> (8 * k)) & 0xFF
    return True


@exact_function
def _frame_at(out: Any, at: int, layout: IntArray, t: int, values: FloatArray, v0: int,
              seq: int, sysid: int, compid: int) -> int:
    """:func:`frame_into`'s body, compiled once."""
    row = layout[t]
    p = at + _HEADER_LEN
    for s in range(row[L_VALUES]):
        if not _put(out, p + row[L_SLOTS + 2 * s + 1], row[L_SLOTS + 2 * s], values[v0 + s]):
            return -1
    plen = row[L_SIZE]
    while plen > 1 and out[p + plen - 1] == 0:  # pymavlink trims the payload's trailing zeros
        plen -= 1
    msgid = row[L_ID]
    head = (253, plen, 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF,
            (msgid >> 16) & 0xFF)
    for k in range(_HEADER_LEN):
        out[at + k] = head[k]
    crc = 0xFFFF
    for k in range(at + 1, p + plen):
        crc = _crc_accumulate(crc, out[k])
    crc = _crc_accumulate(crc, row[L_CRC_EXTRA])
    out[p + plen] = crc & 0xFF
    out[p + plen + 1] = crc >> 8
    return int(p + plen + _CRC_LEN)


@exact_twin
def frame_into(out: Any, at: int, layout: IntArray, t: int, values: FloatArray, v0: int,
               seq: int, sysid: int, compid: int) -> int:
    """Frame type row ``t``'s values ``values[v0:]`` as one packet at ``out[at:]`` (room for
    PACKET_MAX bytes); the end offset, or -1 if a value does not fit its field."""
    # Run-time ints (np.int64): numba compiles a called kernel once per value of a constant
    # argument, and the callers' type rows and offsets made nine copies of the framer.
    return int(_frame_at(out, np.int64(at), layout, np.int64(t), values, np.int64(v0),
                         np.int64(seq), np.int64(sysid), np.int64(compid)))


@exact_kernel
def frame_one(out: Any, layout: IntArray, t: int, values: FloatArray, seq: int, sysid: int,
              compid: int) -> int:
    """:func:`frame_into` at the start of ``out``, callable from Python."""
    return int(frame_into(out, 0, layout, t, values, 0, seq, sysid, compid))


@exact_twin
def _get(buf: Any, at: int, kind: int) -> float:
    """The value of ``kind`` at ``buf[at:]`` as a float64; NaN for a 64-bit integer past
    2^53 (a float64 does not hold it exactly: the caller declines it)."""
    if kind == K_F32:
        return float(buf[at:at + 4].view(np.float32)[0])
    if kind == K_F64:
        return float(buf[at:at + 8].view(np.float64)[0])
    size = _SIZE[kind]
    u = np.uint64(0)
    for k in range(size):
        u |= np.uint64(buf[at + k]) << np.uint64(8 * k)
    bits = 8 * size
    if _SIGNED[kind] and u >> np.uint64(bits - 1):
        if bits == 64:
            neg = (~u) + np.uint64(1)  # two's complement magnitude
            return -float(neg) if neg <= np.uint64(2 ** 53) else math.nan
        return float(np.int64(u) - np.int64(1 << bits))
    if u > np.uint64(2 ** 53):
        return math.nan
    return float(u)


@exact_function
def _unframe_at(data: Any, at: int, n: int, layout: IntArray, t: int, scratch: Any,
                values: FloatArray, v0: int) -> int:
    """:func:`unframe_into`'s body, compiled once."""
    row = layout[t]
    if n - at < _HEADER_LEN + _CRC_LEN or data[at] != 253 or data[at + 2] != 0:
        return -1
    plen = data[at + 1]
    msgid = data[at + 7] | (data[at + 8] << 8) | (data[at + 9] << 16)
    stop = at + _HEADER_LEN + plen + _CRC_LEN
    if msgid != row[L_ID] or plen > row[L_SIZE] or stop > n:
        return -1
    crc = 0xFFFF
    for k in range(at + 1, stop - _CRC_LEN):
        crc = _crc_accumulate(crc, data[k])
    crc = _crc_accumulate(crc, row[L_CRC_EXTRA])
    if crc != (data[stop - 2] | (data[stop - 1] << 8)):
        return -1
    p = at + _HEADER_LEN
    for k in range(row[L_SIZE]):
        scratch[k] = data[p + k] if k < plen else 0
    for s in range(row[L_VALUES]):
        v = _get(scratch, row[L_SLOTS + 2 * s + 1], row[L_SLOTS + 2 * s])
        if math.isnan(v) and row[L_SLOTS + 2 * s] > K_F64:
            return -1
        values[v0 + s] = v
    return int(stop)


@exact_twin
def unframe_into(data: Any, at: int, n: int, layout: IntArray, t: int, scratch: Any,
                 values: FloatArray, v0: int) -> int:
    """Parse the packet at ``data[at:n]`` as type row ``t``, its values into
    ``values[v0:]`` (``scratch``: PACKET_MAX bytes): the end offset, or -1 if it is not an
    unsigned MAVLink 2 packet of that type whose CRC checks, or holds a 64-bit integer past
    2^53. A trimmed payload reads as zeros past its end, as pymavlink reads it."""
    # Run-time ints, as frame_into's.
    return int(_unframe_at(data, np.int64(at), np.int64(n), layout, np.int64(t), scratch,
                           values, np.int64(v0)))


@exact_kernel
def unframe_one(data: Any, n: int, layout: IntArray, t: int, scratch: Any,
                values: FloatArray) -> int:
    """:func:`unframe_into` at the start of ``data``, callable from Python."""
    return int(unframe_into(data, 0, n, layout, t, scratch, values, 0))
