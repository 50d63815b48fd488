"""The one way the project starts a child process (the launcher, the tests and the benches).

A child is ``python -m <module> ...`` (or ``python <script> ...``) run in the repository root
with the root on PYTHONPATH, so it imports this checkout whatever the caller's directory.
Relative paths in its arguments are therefore relative to the root: pass absolute ones.

Its stdout is read by a thread with ``os.read`` on the raw pipe, split into lines here and
handed out by :meth:`Child.wait_line` under a deadline. (A buffered ``readline`` after
``select`` is a trap: the buffer pulls in several lines at once, ``select`` no longer sees
them, and the wait for the next one hangs.) The reader also keeps the pipe drained, so a
chatty child never blocks on a full pipe; every line is kept (the children print a few
lines there, their logs go to files). stderr goes to a file (or into stdout), kept for
error messages. A child is ended by its own PID: SIGTERM, a bounded wait, SIGKILL, a bounded
wait; :class:`Child` is a context manager that does so on exit.

While a fork server is named (``QUAD_SITL_FORKSERVER``, :func:`forked_children`), an FC or
a plant it can start as asked is forked by it instead of exec'd: the same process but for
its start-up cost and its /proc command line (groundstation.sitl.forkserver)."""

from __future__ import annotations

import collections
import contextlib
import fcntl
import os
import pty
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from common.errors import QuadError
from groundstation.sitl.forkserver import FORKSERVER_ENV, PRELOADED, ForkedChild, fork_child

ROOT = Path(__file__).resolve().parents[2]
READY_TIMEOUT_S = 60.0  # the first start compiles the numba kernels (cached afterwards)
FORKSERVER_READY_S = 600.0  # it loads the FC's and the plant's kernels: compiles them if stale
STOP_TIMEOUT_S = 5.0
_JOIN_TIMEOUT_S = 5.0  # a grandchild may hold the pipe open after the child is gone
_CHUNK_BYTES = 65536


