"""Missions and gain sets: the mission model, QGC `.plan` and WPL 110 files, validation,
`.parm` gain files, and the shipped missions and gains.

Everything public is re-exported here; the submodules are the implementation.
"""

from __future__ import annotations

import os
from pathlib import Path

from common.frames import Home
from missions.fence import FenceError, fence_from_items, fence_to_items, validate_fence
from missions.gains import (
    PAPER_CS,
    PAPER_PSO,
    GainFileError,
    GainSet,
    gains_dir,
    read_gains,
    read_parm,
    write_gains,
    write_parm,
)
from missions.model import Fence, FenceCircle, FencePolygon, Mission, MissionError, MissionItem
from missions.plan import read_plan, read_plan_fence, read_plan_file, write_plan
from missions.scenarios import (
    AIRFRAMES_DIR,
    LOOP_NAMES,
    Loop,
    airframe_path,
    gains_path,
    mission_path,
    read_airframe,
)
from missions.validate import validate_mission
from missions.wpl import read_wpl, write_wpl

PLAN_SUFFIXES = (".plan",)
WPL_SUFFIXES = (".waypoints", ".txt")


def _kind(path: str | os.PathLike[str]) -> str:
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_SUFFIXES:
        return "plan"
    if suffix in WPL_SUFFIXES:
        return "wpl"
    raise MissionError(f"{os.fspath(path)}: unknown mission file type {suffix or '(none)'!r}; "
                       f"use one of {', '.join(PLAN_SUFFIXES + WPL_SUFFIXES)}")


def read_mission_file(path: str | os.PathLike[str]) -> tuple[Mission, Home | None]:
    """Read a `.plan` (QGC JSON) or `.waypoints`/`.txt` (WPL 110) file: (mission, home)."""
    return read_plan(path) if _kind(path) == "plan" else read_wpl(path)


def write_mission_file(path: str | os.PathLike[str], mission: Mission,
                       home: tuple[float, float, float] | None) -> None:
    """Write ``mission`` in the format the suffix of ``path`` names, atomically."""
    if _kind(path) == "plan":
        write_plan(path, mission, home)
    else:
        write_wpl(path, mission, home)


__all__ = [
    "PAPER_CS", "PAPER_PSO", "Fence", "FenceCircle", "FenceError", "FencePolygon",
    "AIRFRAMES_DIR", "LOOP_NAMES", "GainFileError", "GainSet", "Home", "Loop", "Mission",
    "MissionError", "MissionItem",
    "airframe_path", "fence_from_items", "fence_to_items", "gains_dir", "gains_path",
    "mission_path", "read_airframe",
    "read_gains", "read_mission_file", "read_parm", "read_plan", "read_plan_fence",
    "read_plan_file", "read_wpl", "validate_fence", "validate_mission", "write_gains",
    "write_mission_file", "write_parm", "write_plan", "write_wpl",
]
