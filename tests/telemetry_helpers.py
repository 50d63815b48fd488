"""Telemetry test fixtures: free loopback endpoints, subscriber processes (real commands,
started by groundstation.sitl.runner and ended by PID), lines read with deadlines; a Rerun
recording read back by Rerun's own reader."""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

from common import mavlink as ml
from groundstation.sitl import runner


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{ml.free_tcp_port()}"


def fc_zenoh_args(listen: str = "none", connect: str = "none", mode: str = "peer",
                  *extra: str) -> list[str]:
    return ["--telemetry", "zenoh", "--zenoh-mode", mode, "--zenoh-listen", listen,
            "--zenoh-connect", connect, *extra]


class Proc:
    """A child ``python -m ...`` (groundstation.sitl.runner) whose stdout lines are waited
    for under deadlines; ended by its PID."""

    def __init__(self, *args: str) -> None:
        self.child = runner.spawn(args[0], list(args))
        self.p = self.child.proc

    @property
    def pid(self) -> int:
        return self.child.pid

    def wait_line(self, prefix: str, timeout_s: float) -> tuple[str, float]:
        """The first line (from now on, or already read) starting with ``prefix``, and when
        it was read (monotonic)."""
        try:
            return self.child.wait_line(prefix, timeout_s)
        except runner.ProcessFailed as exc:
            raise AssertionError(str(exc)) from None

    def stderr_now(self) -> str:
        """What it wrote to stderr so far."""
        return self.child.stderr_now()

    def finish(self, timeout_s: float = 15.0) -> tuple[int, str]:
        """Wait for it to exit by itself (bounded), else end it by PID; returns its exit
        code and every line not yet asked for, then its stderr."""
        if not hasattr(self, "_final"):
            code = self.child.finish(timeout_s)
            assert code is not None
            out = "\n".join(line.strip() for line in self.child.take_pending())
            self._final = (code, out + "\n" + self.child.stderr_now())
        return self._final

    def stop(self) -> tuple[int, str]:
        if not hasattr(self, "_final"):
            self.child.stop(10.0)
        return self.finish(10.0)


def recorder(path: Path, connect: str, *extra: str) -> Proc:
    return Proc("groundstation.telemetry.record", str(path), "--zenoh-connect", connect,
                "--zenoh-listen", "none", *extra)


# The plotted series of groundstation.telemetry.scene.series, entities plots/<series>/uavN.
PLOTS = ("position_error_m", "attitude_error_rad", "attitude_rad", "position_m",
         "rotor_speed_radps", "sliding_surface", "control_effort", "switching_part",
         "saturated")


def read_rrd(path: Path) -> dict[str, dict[str, list[Any]]]:
    """{entity: {column: values}} of a recording, temporal and static rows apart (static
    columns under ``static:``), by Rerun's own reader."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list[Any]]] = collections.defaultdict(
        lambda: collections.defaultdict(list))
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name == "rerun.controls.RowId":
                continue
            key = f"static:{name}" if chunk.is_static else name
            out[chunk.entity_path][key].extend(batch.column(name).to_pylist())
    return out
