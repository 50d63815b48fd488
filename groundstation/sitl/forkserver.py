"""A fork server for SITL children: a process that has imported the FC's and the plant's
modules and loaded their cached kernels once, and forks a child for each ``python -m fc``
or ``python -m sim_plant`` asked of it.

Every such child starts by importing numpy, numba and the project and then numba's CPU
target and its cached kernels, most of its start-up CPU (bench/RESULTS.md, "The suite's
time"); a test suite starts a few hundred. A child forked from here skips all of that and
is otherwise the same process: its own PID, the caller's stdin, stdout and stderr, its
environment, working directory and CPU, ended by its PID. What differs from an exec'd one
is that ``/proc/PID/cmdline`` shows this server's command line; a test that reads it asks
for fresh processes.

:func:`groundstation.sitl.runner.spawn` uses it when ``QUAD_SITL_FORKSERVER`` names a live
server's socket (the test suite sets it in each worker), for a module this server has
loaded and an environment it can honour (the variables read at interpreter start and by
numba at import are this server's); anything else is started with ``subprocess.Popen``
as before. Python's multiprocessing has a fork server too, but it runs functions, not a
command line with the caller's streams.

Protocol, one SOCK_SEQPACKET connection per child: the request (JSON, with the child's
stdin, stdout and stderr as SCM_RIGHTS descriptors), then the server's replies, each JSON:
``{"pid": N}`` (or ``{"refused": why}``), and when the child has ended ``{"status": S}``
(its raw wait status).

    python -m groundstation.sitl.forkserver SOCKET_PATH
"""

from __future__ import annotations

import atexit
import io
import json
import os
import runpy
import select
import signal
import socket
import subprocess
import sys
import threading
import traceback
from pathlib import Path
from typing import Any, NoReturn

FORKSERVER_ENV = "QUAD_SITL_FORKSERVER"
PRELOADED = ("fc", "sim_plant")
"""The modules a child may be started as (``python -m <module>``)."""
_MESSAGE_BYTES = 1 << 20
_POLL_S = 0.5  # the server's wait between checks that its parent is still there
# What the interpreter and numba read when they start or import: a child whose values differ
# would not be what it asked for, so it is started the usual way.
_START_VARIABLES = ("PYTHONPATH", "PYTHONHASHSEED", "PYTHONOPTIMIZE", "PYTHONSAFEPATH",
                    "PYTHONWARNINGS", "PYTHONDEVMODE", "PYTHONMALLOC", "PYTHONUTF8",
                    "PYTHONIOENCODING", "PYTHONFAULTHANDLER")


def _start_environment(env: dict[str, str]) -> dict[str, str]:
    return {k: v for k, v in env.items() if k in _START_VARIABLES or k.startswith("NUMBA_")}


# --- the server ---------------------------------------------------------------------------


def preload() -> None:
    """Import the children's modules and load their kernels from numba's cache (what
    ``make`` compiled), without starting a Python thread: a thread holding a lock when the
    server forks would leave it held in the child. (numpy's OpenBLAS starts threads of its
    own; it stops and restarts them around a fork, with pthread_atfork.)"""
    import fc.process  # noqa: F401 (what ``python -m fc`` imports)
    import sim_plant.plant  # noqa: F401 (and ``python -m sim_plant``)
    from fc.warm import main as fc_warm
    from sim_plant.warm import main as plant_warm

    plant_warm()
    fc_warm()
    if threading.active_count() != 1:
        raise RuntimeError("the fork server has threads after its preload: it cannot fork")


