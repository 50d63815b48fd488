"""The layout holds: which package may import which (docs/architecture.md section 2; the
README's layout section points there), no import cycle between project modules, no function
of product code longer than MAX_FUNCTION_LINES unless the allowance list names it and says
why, and no citation of a section docs/architecture.md does not have.

A static walk: every ``import`` and ``from ... import`` of every module of the project
packages, inside functions too, relative imports resolved (``from . import x`` in
``fc/core/smc.py`` is ``fc.core.x``), and ``from pkg import name`` counted as an import of
the submodule ``pkg.name`` when there is one. Each checker is shown failing on wrong input
at the end."""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT = ("common", "fc", "sim_plant", "groundstation", "missions")
# A function's length: from its ``def`` line to the last line of its body, docstring,
# comments and blank lines inside it included (decorators not), as ``ast`` gives it. A
# nested function counts towards its outer one too.
MAX_FUNCTION_LINES = 60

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
         forbid=IO, only=("common", "missions.model")),
    Rule("fc.vehicle", "the vehicle has no sockets and no clock; the process feeds it",
         forbid=("socket", "selectors", "time", "subprocess", "fc.process")),
    Rule("fc", "the FC never depends on a ground station, nor on our simulator (it flies "
         "any; the airframe is common's)", forbid=("groundstation", "sim_plant")),
    Rule("groundstation", "the ground station reaches the FC over MAVLink and Zenoh only "
         "(and its pure core, for offline rollouts)",
         forbid=("fc.vehicle", "fc.process", "fc.telemetry", "fc.__main__"),
         exempt=("groundstation.tuning.onplant", "groundstation.sitl.forkserver")),
    Rule("groundstation.sitl.forkserver", "the fork server runs the FC and the plant as "
         "`python -m` would (their process modules imported, their warm-ups run) and "
         "reaches into nothing else of theirs",
         forbid=("fc.vehicle", "fc.telemetry", "fc.core", "fc.__main__", "sim_plant.__main__")),
    Rule("groundstation.tuning.onplant", "the in-process harness flies the FC's Flight, "
         "never its processes", forbid=("fc.process", "fc.telemetry", "fc.__main__")),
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


# --- function length -----------------------------------------------------------------------

@dataclass(frozen=True)
class Allowance:
    """A function allowed past MAX_FUNCTION_LINES: ``name`` is ``module.Qualified.name``;
    ``why`` says what it is and why it stays whole."""

    name: str
    why: str


_KERNEL = ("a compiled kernel that allocates nothing: its steps are the equations' terms in "
           "order on one state array, and numba calls between them would cost in the hot loop")

# Measured on the tree with ``python tests/unit/test_layering.py``; keep it short.
ALLOWED_LONG = (
    Allowance("fc.core.estimator.estimator_update", "the EKF's one per-sample entry: "
              "check, predict, fuse what is new, flags, the 12-state out; " + _KERNEL),
    Allowance("sim_plant.sensors.sensors_sample", "one sample of every sensor from the "
              "true state (IMU, mag, baro, GPS with its latency); " + _KERNEL),
    Allowance("groundstation.tuning.rollout_sensors.rollout_sensed_one", "one candidate's "
              "sensed flight: plant, sensors, wind, EKF and controller in their tick order; "
              + _KERNEL),
    Allowance("fc.core.ekf_math.cov_predict", "P <- F P F^T + Q written out on the 16x16 "
              "error state; " + _KERNEL),
    Allowance("fc.core.ekf_steps._predict", "the nominal-state integration and its "
              "covariance call; " + _KERNEL),
    Allowance("fc.vehicle.streams.Streams.build", "one short branch per streamed message "
              "type; a table of builders is the next step"),
    Allowance("groundstation.gcs.commands.cmd_goto", "validate, stream setpoints, switch to "
              "OFFBOARD, stream until there: a client session read top to bottom"),
)


@dataclass(frozen=True)
class Function:
    name: str  # module.Qualified.name
    where: str  # file:line of the def
    lines: int


def functions_in(source: str, module: str, where: str = "") -> Iterator[Function]:
    """Every function and method of ``source`` with its qualified name and length."""
    def walk(node: ast.AST, prefix: str) -> Iterator[Function]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                qual = prefix + child.name
                n = (child.end_lineno or child.lineno) - child.lineno + 1
                yield Function(f"{module}.{qual}", f"{where}:{child.lineno}", n)
                yield from walk(child, qual + ".")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, prefix + child.name + ".")
            else:
                yield from walk(child, prefix)
    yield from walk(ast.parse(source), "")


def all_functions(root: Path = ROOT, packages: Iterable[str] = PROJECT) -> list[Function]:
    return [f for m, p in project_modules(root, packages).items()
            for f in functions_in(p.read_text(), m, str(p.relative_to(root)))]


