"""Scenario definitions (mission + initial state + disturbance, docs/architecture.md section 6) and
where the shipped mission and gain files live.

For now only the file-locating helpers; scenario definitions are added here later.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from pathlib import Path

from missions.gains import gains_dir, read_parm

_MISSIONS_DIR = Path(__file__).resolve().parent
MISSION_FILES: dict[str, str] = {"circle_land": "circle_land.plan", "hover": "hover.plan"}
"""Shipped missions by name (paper V.B and V.A); circle_land also ships as .waypoints."""


PAPER_LOOP_PATH = _MISSIONS_DIR / "params" / "paper-loop.parm"
"""The parameters that make the paper's loop of any gain set (missions/params)."""


class Loop(Enum):
    """The control loop a flight flies: the paper's, as printed (its tables' reproduction,
    the tuner, the offline cross-checks), or the flight envelope a PX4 user's vehicle flies
    (the declared defaults: tilt and thrust limits in every mode)."""

    PAPER = "paper"
    ENVELOPE = "envelope"

    def overlay(self) -> dict[str, float]:
        """The parameters this loop sets over a gain set's."""
        return read_parm(PAPER_LOOP_PATH) if self is Loop.PAPER else {}

    def applied(self, params: Mapping[str, float]) -> dict[str, float]:
        """``params`` with this loop's parameters over them."""
        return {**params, **self.overlay()}


LOOP_NAMES: tuple[str, ...] = tuple(lp.value for lp in Loop)


def mission_path(name: str) -> Path:
    """Path of a shipped mission file, e.g. ``mission_path("hover")`` -> missions/hover.plan."""
    try:
        return _MISSIONS_DIR / MISSION_FILES[name]
    except KeyError:
        raise KeyError(f"no shipped mission {name!r}; known: {', '.join(MISSION_FILES)}") from None


def gains_path(name: str) -> Path:
    """Path of a shipped gain file: ``gains_path("paper-pso")`` -> missions/gains/paper-pso.parm."""
    path = gains_dir() / f"{name}.parm"
    if not path.is_file() or path.parent != gains_dir():
        known = sorted(p.stem for p in gains_dir().glob("*.parm"))
        raise KeyError(f"no shipped gain set {name!r}; known: {', '.join(known)}")
    return path
