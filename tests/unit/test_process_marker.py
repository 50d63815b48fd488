"""The conftest guard: a test without the ``process`` marker cannot start a child, however it
tries; a marked one can."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys

import pytest

from groundstation.sitl import runner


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
