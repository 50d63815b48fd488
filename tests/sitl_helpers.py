"""A plant+FC pair started for a test, with a GCS client on a private loopback port.

Children are started by groundstation.sitl.runner (READY line with a deadline) and ended by their
PIDs in ``close``; use it as a context manager."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner
from groundstation.sitl.launcher import Sitl, resume_plant, wait_armable
from groundstation.sitl.setup import load_params

ROOT = runner.ROOT
PSO = ROOT / "missions/gains/paper-pso.parm"
TUNED = ROOT / "missions/gains/tuned-pso.parm"


class Vehicle:
    def __init__(self, tmp: Path, pacing: list[str] | None = None, paused: bool = True,
                 disturbance: str = "off", fc_args: list[str] | None = None,
                 wait: str = "auto", sensors: str = "ideal", estimator: str = "truth",
                 plant_args: list[str] | None = None,
                 params: dict[str, float] | None = None, api: str = "none") -> None:
        """``params``: a parameter set for the plant (at its start) and the FC (loaded over
        MAVLink once it is up), as `quad-sitl` loads a `.parm`; ``api``: the FC's second
        target (host:port, an API such as MAVSDK listening there)."""
        self.tmp = tmp
        self.gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
        # The plant's clock is held and run over a link of its own: on the GCS link the
        # plant would become a peer, and every command sent there would reach it too.
        self.clock_link = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=191)
        self.sitl = Sitl(tmp, pacing or ["--unpaced"], disturbance, start_paused=paused,
                         wait=wait, sensors=sensors, estimator=estimator,
                         plant_args=plant_args)
        try:  # whatever fails (a timeout too), the processes started are stopped
            self.v = self.sitl.add_vehicle(1, f"127.0.0.1:{self.gcs.port}", api,
                                           params=params, fc_args=fc_args)
            self.client = MavClient(self.gcs)
            self.client.wait_heartbeat(30.0)
            if params:
                load_params(self.client, params)
            wait_armable(self.client)
        except BaseException:
            self.close()
            raise

    @property
    def listen(self) -> str:
        return f"udpout:127.0.0.1:{self.v['listen']}"

    def resume(self) -> None:
        resume_plant(self.clock_link, self.v["plant_port"])

    def pause(self) -> None:
        resume_plant(self.clock_link, self.v["plant_port"], pause=True)

    def close(self) -> None:
        self.sitl.__exit__(None, None, None)
        self.gcs.close()
        self.clock_link.close()

    def __enter__(self) -> Vehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def quad_gcs(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run the real `quad-gcs` command in a subprocess."""
    return runner.run(["groundstation.gcs.cli", *args], timeout)


def wait_until(cond: Callable[[], Any], timeout_s: float, what: str,
               poll_s: float = 0.05) -> Any:
    """``cond()``'s first true value within ``timeout_s``; AssertionError naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"not within {timeout_s:g} s: {what}")


LOCK_POLL_S = 0.1


def hold_file_lock(path: Path, wait_s: float, what: str) -> int:
    """An exclusive lock on the file ``path`` (made if missing), which every pytest-xdist
    worker sees; waits at most ``wait_s``, then fails the test. Returns the descriptor:
    closing it releases the lock."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if time.monotonic() > deadline:
                os.close(fd)
                pytest.fail(f"{what}: another test held it for {wait_s:.0f} s")
            time.sleep(LOCK_POLL_S)


ONCE_WAIT_S = 600.0  # the longest flight made once runs about a minute


def once_per_run(factory: Any, name: str,
                 make: Callable[[Path], dict[str, str]]) -> dict[str, str]:
    """``make(dir)`` once per test run, not once per pytest-xdist worker (a module fixture is
    made again in every worker that runs one of its tests, and worksteal spreads them): the
    first worker to ask makes it under the run's shared temporary directory, the others wait
    for it (a lock file) and read what it returned. ``factory``: pytest's tmp_path_factory."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return make(factory.mktemp(name))
    root = factory.getbasetemp().parent / f"once-{name}"  # the run's, shared by its workers
    root.mkdir(exist_ok=True)
    result = root / "result.json"
    fd = hold_file_lock(root / "lock", ONCE_WAIT_S, name)
    try:
        if result.exists():  # made by another worker (one that failed wrote nothing)
            made: dict[str, str] = json.loads(result.read_text())
            return made
        made = make(root / f"by-{os.environ['PYTEST_XDIST_WORKER']}")
        result.write_text(json.dumps(made))
        return made
    finally:
        os.close(fd)  # closing the descriptor releases its lock
