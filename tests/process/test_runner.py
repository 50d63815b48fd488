"""groundstation.sitl.runner, the one way children are started: lines written together are
each found (the buffered-readline-after-select trap), deadlines hold, errors carry the
child's output, and a child is ended by its PID even when it ignores SIGTERM."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from groundstation.sitl import runner

pytestmark = pytest.mark.timeout(60)


def script(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "child.py"
    path.write_text("import os, signal, sys, time\n" + body)
    return path


def test_lines_written_at_once_are_each_found(tmp_path: Path) -> None:
    # One write, three lines, then silence: a buffered readline after select would take all
    # three into its buffer and wait on select for a fourth that never comes.
    child = runner.spawn("burst", [], script=script(tmp_path, (
        "os.write(1, b'one\\nREADY port=7 log=/x\\nthree\\n')\n"
        "time.sleep(30)\n")))
    with child:
        assert child.wait_ready(5.0) == {"port": "7", "log": "/x"}
        line, _ = child.wait_line("three", 1.0)
        assert line == "three"
        assert child.lines() == ["one", "READY port=7 log=/x", "three"]
        assert child.take_pending() == ["one"]
    assert child.returncode is not None


def test_no_line_within_the_deadline_fails_with_the_output(tmp_path: Path) -> None:
    child = runner.spawn("quiet", [], script=script(tmp_path, (
        "print('starting', flush=True)\n"
        "print('a warning', file=sys.stderr, flush=True)\n"
        "time.sleep(30)\n")))
    t0 = time.monotonic()
    with pytest.raises(runner.ProcessFailed) as err:
        child.wait_ready(1.0)
    assert time.monotonic() - t0 < 5.0
    assert "did not say READY within 1 s" in str(err.value)
    assert "starting" in str(err.value) and "a warning" in str(err.value)
    assert child.returncode is not None  # stopped by wait_ready


def test_a_child_that_exits_before_ready_is_reported_with_its_code(tmp_path: Path) -> None:
    child = runner.spawn("dies", [], script=script(tmp_path, (
        "print('bad option', file=sys.stderr)\nsys.exit(2)\n")))
    with pytest.raises(runner.ProcessFailed, match=r"exited \(2\) before READY") as err:
        child.wait_ready(10.0)
    assert "bad option" in str(err.value)


def test_a_child_ignoring_sigterm_is_killed_by_its_pid(tmp_path: Path) -> None:
    child = runner.spawn("stubborn", [], script=script(tmp_path, (
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "print('READY', flush=True)\n"
        "time.sleep(60)\n")))
    child.wait_ready(10.0)
    t0 = time.monotonic()
    assert child.stop(timeout_s=0.5) == -9
    assert time.monotonic() - t0 < 5.0
    assert child.stop() == -9  # twice is fine


def test_children_run_in_the_repository_root_and_import_the_project(tmp_path: Path) -> None:
    child = runner.spawn("where", [], script=script(tmp_path, (
        "import groundstation\n"
        "print('READY cwd=' + os.getcwd(), flush=True)\n")), stderr_path=tmp_path / "e.txt")
    with child:
        assert child.wait_ready(10.0)["cwd"] == str(runner.ROOT)
        assert child.wait_exit(5.0) == 0


def test_a_child_reads_its_stdin(tmp_path: Path) -> None:
    echo = runner.spawn("echo", [], stdin=True, script=script(tmp_path, (
        "for line in sys.stdin:\n    print('got ' + line.strip(), flush=True)\n")))
    with echo:
        echo.send_line("hello")
        assert echo.wait_line("got", 5.0)[0] == "got hello"


def test_a_child_on_a_terminal_of_a_given_size(tmp_path: Path) -> None:
    tty = runner.spawn("tty", [], terminal=(40, 10), script=script(tmp_path, (
        "print(tuple(os.get_terminal_size()), os.isatty(0), flush=True)\n")))
    with tty:
        assert tty.wait_exit(10.0) == 0
    assert b"(40, 10) True" in tty.terminal_output()