class Server:
    """Accepts requests on ``path``, forks a child for each, reports each child's end."""

    def __init__(self, path: Path) -> None:
        self.environment = _start_environment(dict(os.environ))
        self.cwd = os.getcwd()
        self.parent = os.getppid()
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.listener.bind(str(path))
        self.listener.listen(64)
        self.wake_r, self.wake_w = os.pipe()
        os.set_blocking(self.wake_w, False)
        signal.signal(signal.SIGCHLD, lambda *_: None)
        signal.set_wakeup_fd(self.wake_w)
        self.children: dict[int, socket.socket] = {}  # child PID -> its caller's connection

    def serve(self) -> None:
        """Until this server's parent has gone (or a signal ends it)."""
        while os.getppid() == self.parent:
            readable, _, _ = select.select([self.listener.fileno(), self.wake_r], [], [],
                                           _POLL_S)
            if self.wake_r in readable:
                os.read(self.wake_r, 4096)
            if self.listener.fileno() in readable:
                self._accept()
            self._reap()

    def _accept(self) -> None:
        conn, _ = self.listener.accept()
        fds: list[int] = []
        try:
            msg, fds, _, _ = socket.recv_fds(conn, _MESSAGE_BYTES, 3)
            request = json.loads(msg)
        except (OSError, ValueError) as exc:  # nothing sent, or not JSON
            for fd in fds:  # the caller's descriptors: kept, every child would inherit them
                os.close(fd)
            _reply(conn, {"refused": f"unreadable request: {exc}"})
            conn.close()
            return
        why = self._refusal(request, fds)
        pid = None
        if why is None:
            try:
                pid = os.fork()
            except OSError as exc:  # out of processes or memory: the caller execs instead
                why = f"fork failed: {exc}"
        if pid == 0:
            self._become_child(conn, request, fds)
        for fd in fds:
            os.close(fd)
        if pid is None:
            print(f"forkserver: refused a request: {why}", file=sys.stderr, flush=True)
            _reply(conn, {"refused": why})
            conn.close()
            return
        self.children[pid] = conn
        _reply(conn, {"pid": pid})

    def _refusal(self, request: Any, fds: list[int]) -> str | None:
        if len(fds) != 3:
            return f"{len(fds)} descriptors sent, not stdin, stdout and stderr"
        if not isinstance(request, dict) or not isinstance(request.get("args"), list) \
                or not isinstance(request.get("env"), dict) or not request.get("cpus"):
            return "a request needs module, args, cwd, env and cpus"
        if request.get("module") not in PRELOADED:
            return f"module {request.get('module')!r} is not preloaded here"
        if request.get("cwd") != self.cwd:
            return f"working directory {request.get('cwd')!r}, this server's is {self.cwd!r}"
        theirs = _start_environment(request["env"])
        if theirs != self.environment:
            differ = sorted(k for k in theirs.keys() | self.environment.keys()
                            if theirs.get(k) != self.environment.get(k))
            return f"start-up variables differ from this server's: {', '.join(differ)}"
        return None

    def _reap(self) -> None:
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            conn = self.children.pop(pid, None)
            if conn is not None:
                _reply(conn, {"status": status})
                conn.close()

    def _become_child(self, conn: socket.socket, request: dict[str, Any],
                      fds: list[int]) -> NoReturn:
        """In the forked child: drop the server's descriptors and signal set-up, take the
        caller's streams, environment, directory and CPU, run the module as __main__."""
        try:
            signal.set_wakeup_fd(-1)
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            for sock in (conn, self.listener, *self.children.values()):
                sock.close()
            os.close(self.wake_r)
            os.close(self.wake_w)
            if request.get("new_session"):
                os.setsid()
            os.sched_setaffinity(0, {int(c) for c in request["cpus"]})
            _take_streams(fds, request["env"])
            os.chdir(request["cwd"])
            os.environ.clear()
            os.environ.update(request["env"])
        except BaseException:  # noqa: BLE001 (nothing of the server may run on in the child)
            traceback.print_exc()
            os._exit(70)
        _run_as_main(request["module"], request["args"])


def _reply(conn: socket.socket, message: dict[str, Any]) -> None:
    try:
        conn.sendall(json.dumps(message).encode())
    except OSError:  # the caller has gone: its child runs on, ended by its PID
        pass


