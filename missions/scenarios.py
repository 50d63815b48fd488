"""Scenario definitions (mission + initial state + disturbance, docs/architecture.md section 6) and
where the shipped mission and gain files live.

For now only the file-locating helpers; scenario definitions are added here later.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from pathlib import Path

from common.airframe import AIRFRAME_PARAM_IDS, airframe_from_params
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

AIRFRAMES_DIR = _MISSIONS_DIR / "airframes"
"""The shipped airframes (missions/airframes/*.parm); paper-quad.parm is the default."""


def airframe_path(name_or_path: str | Path) -> Path:
    """A shipped airframe by name (``rotorpy-hummingbird``) or any `.parm` path."""
    path = Path(name_or_path)
    if path.suffix == "" and not path.exists():
        path = AIRFRAMES_DIR / f"{name_or_path}.parm"
        if not path.is_file():
            known = sorted(p.stem for p in AIRFRAMES_DIR.glob("*.parm"))
            raise KeyError(f"no shipped airframe {name_or_path!r}; known: {', '.join(known)}")
    return path


def read_airframe(name_or_path: str | Path) -> dict[str, float]:
    """An airframe file's parameters, checked: only airframe ids (common.airframe), each in
    its declared range, and a geometry that can fly; ValueError naming the file and the id
    otherwise."""
    path = airframe_path(name_or_path)
    values = read_parm(path)
    stray = sorted(set(values) - set(AIRFRAME_PARAM_IDS))
    if stray:
        raise ValueError(f"{path}: {', '.join(stray)} not airframe parameters (an airframe "
                         "file holds CA_ROTOR*, AF_*, MOT_OMEGA_MAX and SIM_RIGID_BODY)")
    try:
        airframe_from_params(values)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return values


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
