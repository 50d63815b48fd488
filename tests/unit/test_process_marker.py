"""The conftest guards: a test without the ``process`` marker cannot start a child, however it
tries; a marked one can. A test marked ``fixed_ports`` holds its ports' lock files, which
exclude any other holder (another xdist worker's test) until it ends."""

from __future__ import annotations

import fcntl
import multiprocessing
import os
import subprocess
import sys

import pytest

from groundstation.sitl import runner
from tests import conftest


def test_an_unmarked_test_may_not_start_a_child() -> None:
    with pytest.raises(pytest.fail.Exception, match="without @pytest.mark.process"):
        subprocess.run([sys.executable, "-c", "pass"], check=True)
    with pytest.raises(pytest.fail.Exception, match="without @pytest.mark.process"):
        runner.spawn("child", ["this_module_is_never_imported"])


@pytest.mark.process
def test_a_marked_test_may() -> None:
    assert runner.run(["json.tool", "--help"], 30.0).returncode == 0


def test_nor_through_multiprocessing_or_fork() -> None:
    ctx = multiprocessing.get_context("spawn")
    with pytest.raises(pytest.fail.Exception, match="without @pytest.mark.process"):
        ctx.Process(target=print).start()
    with pytest.raises(pytest.fail.Exception, match="without @pytest.mark.process"):
        os.fork()


@pytest.mark.fixed_ports(47001, 47002)
def test_a_fixed_ports_test_holds_each_ports_lock_while_it_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    for port in (47001, 47002):
        fd = os.open(conftest.FIXED_PORT_LOCKS / f"{port}.lock", os.O_RDWR)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    monkeypatch.setattr(conftest, "FIXED_PORT_WAIT_S", 0.3)
    with pytest.raises(pytest.fail.Exception, match="port 47001: another test held it"):
        conftest._hold_port_lock(47001)
    os.close(conftest._hold_port_lock(47003))  # a port no one holds: taken at once
