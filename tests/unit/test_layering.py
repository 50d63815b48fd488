"""The layout holds: which package may import which (DESIGN section 2, the README's layout
section carries the same table), no import cycle between project modules, no product file
over MAX_LINES unless it says it is one cohesive thing.

A static walk: every ``import`` and ``from ... import`` of every module of the project
packages, inside functions too, relative imports resolved (``from . import x`` in
``fc/core/smc.py`` is ``fc.core.x``), and ``from pkg import name`` counted as an import of
the submodule ``pkg.name`` when there is one. The checker is shown failing on wrong imports
at the end."""

from __future__ import annotations

import ast
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("common", "fc", "sim_plant", "groundstation", "missions")
MAX_LINES = 450
COHESIVE = "cohesive"  # the word a longer file's module docstring uses to say it is one thing

# What a module without I/O may not import: sockets, event loops, a clock, children,
# threads, and the two transports (and the project halves that wrap them).
IO = ("socket", "selectors", "asyncio", "time", "subprocess", "threading", "zenoh",
      "pymavlink", "common.mavlink", "common.telemetry")


@dataclass(frozen=True)
class Rule:
    """Modules in ``scope`` ("" is every project module; a name covers its submodules),
    except those in ``exempt``, may not import anything in ``forbid``; when ``only`` is
    given, the project modules they import (outside their own scope) must be in it."""

    scope: str
    why: str
    forbid: tuple[str, ...] = ()
    only: tuple[str, ...] | None = None
    exempt: tuple[str, ...] = ()


# The allowed-imports table. Standard library and third-party packages are free unless a
# rule names them.
RULES = (
    Rule("common", "common is shared by every process and knows none of them",
         forbid=("fc", "sim_plant", "groundstation", "missions")),
    Rule("", "pymavlink is imported in one place", forbid=("pymavlink",),
         exempt=("common.mavlink",)),
    Rule("", "zenoh is imported in one place", forbid=("zenoh",), exempt=("common.telemetry",)),
    Rule("missions", "missions is data and its formats: it builds on common only",
         forbid=("fc", "sim_plant", "groundstation")),
    Rule("sim_plant", "the plant builds on common only", forbid=("fc", "groundstation",
                                                                 "missions")),
    Rule("sim_plant.params", "the plant's parameters are pure", forbid=IO),
    Rule("sim_plant.dynamics", "the plant's dynamics are pure", forbid=IO),
    Rule("fc.core", "the FC's core is pure: no I/O, and only pure building blocks",
         forbid=IO, only=("common", "missions.model", "sim_plant.params")),
    Rule("fc.vehicle", "the vehicle has no sockets and no clock; the process feeds it",
         forbid=("socket", "selectors", "time", "subprocess", "fc.process")),
    Rule("fc", "the FC never depends on a ground station", forbid=("groundstation",)),
    Rule("groundstation", "the ground station reaches the FC over MAVLink and Zenoh only "
         "(and its pure core, for offline rollouts)",
         forbid=("fc.vehicle", "fc.process", "fc.telemetry", "fc.__main__")),
)


# --- reading the imports --------------------------------------------------------------------

def project_modules(root: Path = ROOT, packages: Iterable[str] = PROJECT) -> dict[str, Path]:
    """Every module of ``packages`` under ``root``: dotted name -> file."""
    found: dict[str, Path] = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


@dataclass(frozen=True)
class Import:
    name: str  # the imported module (resolved, absolute)
    line: int
    top_level: bool  # run when the module is imported (not inside a function)


def _under_function(tree: ast.Module) -> set[int]:
    """ids of the import nodes inside a function body (run when called, not on import)."""
    inner: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            inner.update(id(n) for n in ast.walk(node) if isinstance(n, (ast.Import,
                                                                         ast.ImportFrom)))
    return inner


def imports_in(source: str, module: str, is_package: bool,
               known: Iterable[str] = ()) -> list[Import]:
    """The imports of ``module`` (whose source is ``source``), resolved against the module
    names in ``known`` (for ``from pkg import submodule``)."""
    known = set(known)
    tree = ast.parse(source)
    inner = _under_function(tree)
    package = module if is_package else module.rpartition(".")[0]
    out: list[Import] = []
    for node in ast.walk(tree):
        top = id(node) not in inner
        if isinstance(node, ast.Import):
            out.extend(Import(a.name, node.lineno, top) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".") if package else []
                if node.level > 1:
                    base_parts = base_parts[:len(base_parts) - (node.level - 1)]
                base = ".".join([*base_parts, *([node.module] if node.module else [])])
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.append(Import(sub if sub in known else base, node.lineno, top))
    return out


def all_imports(root: Path = ROOT, packages: Iterable[str] = PROJECT
                ) -> dict[str, list[Import]]:
    mods = project_modules(root, packages)
    return {m: imports_in(p.read_text(), m, p.name == "__init__.py", mods)
            for m, p in mods.items()}


# --- the rules ------------------------------------------------------------------------------

