"""How long `quad-sitl up` takes until its vehicle is ready to arm (issue 23, item 3), as a
user's pymavlink script sees it: from launching the command, the wall time to each line
`up` prints, to the first HEARTBEAT and to the first SYS_STATUS whose pre-arm bit says
ready. `up` as a user starts it (its defaults: px4-gazebo sensors, the EKF, real time, a
Zenoh hub), on free ports; ended by SIGTERM to its PID, then again.

    PYTHONPATH=. python bench/up_ready.py [--runs 5] [UP_OPTION ...]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench.missions_back_to_back import PREARM, Gcs, free_udp_port
from bench.reboot_ready import fast_status
from bench.soak import free_tcp_port

READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 20.0


def _lines(proc: subprocess.Popen[str], t0: float, out: list[tuple[float, str]]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        out.append((time.monotonic() - t0, line.rstrip()))


def _wait_ready(gcs: Gcs, t0: float) -> tuple[float, float]:
    """(s to the first HEARTBEAT, s to the first ready SYS_STATUS), from ``t0``."""
    first_hb = None
    next_ask = 0.0
    while (now := time.monotonic()) - t0 < READY_TIMEOUT_S:
        m = gcs.recv(["HEARTBEAT", "SYS_STATUS"], 0.25)
        if m is None:
            continue
        if first_hb is None and m.get_type() == "HEARTBEAT":
            first_hb = now - t0
        if first_hb is not None and now >= next_ask:
            fast_status(gcs)  # SYS_STATUS at 20 Hz, not its default 1 Hz
            next_ask = now + 0.25
        if m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & PREARM:
            return float(first_hb if first_hb is not None else now - t0), now - t0
    raise TimeoutError(f"not ready to arm within {READY_TIMEOUT_S:g} s: {gcs.texts[-5:]}")


def one_run(workdir: Path, up_args: list[str]) -> tuple[float, float, list[tuple[float, str]]]:
    port = free_udp_port()
    cmd = [str(Path(sys.executable).with_name("quad-sitl")), "up", "--gcs-target",
           f"127.0.0.1:{port}", "--api-base", str(free_udp_port()), "--listen-base", "0",
           "--zenoh-hub", f"tcp/127.0.0.1:{free_tcp_port()}", "--state-dir", str(workdir),
           *up_args]
    gcs = Gcs(port)  # bound before the launch: the first HEARTBEAT is not missed
    lines: list[tuple[float, str]] = []
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    reader = threading.Thread(target=_lines, args=(proc, t0, lines), daemon=True)
    reader.start()
    try:
        hb_s, ready_s = _wait_ready(gcs, t0)
    finally:
        gcs.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
        reader.join(5.0)
    return hb_s, ready_s, lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=5)
    a, up_args = p.parse_known_args(argv)
    rows = []
    for i in range(a.runs):
        with tempfile.TemporaryDirectory(prefix="up-ready-") as tmp:
            hb_s, ready_s, lines = one_run(Path(tmp), up_args)
        rows.append((hb_s, ready_s))
        print(f"run {i + 1}: first HEARTBEAT {hb_s:.2f} s, ready to arm {ready_s:.2f} s "
              "after the launch; up printed:", flush=True)
        for t, line in lines:
            if t <= ready_s:
                print(f"  {t:6.2f} s  {line}", flush=True)
    hbs, readys = [r[0] for r in rows], [r[1] for r in rows]
    print(f"first HEARTBEAT: median {statistics.median(hbs):.2f} s, max {max(hbs):.2f} s; "
          f"ready to arm: median {statistics.median(readys):.2f} s, max {max(readys):.2f} s "
          f"over {len(rows)} launches")
    return 0


if __name__ == "__main__":
    sys.exit(main())
