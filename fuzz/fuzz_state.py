"""Fuzz target "state": arbitrary bytes as the FC's saved state files, read at start-up by
fc.vehicle.params.ParamRegistry (params.json), fc.vehicle.stores.MissionStore (mission.json)
and fc.vehicle.stores.FenceStore (fence.json).

Loading never raises: a file that cannot be used is moved aside to ``<name>.bad`` with its
bytes intact (never silently lost) and reported in ``warnings``; what is loaded is usable:
every parameter finite and within its declaration (common.parameters), a mission that
validates (missions.validate), a fence that validates (missions.fence).

Input: byte 0 chooses the file (params, mission, fence), the rest is its content.
"""

from __future__ import annotations

import logging
import sys

import atheris

from fuzz._support import Scratch, instrumented

with instrumented(__name__ == "__main__"):
    from common.parameters import PARAMS
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.stores import FenceStore, MissionStore
    from missions.fence import validate_fence
    from missions.validate import validate_mission

SCRATCH = Scratch()


def _load(kind: int, path: object) -> list[str]:
    if kind == 0:
        reg = ParamRegistry(path)  # type: ignore[arg-type]
        for spec in PARAMS:
            value = reg.get(spec.name)
            assert spec.check(value) is None, f"{spec.name} = {value!r} loaded"
        return reg.warnings
    if kind == 1:
        store = MissionStore(path)  # type: ignore[arg-type]
        if store.get():
            validate_mission(store.get())  # MissionError here is a crash: a bad mission loaded
        return store.warnings
    fences = FenceStore(path)  # type: ignore[arg-type]
    validate_fence(fences.get())
    return fences.warnings


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    if not data:
        return
    kind = data[0] % 3
    name = ("params.json", "mission.json", "fence.json")[kind]
    bad = SCRATCH.path / (name + ".bad")
    bad.unlink(missing_ok=True)
    path = SCRATCH.write(name, data[1:])
    warnings = _load(kind, path)
    if not path.exists():  # moved aside: intact, and said so
        assert bad.read_bytes() == data[1:], f"{name} lost"
        assert any("unreadable" in w or "invalid" in w for w in warnings), warnings


def main() -> None:
    for name in ("fc.vehicle.params", "fc.vehicle.stores"):  # a warning per unreadable file
        logging.getLogger(name).disabled = True
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
