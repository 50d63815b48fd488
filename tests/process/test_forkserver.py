"""The fork server (groundstation.sitl.forkserver): an FC or a plant forked by it is the
child an exec would have made (the same output, exit code, descriptors and flight); what it
cannot start the same way is started with Popen."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from common.mavlink import read_tlog
from groundstation.sitl import launcher, runner
from groundstation.sitl.forkserver import FORKSERVER_ENV, ForkedChild
from groundstation.tuning.scenarios import scenario_named

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("kernels_warm")]
ROOT = Path(__file__).resolve().parents[2]
GAINS = str(ROOT / "missions/gains/paper-pso.parm")


def _both(args: list[str], tmp: Path, server: str, wait_s: float = 30.0
          ) -> list[tuple[int | None, list[str], str]]:
    """(exit code, stdout lines, stderr) of ``python -m <args>`` forked, then exec'd."""
    out = []
    for env, kind in (({FORKSERVER_ENV: server}, ForkedChild), ({FORKSERVER_ENV: ""},
                                                               subprocess.Popen)):
        child = runner.spawn(f"{args[0]}-{kind.__name__}", args, env=env,
                             stderr_path=tmp / f"{kind.__name__}.stderr")
        assert isinstance(child.proc, kind)
        code = child.finish(wait_s)
        out.append((code, child.lines(), child.stderr_now()))
    return out


def test_a_forked_child_prints_and_exits_as_an_execd_one(tmp_path: Path,
                                                         _forkserver: str) -> None:
    forked, execd = _both(["sim_plant", "--help"], tmp_path, _forkserver)
    assert forked == execd and forked[0] == 0 and any("--port" in s for s in forked[1])
    forked, execd = _both(["fc", "--no-such-option"], tmp_path, _forkserver)
    assert forked == execd and forked[0] == 2 and "--no-such-option" in forked[2]


def _settled_fds(proc: psutil.Process, deadline_s: float = 5.0) -> int:
    """The process's descriptor count once two reads 0.2 s apart agree: after READY its
    threads may still be opening theirs (a loaded machine lets them run late)."""
    end = time.monotonic() + deadline_s
    n = proc.num_fds()
    while time.monotonic() < end:
        time.sleep(0.2)
        m = proc.num_fds()
        if m == n:
            return n
        n = m
    return n


def _fd_targets(pid: int) -> list[str]:
    """What a process's descriptors are (their /proc links), for a failure's message."""
    out = []
    for fd in sorted(os.listdir(f"/proc/{pid}/fd"), key=int):
        try:
            out.append(f"{fd}:{os.readlink(f'/proc/{pid}/fd/{fd}')}")
        except OSError:
            out.append(f"{fd}:?")
    return out


def _only_in(a: list[str], b: list[str]) -> list[str]:
    """The descriptors of ``a`` whose kind (a socket, a pipe, a file by name) ``b`` lacks."""
    def kind(link: str) -> str:
        target = link.split(":", 1)[1]
        return target.split("[")[0] if target.endswith("]") else Path(target).name
    rest = [kind(x) for x in b]
    out = []
    for x in a:
        if kind(x) in rest:
            rest.remove(kind(x))
        else:
            out.append(x)
    return out


def test_a_forked_fc_has_the_descriptors_and_the_end_of_an_execd_one(
        tmp_path: Path, _forkserver: str) -> None:
    """Ready on the same descriptors (none of the server's), on its CPU, ended by SIGTERM
    and then SIGKILL with the exit codes an exec'd FC gives."""
    got, what = [], {}
    for env, name in (({FORKSERVER_ENV: _forkserver}, "forked"), ({FORKSERVER_ENV: ""}, "execd")):
        args = ["fc", "--plant", "127.0.0.1:9", "--sysid", "1", "--gcs-target", "none",
                "--api-target", "none", "--state-dir", str(tmp_path / name)]
        child = runner.spawn(name, args, env=env, stderr_path=tmp_path / f"{name}.stderr",
                             cpu=1)
        with child:
            child.wait_ready(30.0)
            fc = psutil.Process(child.pid)
            fds = _settled_fds(fc)
            cpus = fc.cpu_affinity()
            what[name] = _fd_targets(child.pid)
            os.kill(child.pid, signal.SIGTERM)
            code = child.wait_exit(10.0)
        got.append((fds, cpus, code))
    assert got[0] == got[1], (got, _only_in(what["forked"], what["execd"]),
                              _only_in(what["execd"], what["forked"]))
    assert len(got[0][1]) == 1