def _within(name: str, prefix: str) -> bool:
    return prefix == "" or name == prefix or name.startswith(prefix + ".")


def violations(module: str, imports: Iterable[Import], rules: Iterable[Rule] = RULES
               ) -> list[str]:
    """What ``module`` imports against the table, one message per import and rule."""
    bad: list[str] = []
    for imp in imports:
        for r in rules:
            if not _within(module, r.scope) or any(_within(module, e) for e in r.exempt):
                continue
            if any(_within(imp.name, f) for f in r.forbid):
                bad.append(f"{module}:{imp.line} imports {imp.name} ({r.why})")
            elif (r.only is not None and imp.name.split(".")[0] in PROJECT
                  and not _within(imp.name, r.scope)
                  and not any(_within(imp.name, o) for o in r.only)):
                bad.append(f"{module}:{imp.line} imports {imp.name}: {r.scope} may import "
                           f"only {', '.join(r.only)} ({r.why})")
    return bad


def test_every_import_is_allowed_by_the_table() -> None:
    bad = [v for m, imps in sorted(all_imports().items()) for v in violations(m, imps)]
    assert not bad, "imports against the layering table:\n" + "\n".join(bad)


# --- cycles ---------------------------------------------------------------------------------

def import_graph(imports: dict[str, list[Import]]) -> dict[str, set[str]]:
    """Module -> the project modules it imports when it is imported (top-level imports)."""
    graph: dict[str, set[str]] = {m: set() for m in imports}
    for m, imps in imports.items():
        for imp in imps:
            target = imp.name
            while target and target not in graph:  # a name inside a module: the module
                target = target.rpartition(".")[0]
            if imp.top_level and target and target != m:
                graph[m].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp: list[str] = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_no_import_cycle_between_project_modules() -> None:
    found = cycles(import_graph(all_imports()))
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


# --- file size ------------------------------------------------------------------------------

def too_long(files: Iterable[Path], max_lines: int = MAX_LINES) -> Iterator[str]:
    """Files over ``max_lines`` whose module docstring does not say they are one cohesive
    thing."""
    for path in files:
        text = path.read_text()
        n = len(text.splitlines())
        if n > max_lines:
            doc = ast.get_docstring(ast.parse(text)) or ""
            if COHESIVE not in doc.lower():
                yield f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {n}"


def test_no_long_file_unless_one_cohesive_thing() -> None:
    bad = list(too_long(project_modules().values()))
    assert not bad, (f"over {MAX_LINES} lines, and the docstring does not say why it is one "
                     "cohesive thing:\n" + "\n".join(bad))


# --- the checker can fail -------------------------------------------------------------------

KNOWN = set(project_modules())


@pytest.mark.parametrize("module, source, expect", [
    ("fc.core.fake", "from groundstation.gcs import cli\n", "imports groundstation.gcs.cli"),
    ("fc.core.fake", "from ..vehicle import flight\n", "imports fc.vehicle.flight"),
    ("fc.core.fake", "def f():\n    import socket\n", "imports socket"),
    ("fc.core.fake", "from missions.plan import read_plan\n", "may import only"),
    ("common.fake", "from fc.core import smc\n", "imports fc.core.smc"),
    ("missions.fake", "import pymavlink.mavutil\n", "imports pymavlink.mavutil"),
    ("groundstation.gcs.fake", "from fc.vehicle.security import x\n",
     "imports fc.vehicle.security"),
    ("fc.vehicle.fake", "import time\n", "imports time"),
])
def test_the_checker_reports_a_wrong_import(module: str, source: str, expect: str) -> None:
    found = violations(module, imports_in(source, module, False, KNOWN))
    assert any(expect in v for v in found), found


def test_the_checker_passes_an_allowed_import() -> None:
    src = "from common.frames import x\nfrom . import mixer\nfrom missions.model import y\n"
    assert violations("fc.core.fake", imports_in(src, "fc.core.fake", False, KNOWN)) == []
    assert violations("common.mavlink.fake", imports_in("import pymavlink\n",
                                                        "common.mavlink.fake", False)) == []


def test_a_cycle_is_found_and_named(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg import b\n")
    (pkg / "b.py").write_text("from . import c\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    (pkg / "d.py").write_text("from pkg import a\ndef later():\n    from pkg import d\n")
    assert cycles(import_graph(all_imports(tmp_path, ["pkg"]))) == [["pkg.a", "pkg.b",
                                                                      "pkg.c"]]


def test_a_long_file_is_listed_unless_cohesive(tmp_path: Path) -> None:
    long, ok = tmp_path / "long.py", tmp_path / "ok.py"
    long.write_text('"""Two things."""\n' + "x = 1\n" * MAX_LINES)
    ok.write_text('"""One cohesive thing: the codec."""\n' + "x = 1\n" * MAX_LINES)
    assert [line.split(":")[-1].strip() for line in too_long([long, ok])] == [str(MAX_LINES + 1)]
