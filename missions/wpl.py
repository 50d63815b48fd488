"""WPL 110 mission text files (``.waypoints``/``.txt``, as MAVProxy, Mission Planner, QGC write).

Line 1 is ``QGC WPL 110``; each further line is tab-separated
``seq current frame command p1 p2 p3 p4 x y z autocontinue`` with x, y = latitude, longitude
(deg) and z = altitude (m). The line with seq 0 is the home position (frame 0, altitude
AMSL), not an item, as MAVProxy and QGC treat it; item i of the mission is seq i + 1.
A home of all zeros, or no seq 0 line, means "no home". NaN parameters are written ``nan``.
"""

from __future__ import annotations

import math
import os

from common.frames import Home
from missions.gains import TextDecodeError, format_value, read_text, write_text_atomic
from missions.model import MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, MissionError, MissionItem
from missions.validate import (
    describe,
    home_error,
    item_error,
    normalise_item,
    validate_mission,
)

HEADER = "QGC WPL 110"
N_FIELDS = 12
_FIELD_NAMES = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
                "latitude", "longitude", "altitude", "autocontinue")


def _int_field(fail: _Fail, index: int, text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise fail(f"{_FIELD_NAMES[index]} {text!r} is not an integer") from None


def _float_field(fail: _Fail, index: int, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise fail(f"{_FIELD_NAMES[index]} {text!r} is not a number") from None
    return math.nan if math.isnan(value) else value


class _Fail:
    """Builds 'file:LINE: problem' errors for one line."""

    def __init__(self, name: str, lineno: int) -> None:
        self.name, self.lineno = name, lineno

    def __call__(self, problem: str) -> MissionError:
        return MissionError(f"{self.name}:{self.lineno}: {problem}")


def _parse_line(fail: _Fail, line: str) -> tuple[int, MissionItem]:
    """(seq, raw item) of one data line; the item is not yet normalised or checked."""
    fields = line.split()  # tabs in the spec; some tools write spaces
    if len(fields) != N_FIELDS:
        raise fail(f"expected {N_FIELDS} tab-separated fields ({' '.join(_FIELD_NAMES)}), "
                   f"got {len(fields)}")
    seq, current, frame, command = (_int_field(fail, i, fields[i]) for i in range(4))
    p1, p2, p3, p4, lat, lon, alt = (_float_field(fail, i, fields[i]) for i in range(4, 11))
    auto = _int_field(fail, 11, fields[11])
    if current not in (0, 1):
        raise fail(f"current {current} must be 0 or 1")
    if auto not in (0, 1):
        raise fail(f"autocontinue {auto} must be 0 or 1")
    return seq, MissionItem(command, frame, p1, p2, p3, p4, lat, lon, alt, bool(auto))


def _home_of(fail: _Fail, raw: MissionItem) -> Home | None:
    home = (raw.lat_deg, raw.lon_deg, raw.alt_m)
    if home == (0.0, 0.0, 0.0):
        return None
    problem = home_error(home)
    if problem is not None:
        raise fail(problem)
    return Home(*home)


def read_wpl(path: str | os.PathLike[str]) -> tuple[tuple[MissionItem, ...], Home | None]:
    """Read a WPL 110 file: (mission, home or None).

    Raises MissionError naming ``file:LINE`` (the header is line 1) and, for an item that
    cannot fly, its index. The file is never modified.
    """
    name = os.fspath(path)
    try:
        text = read_text(path)
    except TextDecodeError as exc:
        raise MissionError(f"{name}:{exc.line}: {exc.reason}") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        got = repr(lines[0][:40]) if lines else "an empty file"
        raise MissionError(f"{name}:1: expected the header {HEADER!r}, got {got}")
    items: list[MissionItem] = []
    home: Home | None = None
    expected_seq = 0
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fail = _Fail(name, lineno)
        seq, raw = _parse_line(fail, line)
        if expected_seq == 0 and seq == 1:
            expected_seq = 1  # no home line: the file starts with the first item
        if seq != expected_seq:
            raise fail(f"seq {seq} out of order; expected {expected_seq}")
        expected_seq += 1
        if seq == 0:
            home = _home_of(fail, raw)
            continue
        index = seq - 1
        item = normalise_item(raw)
        problem = item_error(item)
        if problem is not None:
            raise fail(f"{describe(index, item)}: {problem}")
        items.append(item)
    mission = tuple(items)
    try:
        validate_mission(mission)
    except MissionError as exc:
        raise MissionError(f"{name}:{len(lines)}: {exc}") from None
    return mission, home


def _num(value: float) -> str:
    return "nan" if math.isnan(value) else format_value(value)


def _line(seq: int, current: int, item: MissionItem) -> str:
    position = [item.lat_deg, item.lon_deg, item.alt_m]
    if item.frame == MAV_FRAME_MISSION or all(math.isnan(v) for v in position):
        position = [0.0 if math.isnan(v) else v for v in position]  # the usual placeholder
    numbers = [item.param1, item.param2, item.param3, item.param4, *position]
    fields = [str(seq), str(current), str(item.frame), str(item.command),
              *(_num(v) for v in numbers), str(int(item.autocontinue))]
    return "\t".join(fields)


def wpl_text(mission: tuple[MissionItem, ...], home: tuple[float, float, float] | None) -> str:
    """The WPL 110 text for ``mission`` (validated first; MissionError if it cannot fly)."""
    validate_mission(mission)
    if home is not None:
        problem = home_error(home)
        if problem is not None:
            raise MissionError(problem)
    lat, lon, alt = home if home is not None else (0.0, 0.0, 0.0)
    home_item = MissionItem(16, MAV_FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0, lat, lon, alt, True)
    lines = [HEADER, _line(0, 1, home_item)]
    lines.extend(_line(i + 1, 0, item) for i, item in enumerate(mission))
    return "\n".join(lines) + "\n"


def write_wpl(path: str | os.PathLike[str], mission: tuple[MissionItem, ...],
              home: tuple[float, float, float] | None) -> None:
    """Write ``mission`` and ``home`` (lat deg, lon deg, alt m AMSL; None writes zeros) as
    WPL 110, atomically. Validation happens first, so a bad mission never touches a file."""
    write_text_atomic(path, wpl_text(mission, home))
