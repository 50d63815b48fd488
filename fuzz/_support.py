"""Helpers shared by the harnesses: hostile numbers, MAVLink CRC repair, instrumentation.

No pymavlink import here: the dialect's CRC_EXTRA table is read through common.mavlink, the
project's one MAVLink seam.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import atheris

PROJECT_PACKAGES = ["common", "fc", "missions"]
# Not instrumented: numba compiles their functions from the bytecode, and cannot compile
# the calls atheris adds (atheris._trace_branch); common.frames' functions are compiled as
# twins inside common.hil's kernels.
# atheris excludes modules by their exact names: fc.core's are listed one by one.
COMPILED_MODULES = ["common.frames", "common.hil", "common.hil_sensors", "common.jit",
                    "common.mavlink.compiled", "fc.core", "fc.vehicle.record",
                    *sorted(f"fc.core.{p.stem}" for p in
                            (Path(__file__).resolve().parents[1] / "fc" / "core").glob("*.py")
                            if p.stem != "__init__")]

F32_MAX = 3.4028234663852886e38
HOSTILE_FLOATS: tuple[float, ...] = (
    0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 10.0, 1000.0, 1001.0, -1e-6, 1e-45, 1e6, 1e9,
    F32_MAX, -F32_MAX, math.inf, -math.inf, math.nan, 90.0, -90.0, 180.0, 180.5, 3600.0,
)


def instrumented(as_program: bool) -> contextlib.AbstractContextManager[Any]:
    """atheris.instrument_imports over the project's packages when running as a fuzzer; a
    no-op when a test imports the harness (its modules are then left uninstrumented)."""
    if as_program:
        return atheris.instrument_imports(include=PROJECT_PACKAGES, exclude=COMPILED_MODULES)
    return contextlib.nullcontext()


def f32(x: float) -> float:
    """``x`` as the float32 a MAVLink float field carries (overflow becomes +-inf)."""
    try:
        return float(struct.unpack("<f", struct.pack("<f", x))[0])
    except OverflowError:
        return math.copysign(math.inf, x)


def hostile_float(fdp: atheris.FuzzedDataProvider, extra: Sequence[float] = ()) -> float:
    """A float32-representable value: from a pool of edge cases (and ``extra``), or any."""
    pool = (*HOSTILE_FLOATS, *extra)
    choice = fdp.ConsumeIntInRange(0, len(pool))
    if choice < len(pool):
        return f32(pool[choice])
    return f32(fdp.ConsumeFloat())


def hostile_int(fdp: atheris.FuzzedDataProvider, lo: int, hi: int,
                likely: Sequence[int] = ()) -> int:
    """An int in [lo, hi]: one of ``likely`` or a bound (most of the time), else any."""
    pool = [v for v in (*likely, lo, hi) if lo <= v <= hi]
    choice = fdp.ConsumeIntInRange(0, len(pool))
    if choice < len(pool):
        return pool[choice]
    return fdp.ConsumeIntInRange(lo, hi)


def x25_crc(buf: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's CRC-16/MCRF4XX."""
    for b in buf:
        tmp = (b ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def fix_crcs(data: bytes, crc_extra: Callable[[int], int | None]) -> bytes:
    """``data`` with the checksum of every MAVLink 1/2 frame found in it recomputed, so a
    mutated payload reaches the decoder instead of dying at the CRC check. Frames of an
    unknown message id, and bytes between frames, are left alone."""
    out = bytearray(data)
    i = 0
    while i < len(out):
        marker = out[i]
        if marker == 0xFD and i + 10 <= len(out):
            plen, incompat = out[i + 1], out[i + 2]
            msgid = out[i + 7] | out[i + 8] << 8 | out[i + 9] << 16
            end = i + 10 + plen
            sig = 13 if incompat & 1 else 0
        elif marker == 0xFE and i + 6 <= len(out):
            plen, msgid, end, sig = out[i + 1], out[i + 5], i + 6 + out[i + 1], 0
        else:
            i += 1
            continue
        if end + 2 > len(out):
            break
        extra = crc_extra(msgid)
        if extra is not None:
            crc = x25_crc(bytes([extra]), x25_crc(bytes(out[i + 1:end])))
            out[end:end + 2] = struct.pack("<H", crc)
        i = end + 2 + sig
    return bytes(out)


class Scratch:
    """A private temporary directory for the files one harness process writes and reads."""

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="quad-fuzz-")
        self.path = Path(self._dir.name)

    def write(self, name: str, data: bytes) -> Path:
        path = self.path / name
        path.write_bytes(data)
        return path


def nan_key(item: Any) -> tuple[object, ...]:
    """A dataclass's fields as a tuple where NaN equals NaN (for comparing mission items)."""
    values = (getattr(item, f.name) for f in dataclasses.fields(item))
    return tuple("NaN" if isinstance(v, float) and math.isnan(v) else v for v in values)


def same_mission(a: Sequence[Any], b: Sequence[Any]) -> bool:
    """Item-by-item equality of two missions, NaN equal to NaN (keep / here / no position)."""
    return [nan_key(i) for i in a] == [nan_key(i) for i in b]


def mission_file_round_trip(scratch: Scratch, data: bytes, suffix: str,
                            text_of: Callable[[Any, Any], str]) -> None:
    """The check of the mission-file targets ("plan", "wpl"): ``data`` as a file with
    ``suffix`` either parses to a mission that validates with a usable home, which written
    back by ``text_of(mission, home)`` and read again is the same; or the reader raises
    MissionError. The missions modules are imported here, late: the harness has imported
    (and instrumented) them already."""
    from missions import read_mission_file
    from missions.model import MissionError
    from missions.validate import home_error, validate_mission

    path = scratch.write("input" + suffix, data)
    try:
        mission, home = read_mission_file(path)
    except MissionError:
        return
    validate_mission(mission)  # raises (a crash) if the reader let a bad mission through
    assert home is None or home_error(home) is None, f"home {home} accepted"
    again = scratch.write("again" + suffix, text_of(mission, home).encode())
    mission2, home2 = read_mission_file(again)
    assert same_mission(mission, mission2), f"round trip changed {mission} to {mission2}"
    assert home2 == home, f"round trip changed home {home} to {home2}"
