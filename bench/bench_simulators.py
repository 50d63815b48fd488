"""Lockstep ticks per second of our FC against each simulator it can fly, side by side in
one run (issue 22 item 8): our plant over UDP (our link), our plant over TCP (PX4's
simulator interface, `quad-plant --listen`), and RotorPy 3.0.0's own PX4Multirotor
(tests/rotorpy_host.py) with the paper's quadrotor (aerodynamics off) and the hummingbird
(aerodynamics on), each with its integrator.

    PYTHONPATH=. python bench/bench_simulators.py [--wall-s 20]

Each pair runs for ``--wall-s`` of wall time after the FC is READY, disarmed on the ground
(every step is still a full control tick); the figure is the FC's own count of control
ticks over its run's wall time (its shutdown line), and its sim time over wall time.
"""

from __future__ import annotations

import argparse
import re
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.sitl import runner  # noqa: E402

SUMMARY = re.compile(r"fc: (\d+) control ticks in ([\d.]+) s wall .*sim time ([\d.]+) s")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _fc_summary(fc: runner.Child, path: Path) -> tuple[int, float, float]:
    fc.stop()
    m = SUMMARY.search(path.read_text())
    if m is None:
        raise RuntimeError(f"no summary line in {path}")
    return int(m.group(1)), float(m.group(2)), float(m.group(3))


def run_pair(name: str, sim_args: list[str], fc_link: list[str] | None, tmp: Path,
             wall_s: float) -> tuple[int, float, float]:
    """Start the simulator then the FC, let them run ``wall_s``, stop both; the FC's
    (ticks, wall s, sim s)."""
    d = tmp / name
    sim = runner.start("sim", sim_args, d, timeout_s=120)
    try:
        link = fc_link if fc_link is not None else ["--plant",
                                                    f"127.0.0.1:{sim.ready['port']}"]
        fc = runner.start("fc", ["fc", *link, "--state-dir", str(d / "fc"), "--gcs-target",
                                 "none", "--api-target", "none"], d, timeout_s=240)
        time.sleep(wall_s)
        return _fc_summary(fc, d / "fc.stderr")
    finally:
        sim.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--wall-s", type=float, default=20.0)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        rows.append(("our plant, UDP (quad-plant --unpaced)", run_pair(
            "udp", ["sim_plant", "--port", "0", "--unpaced"], None, tmp, a.wall_s)))
        port = free_tcp_port()
        rows.append(("our plant, TCP (quad-plant --listen --unpaced)", run_pair(
            "tcp", ["sim_plant", "--listen", f"tcp:127.0.0.1:{port}", "--unpaced"],
            ["--simulator", f"tcp:127.0.0.1:{port}"], tmp, a.wall_s)))
        for label, args in (
                ("RotorPy, paper quad, aero off, RK45", ["--vehicle", "paper", "--no-aero",
                                                         "--tau-s", "0.001", "--integrator",
                                                         "rk45"]),
                ("RotorPy, paper quad, aero off, Radau (its default)",
                 ["--vehicle", "paper", "--no-aero", "--tau-s", "1e-6"]),
                ("RotorPy, hummingbird, aero on, RK45", ["--vehicle", "hummingbird",
                                                         "--integrator", "rk45"])):
            port = free_tcp_port()
            rows.append((label, run_pair(
                "rotorpy", ["tests.rotorpy_host", "--port", str(port), "--duration-s",
                            "100000", *args], ["--simulator", f"tcp:127.0.0.1:{port}"], tmp,
                a.wall_s)))
    print("| simulator | control ticks/s | x real time (500 Hz) |\n|---|---|---|")
    for label, (ticks, wall, sim) in rows:
        print(f"| {label} | {ticks / wall:,.0f} | {sim / wall:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
