"""The pure core does no I/O: no pymavlink link, no telemetry, no sockets, no zenoh, no clock
(DESIGN section 2). A static walk of the import statements of each pure module and of every
project module it imports in turn (numba itself imports socket; that is not ours)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("common", "fc", "sim_plant", "groundstation", "missions")
PURE = ["sim_plant.params", "sim_plant.dynamics", "fc.core.smc", "fc.core.pid", "fc.core.mixer", "fc.core.control",
        "fc.core.guidance", "fc.core.config", "groundstation.tuning.metrics", "groundstation.tuning.rollout"]
FORBIDDEN = ("common.mavlink", "common.telemetry", "socket", "zenoh", "pymavlink", "selectors",
             "time", "random", "subprocess", "asyncio")


def imports_of(module: str) -> set[str]:
    path = ROOT / (module.replace(".", "/") + ".py")
    if not path.exists():
        path = ROOT / module.replace(".", "/") / "__init__.py"
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


def closure(module: str) -> set[str]:
    seen: set[str] = set()
    todo = [module]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        for imp in imports_of(m):
            if imp.split(".")[0] in PROJECT:
                todo.append(imp)
            else:
                seen.add(imp)
    return seen


@pytest.mark.parametrize("module", PURE)
def test_pure_module_imports_no_io(module: str) -> None:
    bad = sorted(m for m in closure(module)
                 if any(m == f or m.startswith(f + ".") for f in FORBIDDEN))
    assert not bad, f"{module} imports {bad}"


def test_the_walk_sees_a_forbidden_import() -> None:
    # The checker must be able to fail: common.mavlink imports pymavlink.
    if (ROOT / "common/link.py").exists():
        assert any(m.startswith("pymavlink") for m in closure("common.mavlink"))
