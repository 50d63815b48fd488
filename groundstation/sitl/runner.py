"""Starting and stopping the SITL processes: each child is started here, waited for on its
``READY`` line with a deadline, and ended by its own PID (terminate, wait, kill)."""

from __future__ import annotations

import os
import selectors
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from common.errors import QuadError

READY_TIMEOUT_S = 60.0  # the first start compiles the numba kernels (cached afterwards)
STOP_TIMEOUT_S = 5.0


class ProcessFailed(QuadError):
    """A child exited or did not say READY in time; carries what it printed."""


@dataclass
class Child:
    """One child process and the fields of its READY line."""

    name: str
    proc: subprocess.Popen[str]
    ready: dict[str, str] = field(default_factory=dict)
    stderr_path: Path | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> int | None:
        """End the child by its PID: SIGTERM, a bounded wait, then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(STOP_TIMEOUT_S)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        return self.proc.returncode

    def stderr_tail(self, lines: int = 20) -> str:
        if self.stderr_path is None or not self.stderr_path.exists():
            return ""
        return "\n".join(self.stderr_path.read_text(errors="replace").splitlines()[-lines:])


def start(name: str, args: list[str], log_dir: Path, timeout_s: float = READY_TIMEOUT_S,
          env: dict[str, str] | None = None, cpu: int | None = None) -> Child:
    """Start ``python -m <args>`` and wait for its READY line (fields key=value).

    ``cpu``: pin the child to that CPU (modulo the CPUs this process may use). A lockstep
    plant and its FC take turns, never run at once: when they sleep between turns, one CPU
    for both costs no parallelism and saves the cross-CPU wake-up of every tick; when they
    poll (``--spin-us``), a CPU each (groundstation.sitl.launcher, bench/RESULTS.md)."""
    log_dir.mkdir(parents=True, exist_ok=True)
    err_path = log_dir / f"{name}.stderr"
    err = open(err_path, "w")  # noqa: SIM115 (the child owns it; closed by the OS at exit)
    full_env = dict(os.environ)
    full_env.update(env or {})
    full_env.setdefault("PYTHONUNBUFFERED", "1")
    pin = None
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        target = {cpus[cpu % len(cpus)]}

        def pin() -> None:
            os.sched_setaffinity(0, target)

    proc = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=err,
                            text=True, env=full_env, preexec_fn=pin)
    err.close()
    child = Child(name, proc, stderr_path=err_path)
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                child.stop()
                raise ProcessFailed(f"{name} did not say READY within {timeout_s:g} s\n"
                                    f"{child.stderr_tail()}")
            if not sel.select(left):
                continue
            line = proc.stdout.readline()
            if not line:
                code = child.stop()
                raise ProcessFailed(f"{name} exited ({code}) before READY\n"
                                    f"{child.stderr_tail()}")
            if line.startswith("READY"):
                child.ready = dict(f.split("=", 1) for f in line.split()[1:] if "=" in f)
                return child
    finally:
        sel.close()


def stop_all(children: list[Child]) -> None:
    """Stop every child, the last started first."""
    for c in reversed(children):
        c.stop()