def too_long(functions: Iterable[Function], allowed: Iterable[Allowance] = ALLOWED_LONG,
             max_lines: int = MAX_FUNCTION_LINES) -> list[str]:
    """The functions over ``max_lines`` that ``allowed`` does not name."""
    names = {a.name for a in allowed}
    return [f"{f.where} {f.name}: {f.lines} lines" for f in functions
            if f.lines > max_lines and f.name not in names]


def unneeded(functions: Iterable[Function], allowed: Iterable[Allowance] = ALLOWED_LONG,
             max_lines: int = MAX_FUNCTION_LINES) -> list[str]:
    """Allowances naming no function, or a function now short enough."""
    lengths = {f.name: f.lines for f in functions}
    return [f"{a.name}: " + ("no such function" if a.name not in lengths
                             else f"{lengths[a.name]} lines")
            for a in allowed if lengths.get(a.name, 0) <= max_lines]


def test_no_function_longer_than_the_limit_unless_allowed() -> None:
    bad = too_long(all_functions())
    assert not bad, (f"over {MAX_FUNCTION_LINES} lines (cut it into named steps, or add it to "
                     "ALLOWED_LONG saying why):\n" + "\n".join(bad))


def test_every_allowance_is_still_needed() -> None:
    stale = unneeded(all_functions())
    assert not stale, "remove from ALLOWED_LONG:\n" + "\n".join(stale)


# --- citations of the architecture page --------------------------------------------------------

ARCHITECTURE = ROOT / "docs" / "architecture.md"
CITING = (*PROJECT, "fuzz", "bench", "tests")
# "docs/architecture.md section 4", also broken over the lines of a comment
CITATION = re.compile(r"docs/architecture\.md(?:\s|#)*section\s+(\d+)")


def sections(page: str) -> set[int]:
    """The numbers of the page's numbered sections (``## 4. The plant``)."""
    return {int(n) for n in re.findall(r"^## (\d+)\. ", page, re.MULTILINE)}


def dangling_citations(files: Iterable[Path], known: set[int]) -> list[str]:
    """Citations of a section number the page does not have, as ``file:line: section N``."""
    bad = []
    for path in files:
        text = path.read_text(errors="replace")
        for m in CITATION.finditer(text):
            if int(m.group(1)) not in known:
                line = text.count("\n", 0, m.start()) + 1
                bad.append(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:"
                           f"{line}: section {m.group(1)}")
    return bad


def test_every_citation_of_the_architecture_page_names_one_of_its_sections() -> None:
    files = [p for d in CITING for p in sorted((ROOT / d).rglob("*"))
             if p.suffix in (".py", ".md", ".parm") and "__pycache__" not in p.parts]
    bad = dangling_citations([*files, ROOT / "README.md"], sections(ARCHITECTURE.read_text()))
    assert not bad, "citations of docs/architecture.md sections it does not have:\n" + \
        "\n".join(bad)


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


def _function(name: str, body_lines: int, indent: str = "") -> str:
    """Source of a function ``name`` whose def-to-end length is ``body_lines + 1``."""
    return f"{indent}def {name}():\n" + f"{indent}    x = 1\n" * body_lines


def test_a_long_function_is_listed_unless_allowed() -> None:
    n = MAX_FUNCTION_LINES
    src = (_function("long", n) + _function("fits", n - 1)
           + "class Box:\n" + _function("method", n, "    ")
           + "def outer():\n" + _function("inner", n, "    "))
    found = list(functions_in(src, "pkg.mod", "pkg/mod.py"))
    assert {f.name: f.lines for f in found}["pkg.mod.fits"] == n
    bad = too_long(found, allowed=())
    assert [b.split()[1] for b in bad] == ["pkg.mod.long:", "pkg.mod.Box.method:",
                                           "pkg.mod.outer:", "pkg.mod.outer.inner:"]
    assert bad[0] == f"pkg/mod.py:1 pkg.mod.long: {n + 1} lines"
    allowed = [Allowance("pkg.mod.Box.method", "a test"), Allowance("pkg.mod.gone", "a test"),
               Allowance("pkg.mod.fits", "a test")]
    assert "pkg.mod.Box.method:" not in [b.split()[1] for b in too_long(found, allowed)]
    assert unneeded(found, allowed) == ["pkg.mod.gone: no such function",
                                        f"pkg.mod.fits: {n} lines"]


def test_a_citation_of_a_missing_section_is_named(tmp_path: Path) -> None:
    page = "# A\n\n## 1. One\n\n## 2. Two\n### 2.1 not a section\n"
    assert sections(page) == {1, 2}
    src = tmp_path / "m.py"
    src.write_text('"""(docs/architecture.md section 2)."""\n# see docs/architecture.md\n'
                   "# section 3 and docs/architecture.md section 1\n")
    assert [b.split(": ", 1)[1] for b in dangling_citations([src], sections(page))] == \
        ["section 3"]


if __name__ == "__main__":  # print the current long functions, to recompute ALLOWED_LONG
    for f in sorted(all_functions(), key=lambda f: -f.lines):
        if f.lines > MAX_FUNCTION_LINES:
            print(f"{f.lines:4d} {f.name} ({f.where})")