def test_what_the_server_cannot_honour_is_execd(tmp_path: Path, _forkserver: str) -> None:
    other = runner.spawn("numba-env", ["fc", "--help"], env={
        FORKSERVER_ENV: _forkserver, "NUMBA_OPT": "1"}, stderr_path=tmp_path / "a.stderr")
    not_loaded = runner.spawn("launcher", ["groundstation.sitl.launcher", "--help"],
                              env={FORKSERVER_ENV: _forkserver},
                              stderr_path=tmp_path / "b.stderr")
    gone = runner.spawn("gone", ["fc", "--help"], env={FORKSERVER_ENV: str(tmp_path / "x")},
                        stderr_path=tmp_path / "c.stderr")
    for child in (other, not_loaded, gone):
        assert isinstance(child.proc, subprocess.Popen)
        assert child.finish(30.0) == 0 and child.lines()


def _flight(report: Path) -> tuple[dict[str, object], list[bytes]]:
    """report.json's SITL figures and every state's payload in the scenario (its sequence
    number counts the wall-clock streams; the landing after the scenario is
    commanded at a wall-clock moment: no two runs land on the same tick)."""
    sitl = json.loads((report / "report.json").read_text())["sitl"]
    (log,) = (report / "sitl" / "vehicle1" / "logs").glob("*.tlog")
    end_us = scenario_named("hover").duration_s * 1e6
    states = [bytes(m.get_payload()) for _, m in read_tlog(log, ["HIL_STATE_QUATERNION"])
              if m.time_usec <= end_us]
    return sitl, states


def test_a_lockstep_flight_of_forked_children_is_the_execd_ones_bit_for_bit(
        tmp_path: Path, _forkserver: str, monkeypatch: pytest.MonkeyPatch) -> None:
    flights = []
    for name, server in (("forked", _forkserver), ("execd", "")):
        monkeypatch.setenv(FORKSERVER_ENV, server)
        report = tmp_path / name
        assert launcher.main(["fly", "hover", "--gains", GAINS, "--report", str(report)]) == 0
        flights.append(_flight(report))
    (sitl_f, states_f), (sitl_e, states_e) = flights
    assert sitl_f == sitl_e
    assert len(states_f) > 9000 and states_f == states_e


def test_forked_children_serves_its_block_and_ends_its_server(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """What `quad-sitl campaign` does for its flights, when no server is named yet."""
    monkeypatch.delenv(FORKSERVER_ENV)
    with runner.forked_children(tmp_path) as socket_path:
        assert socket_path is not None and os.environ[FORKSERVER_ENV] == socket_path
        server = next(p for p in psutil.Process().children()
                      if socket_path in " ".join(p.cmdline()))
        child = runner.spawn("fc", ["fc", "--help"], stderr_path=tmp_path / "fc.stderr")
        assert isinstance(child.proc, ForkedChild) and child.finish(30.0) == 0
        with runner.forked_children(tmp_path / "inner") as inner:
            assert inner is None  # the one already serving is used
    assert FORKSERVER_ENV not in os.environ and not Path(socket_path).exists()
    assert not server.is_running() or server.status() == psutil.STATUS_ZOMBIE


def test_a_malformed_request_is_refused_and_the_server_serves_on(
        tmp_path: Path, _forkserver: str) -> None:
    def ask(payload: bytes, fds: list[int]) -> dict[str, object]:
        with socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET) as conn:
            conn.connect(_forkserver)
            socket.send_fds(conn, [payload], fds)
            return dict(json.loads(conn.recv(65536)))

    null = os.open(os.devnull, os.O_RDWR)
    try:
        three = [null, null, null]
        assert "unreadable" in str(ask(b"\xff not json", three)["refused"])
        assert "needs module" in str(ask(b"[1, 2]", three)["refused"])
        one = ask(json.dumps({"module": "fc"}).encode(), [null])
        assert "descriptors" in str(one["refused"])
        bad_module = {"module": "os", "args": [], "cwd": str(ROOT), "env": {}, "cpus": [0]}
        assert "not preloaded" in str(ask(json.dumps(bad_module).encode(), three)["refused"])
    finally:
        os.close(null)
    child = runner.spawn("fc", ["fc", "--help"], env={FORKSERVER_ENV: _forkserver},
                         stderr_path=tmp_path / "fc.stderr")
    assert isinstance(child.proc, ForkedChild) and child.finish(30.0) == 0
