"""Shared fixtures. The numba kernels are compiled (or loaded from numba's on-disk cache) once
per test session, here, rather than inside whichever test happens to run first."""

from __future__ import annotations

import multiprocessing.util
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn

import numpy as np
import pytest

from groundstation.sitl import runner
from groundstation.sitl.forkserver import FORKSERVER_ENV
from groundstation.sitl.launcher import SIDE_BY_SIDE_ENV
from tests.sitl_helpers import hold_file_lock

# In an xdist worker (make test runs three), other tests' SITLs run beside this one's: no
# lockstep pair polls or pins CPU 0 unless its test asks (groundstation.sitl.launcher).
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault(SIDE_BY_SIDE_ENV, "1")

# Tests under these folders start real processes (or real fuzzers); `pytest -m "not process"`
# runs the rest: the pure core and the protocol logic over the in-memory link.
_PROCESS_DIRS = ("process", "fuzz")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if Path(item.fspath).parent.name in _PROCESS_DIRS:
            item.add_marker(pytest.mark.process)


def pytest_configure(config: pytest.Config) -> None:
    """matplotlib's font list is built on its first import on a machine (it runs fc-list):
    built here, before any test, so that a unit test that plots does not start that child
    (the guard below would fail it) on a fresh home directory."""
    import matplotlib.font_manager  # noqa: F401


@pytest.fixture(autouse=True)
def _children_only_in_process_tests(request: pytest.FixtureRequest,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A test without the ``process`` marker may not start a child process, so `pytest -m
    "not process"` stays free of real processes: every way a child is made (subprocess.Popen,
    which groundstation.sitl.runner and subprocess.run use; os.fork and os.posix_spawn;
    multiprocessing's spawn and forkserver) fails the test here."""
    if request.node.get_closest_marker("process") is not None:
        return
    node = request.node.nodeid

    def refuse(what: object) -> NoReturn:
        pytest.fail(f"{node} starts a child process ({what!r}) without @pytest.mark.process "
                    "(or move it to tests/process)", pytrace=False)

    monkeypatch.setattr(subprocess.Popen, "_execute_child",
                        lambda self, args, *rest: refuse(args))
    monkeypatch.setattr(os, "fork", lambda: refuse("os.fork"))
    for name in ("posix_spawn", "posix_spawnp"):
        if hasattr(os, name):
            monkeypatch.setattr(os, name, lambda path, *rest: refuse(path))
    monkeypatch.setattr(multiprocessing.util, "spawnv_passfds",
                        lambda path, args, *rest: refuse(args))


# `make test` runs the tests in several pytest-xdist workers at once. A test marked
# ``fixed_ports(P, ...)`` needs ports other tests use too (a default a user relies on, such as
# the Zenoh hub's 7447 or MAVSDK's 14540): it holds a lock file per port, shared by every
# worker, for as long as it runs, so that two such tests never overlap.
FIXED_PORT_LOCKS = Path(tempfile.gettempdir()) / "quad-sitl-test-fixed-ports"
FIXED_PORT_WAIT_S = 600.0  # the longest holder runs about a minute


@pytest.fixture(autouse=True)
def _fixed_ports_held(request: pytest.FixtureRequest) -> Iterator[None]:
    mark = request.node.get_closest_marker("fixed_ports")
    if mark is None:
        yield
        return
    FIXED_PORT_LOCKS.mkdir(exist_ok=True)
    held = [_hold_port_lock(int(port)) for port in sorted(mark.args)]
    try:
        yield
    finally:
        for fd in held:
            os.close(fd)  # closing the descriptor releases its lock


def _hold_port_lock(port: int) -> int:
    return hold_file_lock(FIXED_PORT_LOCKS / f"{port}.lock", FIXED_PORT_WAIT_S, f"port {port}")


@pytest.fixture(scope="session")
def kernels_warm() -> None:
    from common.frames import Home
    from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
    from fc.vehicle.flight import Flight
    from fc.vehicle.params import ParamRegistry
    from groundstation.tuning.scenarios import hover
    from groundstation.tuning.sim import evaluate_batch, simulate

    g = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
    scn = hover(duration_s=0.1)
    simulate(scn, g)
    evaluate_batch(scn, g[None, :])
    # The FC's own kernels too, so that no FC process compiles them before its READY.
    Flight(ParamRegistry(), Home()).warm_up()


# A process test's FCs and plants are forked by one fork server per worker, which has
# imported them and loaded their kernels once (groundstation.sitl.forkserver), which spares
# each its start-up (bench/RESULTS.md, "The suite's time"). A test that reads its children's command
# lines from /proc (they show the server's) is marked ``fresh_processes``.
@pytest.fixture(scope="session", autouse=True)
def _forkserver(request: pytest.FixtureRequest,
                tmp_path_factory: pytest.TempPathFactory) -> Iterator[str | None]:
    """Started first, when this run has process tests (module fixtures that start a
    vehicle come before any test's own fixtures); named in the environment until the end."""
    if not any(item.get_closest_marker("process") for item in request.session.items):
        yield None
        return
    with runner.forked_children(tmp_path_factory.mktemp("forkserver")) as socket_path:
        assert socket_path is not None, f"{FORKSERVER_ENV} was set before the tests ran"
        yield socket_path


@pytest.fixture(autouse=True)
def _environment_restored() -> Iterator[None]:
    """Each test starts from the worker's environment: a library may change it for good
    (distributed's Nanny sets PYTHONHASHSEED, and a fork server refuses to fork a child
    whose start-up variables are not its own)."""
    saved = dict(os.environ)
    yield
    if os.environ != saved:
        os.environ.clear()
        os.environ.update(saved)


@pytest.fixture(autouse=True)
def _children_forked(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Hidden from a test that may not start children, or that wants them exec'd."""
    if request.node.get_closest_marker("process") is None \
            or request.node.get_closest_marker("fresh_processes") is not None:
        monkeypatch.delenv(FORKSERVER_ENV, raising=False)
