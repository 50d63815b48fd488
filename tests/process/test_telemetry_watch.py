"""``quad-gcs watch`` as a person sees it (issue 6): the rich view on a pseudo-terminal
(pty), fed by a real flying vehicle over Zenoh on 127.0.0.1; the screen is read back from
the terminal's output (escape sequences stripped) and must show the vehicle's mode,
position and rotor speeds, and show it LOST within a second of the FC being killed."""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner
from groundstation.sitl.launcher import Sitl, wait_armable
from groundstation.telemetry import watch
from tests.telemetry_helpers import fc_zenoh_args, free_endpoint

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("kernels_warm")]

ANSI = re.compile(rb"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b\][^\x07]*\x07|\x1b[()][A-Z0-9]|\r")
NUM = r"([-+]?\d+\.\d+)"


class Terminal:
    """A child process on a pty of ``cols`` x ``rows`` (groundstation.sitl.runner); what it
    drew, as text."""

    def __init__(self, args: list[str], cols: int, rows: int) -> None:
        env = {"TERM": "xterm-256color", "COLUMNS": str(cols), "LINES": str(rows)}
        self.child = runner.spawn(args[0], args, terminal=(cols, rows), env=env,
                                  new_session=True)

    def text(self) -> str:
        return ANSI.sub(b"", self.child.terminal_output()).decode("utf-8", errors="replace")

    def last_frame(self) -> str:
        """The last complete screen the live view drew (from its title to the bottom of
        the panels)."""
        frames = self.text().split(watch.TITLE)
        for f in reversed(frames[1:]):
            if "╰" in f and "omega rad/s" in f:
                return f
        return ""

    def wait_frame(self, ok: object, timeout_s: float) -> tuple[str, float]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            time.sleep(0.05)
            f = self.last_frame()
            if f and callable(ok) and ok(f):
                return f, time.monotonic()
        raise AssertionError(f"no such frame within {timeout_s} s; last:\n{self.last_frame()}"
                             f"\n--- tail of the output ---\n{self.text()[-1500:]}")

    def stop(self) -> int:
        code = self.child.stop(10.0)
        assert code is not None
        return code


def card(frame: str) -> dict[str, str]:
    """label -> value of the vehicle panel in a frame (one vehicle)."""
    out = {}
    for line in frame.splitlines():
        m = re.match(r"\s*│ (.+?)\s{2,}(.+?)\s*│\s*$", line) or \
            re.match(r"\s*│ (\w[\w /]*?) (\S.*?)\s*│\s*$", line)
        if m:
            out[m.group(1).strip()] = m.group(2).strip()
    title = re.search(r"vehicle (\d+) (up|silent|LOST)", frame)
    if title:
        out["vehicle"], out["link"] = title.group(1), title.group(2)
    return out


def test_rich_view_on_a_terminal_shows_the_flying_vehicle_and_its_loss(tmp_path: Path) -> None:
    ep = free_endpoint()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp_path, ["--speed", "1.0"], "off")
    term = None
    try:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none",
                             fc_args=fc_zenoh_args(listen=ep))
        c = MavClient(gcs)
        c.wait_heartbeat(30.0)
        wait_armable(c)
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
        c.command_long(ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, float("nan"), float("nan"),
                                                float("nan"), 2.0), require_accepted=True)
        # An 80 x 30 terminal: too narrow for the one-line table, so one panel per vehicle.
        term = Terminal(["groundstation.gcs.cli", "watch", "--zenoh-connect", ep,
                         "--zenoh-listen", "none", "--interval", "0.1"], 80, 30)

        def flying(f: str) -> bool:
            d = card(f)
            pos = re.findall(NUM, d.get("pos ENU m", ""))
            # (the rate is counted over a second: 0 in the first one)
            return d.get("link") == "up" and "armed" in d.get("mode", "") and \
                len(pos) == 3 and float(pos[2]) > 0.5 and float(d.get("rate Hz", 0)) > 100

        frame, _ = term.wait_frame(flying, 40.0)
        d = card(frame)
        assert d["vehicle"] == "1"
        assert re.fullmatch(r"(TAKEOFF|HOLD) armed", d["mode"]), d
        x, y, z = (float(n) for n in re.findall(NUM, d["pos ENU m"]))
        assert abs(x) < 0.5 and abs(y) < 0.5 and 0.5 < z < 3.0, d
        omega = [float(n) for n in d["omega rad/s"].split()]
        assert len(omega) == 4 and all(200 < w < 2000 for w in omega), d  # rad/s, hovering
        assert float(d["rate Hz"]) > 100, d  # the per-tick streams at the control rate
        # No line of the frame is wider than the terminal (nothing wrapped or cut).
        assert max(len(line) for line in frame.splitlines()) <= 80
        os.kill(v["fc"].pid, signal.SIGKILL)
        killed = time.monotonic()
        frame, t_lost = term.wait_frame(lambda f: card(f).get("link") == "LOST", 5.0)
        assert t_lost - killed < 1.0, t_lost - killed
    finally:
        code = term.stop() if term is not None else 0
        sitl.__exit__(None, None, None)
        gcs.close()
    assert code == 0, term.text()[-2000:] if term else ""  # SIGTERM: a clean exit


def test_the_wide_view_is_one_table_row_per_vehicle() -> None:
    from rich.console import Console

    row = {c: "-" for c in watch.COLUMNS} | {"vehicle": "3", "link": "silent",
                                             "omega_radps": " 612  613  611  612"}
    wide = Console(width=200, color_system=None, record=True)
    wide.print(watch.View([row]))
    text = wide.export_text()
    assert "omega_radps" in text and "612  613  611  612" in text and "silent" in text
    narrow = Console(width=80, color_system=None, record=True)
    narrow.print(watch.View([row]))
    text = narrow.export_text()
    assert "vehicle 3 silent" in text and "omega rad/s" in text
    assert max(map(len, text.splitlines())) <= 80
    empty = Console(width=80, color_system=None, record=True)
    empty.print(watch.View([]))
    assert "no vehicle seen yet" in empty.export_text()
