"""Telemetry test fixtures: free loopback endpoints, subscriber processes (real commands)
started and ended by PID, lines read with deadlines."""

from __future__ import annotations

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
    """A child ``python -m ...`` with stdout read line by line under deadlines."""

    def __init__(self, *args: str) -> None:
        self.p = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True, cwd=ROOT)
        self.lines: list[str] = []
        self.sel = selectors.DefaultSelector()
        assert self.p.stdout is not None
        self.sel.register(self.p.stdout, selectors.EVENT_READ)

    @property
    def pid(self) -> int:
        return self.p.pid

    def wait_line(self, prefix: str, timeout_s: float) -> tuple[str, float]:
        """The first line (from now on, or already read) starting with ``prefix``, and when
        it was read (monotonic)."""
        for line in self.lines:
            if line.startswith(prefix):
                self.lines.remove(line)
                return line, time.monotonic()
        deadline = time.monotonic() + timeout_s
        assert self.p.stdout is not None
        while time.monotonic() < deadline:
            if not self.sel.select(max(0.0, deadline - time.monotonic())):
                continue
            line = self.p.stdout.readline()
            if not line:
                break
            if line.startswith(prefix):
                return line.strip(), time.monotonic()
            self.lines.append(line.strip())
        raise AssertionError(f"no line {prefix!r} within {timeout_s} s; got {self.lines[-5:]}"
                             f"\n{self.stderr_now()}")

    def stderr_now(self) -> str:
        return "" if self.p.poll() is None else (self.p.stderr.read() if self.p.stderr else "")

    def finish(self, timeout_s: float = 15.0) -> tuple[int, str]:
        """Wait for it to exit by itself (bounded), else SIGTERM, then SIGKILL, by PID."""
        try:
            out, err = self.p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.p.send_signal(signal.SIGTERM)
            try:
                out, err = self.p.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                out, err = self.p.communicate(timeout=5)
        self.sel.close()
        return self.p.returncode, "\n".join(self.lines) + out + err

    def stop(self) -> tuple[int, str]:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGCONT)
            self.p.send_signal(signal.SIGTERM)
        return self.finish(10.0)


def recorder(path: Path, connect: str, *extra: str) -> Proc:
    return Proc("groundstation.record", str(path), "--zenoh-connect", connect,
                "--zenoh-listen", "none", *extra)
