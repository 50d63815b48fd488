"""The FC's live parameter registry over the declarations in :mod:`common.parameters`.

Values start at their defaults, are overlaid from a saved JSON file when there is one, and
are saved atomically (common.atomic: temp file, fsync, os.replace) after each accepted
change. A file that cannot be read is moved aside to ``<path>.bad`` and reported, never
silently lost.
Nothing here does network I/O; the MAVLink protocol lives in :mod:`fc.vehicle.services.params`.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

from common.atomic import write_atomic
from common.parameters import PARAMS, SPEC_BY_NAME, ParamSpec, defaults

log = logging.getLogger(__name__)

Listener = Callable[[str, float], None]
FILE_VERSION = 1


def quarantine(path: Path) -> Path:
    """Move an unreadable file aside to ``<path>.bad`` (replacing an older .bad); return it."""
    bad = path.with_name(path.name + ".bad")
    os.replace(path, bad)
    return bad


class ParamRegistry:
    """Every FC parameter's live value, in declaration order (the MAVLink param_index).

    ``warnings`` collects what went wrong while loading (corrupt file, unknown ids, values
    out of range) so the FC can report it over STATUSTEXT.
    """

    def __init__(self, path: Path | None = None, specs: tuple[ParamSpec, ...] = PARAMS) -> None:
        self.path = Path(path) if path is not None else None
        self._specs = specs
        self._spec_by_name = SPEC_BY_NAME if specs is PARAMS else {s.name: s for s in specs}
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._values = defaults() if specs is PARAMS else {s.name: float(s.default)
                                                            for s in specs}
        self._listeners: list[Listener] = []
        self.warnings: list[str] = []
        self.listener_errors = 0
        self.save_errors = 0
        if self.path is not None and self.path.exists():
            self._load(self.path)

    # --- loading / saving ------------------------------------------------------------------

    def _warn(self, text: str) -> None:
        log.warning("%s", text)
        self.warnings.append(text)

    def _load(self, path: Path) -> None:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            values = doc["params"]
            if not isinstance(values, dict):
                raise ValueError("'params' is not an object")
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError,
                RecursionError) as exc:  # RecursionError: JSON nested too deeply
            try:
                bad = quarantine(path)
                where = f"kept as {bad}"
            except OSError as exc2:
                where = f"could not be moved aside ({exc2})"
            self._warn(f"parameter file {path} unreadable ({exc}); defaults used, file {where}")
            return
        for name, value in values.items():
            spec = self._spec_by_name.get(name)
            if spec is None:
                self._warn(f"parameter file {path}: unknown parameter {name!r} ignored")
                continue
            problem = spec.check(value)
            if problem is not None:
                self._warn(f"parameter file {path}: {problem}; default {spec.default:g} used")
                continue
            self._values[name] = float(value)

    def save(self) -> None:
        """Write all values atomically (no-op without a path). Raises OSError on failure."""
        if self.path is None:
            return
        doc = {"version": FILE_VERSION, "params": self._values}
        write_atomic(self.path, json.dumps(doc, indent=1, sort_keys=True) + "\n")

    # --- access ----------------------------------------------------------------------------

    @property
    def count(self) -> int:
        return len(self._specs)

    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self._specs)

    def spec(self, name: str) -> ParamSpec:
        return self._spec_by_name[name]

    def get(self, name: str) -> float:
        """Current value; KeyError for an unknown id."""
        return self._values[name]

    def values(self) -> dict[str, float]:
        """A copy of every value by id."""
        return dict(self._values)

    def index_of(self, name: str) -> int | None:
        """param_index of ``name``, None when unknown."""
        return self._index.get(name)

    def by_index(self, index: int) -> tuple[str, float] | None:
        """(id, value) at ``index``, None when out of range."""
        if not (0 <= index < len(self._specs)):
            return None
        name = self._specs[index].name
        return name, self._values[name]

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Validate and apply. Returns (accepted, message); a refused value leaves the old one.

        An accepted value is saved at once. A value that cannot be saved (a full disk, an
        I/O error) is refused: the old value stays, in memory and in the file, so what the
        vehicle flies is what it would come back up with after a restart.
        """
        spec = self._spec_by_name.get(name)
        if spec is None:
            return False, f"unknown parameter {name!r}"
        problem = spec.check(value)
        if problem is not None:
            return False, problem
        value = float(value)
        old = self._values[name]
        changed = old != value
        self._values[name] = value
        try:
            self.save()
        except OSError as exc:
            self.save_errors += 1
            log.error("saving parameters to %s failed: %s", self.path, exc)
            if changed:
                self._values[name] = old
                return False, f"{name}: not saved ({exc.strerror or exc}); kept {old:g}"
        message = f"{name} = {value:g}"
        if changed:
            self._notify(name, value)
        return True, message

    # --- listeners -------------------------------------------------------------------------

    def add_listener(self, callback: Listener) -> None:
        """Call ``callback(name, value)`` after each accepted change."""
        self._listeners.append(callback)

    def _notify(self, name: str, value: float) -> None:
        for cb in list(self._listeners):
            try:
                cb(name, value)
            except Exception:  # a listener must not break the parameter protocol
                self.listener_errors += 1
                log.exception("parameter listener %r failed on %s", cb, name)