def _take_streams(fds: list[int], env: dict[str, str]) -> None:
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
    for fd in set(fds):
        if fd > 2:
            os.close(fd)
    # As the interpreter makes them: stdout line-buffered on a terminal, stderr always;
    # both written through under PYTHONUNBUFFERED.
    unbuffered = env.get("PYTHONUNBUFFERED", "") not in ("", "0")
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 (the child's, for its life)
    sys.stdout = open(1, "w", closefd=False, buffering=1 if os.isatty(1) else -1)  # noqa: SIM115
    sys.stderr = open(2, "w", closefd=False, buffering=1, errors="backslashreplace")  # noqa: SIM115
    if unbuffered:
        sys.stdout.reconfigure(write_through=True)
        sys.stderr.reconfigure(write_through=True)


def _run_as_main(module: str, args: list[str]) -> NoReturn:
    """``python -m module args``, then Python's own exit: threads joined, atexit, flush."""
    code = 0
    try:
        sys.argv = [module, *args]
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        code = _exit_code(exc.code)
    except BaseException:  # noqa: BLE001 (as the interpreter would: printed, exit 1)
        traceback.print_exc()
        code = 1
    try:
        threading._shutdown()  # type: ignore[attr-defined]
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


def _exit_code(code: object) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


# --- the caller's side --------------------------------------------------------------------


class ForkedChild:
    """What :mod:`groundstation.sitl.runner` needs of a ``subprocess.Popen``, for a child
    of the fork server: its PID, exit code, waits with deadlines, signals, stdin and
    stdout pipes."""

    def __init__(self, conn: socket.socket, pid: int, args: list[str],
                 stdin: io.FileIO | None, stdout: io.FileIO | None) -> None:
        self.conn = conn
        self.pid = pid
        self.args = args
        self.stdin = stdin
        self.stdout = stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self._read_status(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self._read_status(timeout)
        if self.returncode is None:
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        return self.returncode

    def _read_status(self, timeout: float | None) -> None:
        readable, _, _ = select.select([self.conn], [], [], timeout)
        if not readable:
            return
        msg = self.conn.recv(_MESSAGE_BYTES)
        self.conn.close()
        # No message: the server ended before its child; the child's end is unknown here.
        status = json.loads(msg)["status"] if msg else None
        self.returncode = 255 if status is None else os.waitstatus_to_exitcode(status)

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork_child(module_args: list[str], streams: tuple[int, int, int], *, cwd: Path,
               env: dict[str, str], cpus: set[int], new_session: bool
               ) -> tuple[socket.socket, int] | None:
    """Ask the server named by ``env[FORKSERVER_ENV]`` for ``python -m <module_args>``
    on these stdin, stdout and stderr descriptors and ``cpus`` (what an exec'd child
    inherits, or the CPU it is pinned to); (its connection, the child's PID), or
    None if there is no server, it is gone, or it refused (start the child as usual)."""
    path = env.get(FORKSERVER_ENV)
    if not path or not module_args or module_args[0] not in PRELOADED:
        return None
    request = {"module": module_args[0], "args": module_args[1:], "cwd": str(cwd),
               "env": env, "cpus": sorted(cpus), "new_session": new_session}
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        conn.connect(path)
        socket.send_fds(conn, [json.dumps(request).encode()], list(streams))
        reply = json.loads(conn.recv(_MESSAGE_BYTES) or b"{}")
    except (OSError, ValueError):
        conn.close()
        return None
    if "pid" not in reply:
        conn.close()
        return None
    return conn, int(reply["pid"])


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m groundstation.sitl.forkserver SOCKET_PATH", file=sys.stderr)
        return 2
    preload()
    server = Server(Path(args[0]))
    print(f"READY socket={args[0]} pid={os.getpid()}", flush=True)
    server.serve()
    return 0


if __name__ == "__main__":
    sys.exit(main())