class ProcessFailed(QuadError):
    """A child exited or did not print the awaited line in time; carries what it printed."""


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The caller's environment, the repository root first on PYTHONPATH, unbuffered output,
    then ``env`` on top."""
    full = dict(os.environ)
    path = full.get("PYTHONPATH")
    if not path or path.split(os.pathsep)[0] != str(ROOT):  # a child's child: already first
        full["PYTHONPATH"] = str(ROOT) + (os.pathsep + path if path else "")
    full.setdefault("PYTHONUNBUFFERED", "1")
    full.update(env or {})
    return full


class Child:
    """One running child: its stdout lines, its stderr, its READY fields; ended by PID.

    Made by :func:`spawn` (or :func:`start`, which also waits for READY)."""

    def __init__(self, name: str, proc: subprocess.Popen[bytes] | ForkedChild,
                 stderr: IO[bytes] | None,
                 stderr_path: Path | None, terminal_fd: int | None = None) -> None:
        self.name = name
        self.proc = proc
        self.ready: dict[str, str] = {}
        self.stderr_path = stderr_path
        self._stderr = stderr  # our handle on the child's stderr file (None: merged)
        self._stderr_final: str | None = None
        self._cond = threading.Condition()
        self._pending: collections.deque[str] = collections.deque()  # not yet asked for
        self._seen: list[str] = []  # every line, in order
        self._eof = False
        self._stopped = False
        self._terminal_fd = terminal_fd  # the pty's master side, when it runs on one
        self._raw = bytearray()  # everything it drew on its terminal
        if terminal_fd is None:
            assert proc.stdout is not None
            fd = proc.stdout.fileno()
        else:
            fd = terminal_fd
        self._reader = threading.Thread(target=self._read, args=(fd,),
                                        name=f"runner-{name}", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        """Its exit code once it has ended (None while it runs)."""
        return self.proc.poll()

    def _read(self, fd: int) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(fd, _CHUNK_BYTES)
            except OSError:  # EIO: the child closed its terminal
                chunk = b""
            *done, buf = (buf + chunk).split(b"\n")
            with self._cond:
                if self._terminal_fd is not None:
                    self._raw += chunk
                for raw in done:
                    self._add(raw)
                if not chunk:
                    if buf:
                        self._add(buf)
                    self._eof = True
                self._cond.notify_all()
            if not chunk:
                return

    def _add(self, raw: bytes) -> None:
        line = raw.decode(errors="replace").rstrip("\r")
        self._pending.append(line)
        self._seen.append(line)

    # --- output -----------------------------------------------------------------------------

    def wait_line(self, prefix: str, timeout_s: float) -> tuple[str, float]:
        """The first line not yet asked for (already read, or read from now on) that starts
        with ``prefix``, stripped, and when it was read (monotonic); ProcessFailed, with the
        child's output, if none came within ``timeout_s`` or the child closed its stdout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self._pending:
                    if line.strip().startswith(prefix):
                        self._pending.remove(line)
                        return line.strip(), time.monotonic()
                left = deadline - time.monotonic()
                if self._eof or left <= 0:
                    break
                self._cond.wait(left)
        why = "closed its output" if self._eof else f"printed none within {timeout_s:g} s"
        raise ProcessFailed(f"{self.name}: no line {prefix!r}: it {why}\n{self.tail()}")

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> dict[str, str]:
        """Wait for the ``READY key=value ...`` line; its fields (also kept in ``ready``)."""
        try:
            line, _ = self.wait_line("READY", timeout_s)
        except ProcessFailed as exc:
            exited = self._eof
            code = self.stop()
            why = f"exited ({code}) before READY" if exited \
                else f"did not say READY within {timeout_s:g} s"
            raise ProcessFailed(f"{self.name} {why}\n{self.tail()}") from exc
        self.ready = dict(f.split("=", 1) for f in line.split()[1:] if "=" in f)
        return self.ready

    def lines(self) -> list[str]:
        """Every stdout line read so far, asked for or not."""
        with self._cond:
            return list(self._seen)

    def terminal_output(self) -> bytes:
        """Everything it wrote to its terminal so far, escape sequences and all (spawned
        with ``terminal``)."""
        with self._cond:
            return bytes(self._raw)

    def take_pending(self) -> list[str]:
        """The lines not yet asked for; they are handed out once."""
        with self._cond:
            out = list(self._pending)
            self._pending.clear()
            return out

    def stderr_now(self) -> str:
        """What it wrote to stderr so far ("" when stderr is merged into stdout)."""
        if self._stderr_final is not None:
            return self._stderr_final
        if self._stderr is not None and not self._stderr.closed:
            fd = self._stderr.fileno()
            return os.pread(fd, os.fstat(fd).st_size, 0).decode(errors="replace")
        if self.stderr_path is not None and self.stderr_path.exists():
            return self.stderr_path.read_text(errors="replace")
        return ""

    def stderr_tail(self, lines: int = 20) -> str:
        return "\n".join(self.stderr_now().splitlines()[-lines:])

    def tail(self, lines: int = 20) -> str:
        """The last lines of its stdout and of its stderr, for an error message."""
        with self._cond:
            out = self._seen[-lines:]
        return ("--- stdout ---\n" + "\n".join(out) + "\n--- stderr ---\n"
                + self.stderr_tail(lines))

    # --- input ------------------------------------------------------------------------------

    def send_line(self, text: str) -> None:
        """Write one line to its stdin (spawned with ``stdin=True``)."""
        assert self.proc.stdin is not None, f"{self.name} was started without a stdin pipe"
        self.proc.stdin.write(text.encode() + b"\n")
        self.proc.stdin.flush()

    def close_stdin(self) -> None:
        """End its input (EOF, as a terminal closing): an interactive child's reader ends."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except OSError:
                pass

    # --- ending -----------------------------------------------------------------------------

    def wait_exit(self, timeout_s: float) -> int | None:
        """Its exit code once it ends by itself within ``timeout_s``, else None."""
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
        """End it by its PID (stdin closed, SIGTERM, a bounded wait, SIGKILL, a bounded
        wait), collect the rest of its output; its exit code. Safe to call twice."""
        self.close_stdin()  # EOF first: an interactive child may end on it
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                os.kill(self.proc.pid, signal.SIGCONT)  # a stopped child cannot act on it
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        if not self._stopped:
            self._stopped = True
            self._reader.join(_JOIN_TIMEOUT_S)
            if not self._reader.is_alive():
                if self.proc.stdout is not None:
                    self.proc.stdout.close()
                if self._terminal_fd is not None:
                    os.close(self._terminal_fd)
            if self._stderr is not None:
                self._stderr_final = self.stderr_now()
                self._stderr.close()
        return self.proc.returncode

    def finish(self, timeout_s: float) -> int | None:
        """Let it end by itself within ``timeout_s``, else :meth:`stop` it; its exit code."""
        self.wait_exit(timeout_s)
        return self.stop()

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def spawn(name: str, args: list[str], *, script: Path | None = None,
          stderr_path: Path | None = None, merge_stderr: bool = False, stdin: bool = False,
          cwd: Path = ROOT, env: dict[str, str] | None = None, cpu: int | None = None,
          new_session: bool = False, terminal: tuple[int, int] | None = None) -> Child:
    """Start ``python -m <args>`` (or ``python <script> <args>``) and return at once.

    stderr goes to ``stderr_path``, or to a temporary file, or (``merge_stderr``) into stdout.
    ``stdin``: a pipe for :meth:`Child.send_line` (otherwise the child's stdin is /dev/null).
    ``terminal``: (columns, rows) of a pseudo-terminal that is its stdin, stdout and stderr,
    as a person's terminal would be; what it draws is :meth:`Child.terminal_output`.
    ``cpu``: pin the child to that CPU (modulo the CPUs this process may use). A lockstep
    plant and its FC take turns, never run at once: when they sleep between turns, one CPU
    for both costs no parallelism and saves the cross-CPU wake-up of every tick; when they
    poll (``--spin-us``), a CPU each (groundstation.sitl.launcher, bench/RESULTS.md)."""
    err: IO[bytes] | None = None
    if not merge_stderr:
        if stderr_path is not None:
            stderr_path.parent.mkdir(parents=True, exist_ok=True)
            err = open(stderr_path, "w+b")  # noqa: SIM115 (closed in Child.stop)
        else:
            err = tempfile.TemporaryFile()  # noqa: SIM115 (closed in Child.stop)
    pin = target = None
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        target = cpus[cpu % len(cpus)]

        def pin() -> None:
            os.sched_setaffinity(0, {target})

    argv = [sys.executable, str(script), *args] if script is not None \
        else [sys.executable, "-m", *args]
    master: int | None = None
    streams: dict[str, Any] = {
        "stdout": subprocess.PIPE, "stderr": subprocess.STDOUT if merge_stderr else err,
        "stdin": subprocess.PIPE if stdin else subprocess.DEVNULL}
    if terminal is not None:
        if err is not None:
            err.close()
            err = None
        master, slave = pty.openpty()
        cols, rows = terminal
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
        streams = {"stdout": slave, "stderr": slave, "stdin": slave}
    full_env = child_env(env)
    try:
        forked = None if script is not None or terminal is not None else \
            _forked(args, streams, cwd, full_env, target, new_session)
        proc = forked or subprocess.Popen(argv, **streams, cwd=cwd, env=full_env, bufsize=0,
                                          preexec_fn=pin, start_new_session=new_session)
    except BaseException:
        if err is not None:
            err.close()
        if master is not None:
            os.close(master)
        raise
    finally:
        if terminal is not None:
            os.close(slave)
    return Child(name, proc, err, stderr_path, terminal_fd=master)


def _forked(args: list[str], streams: dict[str, Any], cwd: Path, env: dict[str, str],
            cpu: int | None, new_session: bool) -> ForkedChild | None:
    """The child forked by the fork server ``env`` names (groundstation.sitl.forkserver), on
    pipes and files like Popen's; None when there is none or it cannot start this one."""
    if not env.get(FORKSERVER_ENV) or not args or args[0] not in PRELOADED:
        return None  # before any pipe is made for it
    ours: list[int] = []  # the descriptors the child takes; ours closed once it has them
    stdin_w = None
    if streams["stdin"] == subprocess.PIPE:
        stdin_r, stdin_w = os.pipe()
        ours.append(stdin_r)
    else:
        ours.append(os.open(os.devnull, os.O_RDONLY))
    stdout_r, stdout_w = os.pipe()
    ours.append(stdout_w)
    err = streams["stderr"]
    child_fds = (ours[0], stdout_w, stdout_w if err == subprocess.STDOUT else err.fileno())
    try:
        cpus = os.sched_getaffinity(0) if cpu is None else {cpu}
        got = fork_child(args, child_fds, cwd=cwd, env=env, cpus=cpus, new_session=new_session)
    finally:
        for fd in ours:
            os.close(fd)
    if got is None:
        os.close(stdout_r)
        if stdin_w is not None:
            os.close(stdin_w)
        return None
    conn, pid = got
    return ForkedChild(conn, pid, args, open(stdin_w, "wb", buffering=0)  # noqa: SIM115
                       if stdin_w is not None else None, open(stdout_r, "rb", buffering=0))


def launch(name: str, args: list[str], log_dir: Path, env: dict[str, str] | None = None,
           cpu: int | None = None) -> Child:
    """Start ``python -m <args>`` (stderr to ``log_dir/<name>.stderr``) and return at once:
    children that do not need each other's READY start side by side (the caller then
    waits for each with :meth:`Child.wait_ready`)."""
    log_dir = log_dir.resolve()
    log_dir.mkdir(parents=True, exist_ok=True)
    return spawn(name, args, stderr_path=log_dir / f"{name}.stderr", env=env, cpu=cpu)


def start(name: str, args: list[str], log_dir: Path, timeout_s: float = READY_TIMEOUT_S,
          env: dict[str, str] | None = None, cpu: int | None = None) -> Child:
    """:func:`launch`, then wait for its READY line (fields key=value, in ``Child.ready``);
    stopped and ProcessFailed if none."""
    child = launch(name, args, log_dir, env=env, cpu=cpu)
    child.wait_ready(timeout_s)
    return child


def run(args: list[str], timeout_s: float, *, script: Path | None = None,
        env: dict[str, str] | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """Run ``python -m <args>`` (or ``python <script> <args>``) to its end, killed after
    ``timeout_s``; its output captured."""
    argv = [sys.executable, str(script), *args] if script is not None \
        else [sys.executable, "-m", *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, cwd=cwd,
                          env=child_env(env), stdin=subprocess.DEVNULL)


def stop_all(children: list[Child]) -> None:
    """Stop every child, the last started first."""
    for c in reversed(children):
        c.stop()


@contextlib.contextmanager
def forked_children(log_dir: Path) -> Iterator[str | None]:
    """While in the block, this process's FCs and plants (and its children's) are forked
    by a fork server (groundstation.sitl.forkserver) that has loaded them, which spares
    each its start-up (bench/RESULTS.md). It is named in the environment
    (``QUAD_SITL_FORKSERVER``) and ended by its PID after; its stderr goes to ``log_dir``.
    Yields the socket's path, or None when one already serves (then that one is used)."""
    if os.environ.get(FORKSERVER_ENV):
        yield None
        return
    where = Path(tempfile.mkdtemp(prefix="quad-forkserver-"))  # short: a socket's path is
    socket_path = str(where / "socket")  # at most 107 bytes
    try:
        with start("forkserver", ["groundstation.sitl.forkserver", socket_path], log_dir,
                   timeout_s=FORKSERVER_READY_S):
            os.environ[FORKSERVER_ENV] = socket_path
            try:
                yield socket_path
            finally:
                os.environ.pop(FORKSERVER_ENV, None)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(socket_path)
        with contextlib.suppress(OSError):
            where.rmdir()
