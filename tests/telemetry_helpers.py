"""Telemetry test fixtures: free loopback endpoints, subscriber processes (real commands)
started and ended by PID, lines read with deadlines."""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from tests.sitl_helpers import ROOT


def free_endpoint() -> str:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"tcp/127.0.0.1:{port}"


def fc_zenoh_args(listen: str = "none", connect: str = "none", mode: str = "peer",
                  *extra: str) -> list[str]:
    return ["--telemetry", "zenoh", "--zenoh-mode", mode, "--zenoh-listen", listen,
            "--zenoh-connect", connect, *extra]


class Proc:
    """A child ``python -m ...`` with stdout read line by line under deadlines.

    stdout is read with os.read on the raw pipe and split here: a buffered readline would
    pull several lines into Python's buffer where select() no longer sees them. stderr goes
    to a file (an unread pipe would block a chatty child)."""

    def __init__(self, *args: str) -> None:
        import tempfile

        self._err = tempfile.TemporaryFile()  # noqa: SIM115 (closed in finish)
        self.p = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE,
                                  stderr=self._err, cwd=ROOT, bufsize=0)
        self.lines: list[str] = []  # read, not yet asked for
        self._buf = b""
        self._eof = False
        self.sel = selectors.DefaultSelector()
        assert self.p.stdout is not None
        self.sel.register(self.p.stdout, selectors.EVENT_READ)

    @property
    def pid(self) -> int:
        return self.p.pid

    def _read_some(self, timeout_s: float) -> None:
        assert self.p.stdout is not None
        if self._eof or not self.sel.select(max(0.0, timeout_s)):
            return
        chunk = os.read(self.p.stdout.fileno(), 65536)
        if not chunk:
            self._eof = True
        self._buf += chunk
        *done, self._buf = self._buf.split(b"\n")
        self.lines.extend(x.decode(errors="replace").strip() for x in done)

    def wait_line(self, prefix: str, timeout_s: float) -> tuple[str, float]:
        """The first line (from now on, or already read) starting with ``prefix``, and when
        it was read (monotonic)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines:
                if line.startswith(prefix):
                    self.lines.remove(line)
                    return line, time.monotonic()
            if self._eof or time.monotonic() >= deadline:
                break
            self._read_some(min(0.5, deadline - time.monotonic()))
        raise AssertionError(f"no line {prefix!r} within {timeout_s} s; got {self.lines[-5:]}"
                             f"\n{self.stderr_now()}")

    def stderr_now(self) -> str:
        """What it wrote to stderr so far."""
        try:
            self._err.seek(0)
            return self._err.read().decode(errors="replace")
        except ValueError:  # closed
            return ""

    def finish(self, timeout_s: float = 15.0) -> tuple[int, str]:
        """Wait for it to exit by itself (bounded), else SIGTERM, then SIGKILL, by PID;
        returns its exit code and every line not yet asked for, then its stderr."""
        if self.p.returncode is None:
            deadline = time.monotonic() + timeout_s
            for sig, wait_s in ((None, timeout_s), (signal.SIGTERM, 5.0),
                                (signal.SIGKILL, 5.0)):
                if sig is not None and self.p.poll() is None:
                    self.p.send_signal(sig)
                    deadline = time.monotonic() + wait_s
                while self.p.poll() is None and time.monotonic() < deadline:
                    self._read_some(min(0.2, deadline - time.monotonic()))
                if self.p.poll() is not None:
                    break
            self.p.wait(5)
        drain_until = time.monotonic() + 5.0  # a grandchild may hold the pipe open
        while not self._eof and time.monotonic() < drain_until:
            self._read_some(0.5)
        if self._buf:
            self.lines.append(self._buf.decode(errors="replace").strip())
            self._buf = b""
        self.sel.close()
        err = self.stderr_now()
        self._err.close()
        out = "\n".join(self.lines)
        self.lines = []
        self._final = (self.p.returncode, out + "\n" + err)
        return self._final

    def stop(self) -> tuple[int, str]:
        if hasattr(self, "_final"):
            return self._final  # already finished
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGCONT)
            self.p.send_signal(signal.SIGTERM)
        return self.finish(10.0)


def recorder(path: Path, connect: str, *extra: str) -> Proc:
    return Proc("groundstation.telemetry.record", str(path), "--zenoh-connect", connect,
                "--zenoh-listen", "none", *extra)
