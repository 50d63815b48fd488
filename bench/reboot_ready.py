"""How long a reboot takes until the vehicle is ready to arm again (issue 26, item 2), as a
user's pymavlink script sees it: fly a short mission, then MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
(param1 1) on the ground; from the command's ACK, the wall time to the first SYS_STATUS that
says not ready (the new FC, aligning), and to the first that says ready; again.

One plant+FC pair on px4-gazebo sensors and the EKF, as `quad-sitl up` starts it (lockstep
at ``--speed``, default 1: real time, where a ground station's wait is wall time).

    PYTHONPATH=. python bench/reboot_ready.py [--reboots 10] [--speed 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

from bench.missions_back_to_back import (
    PREARM,
    Gcs,
    fly_one,
    free_udp_port,
    short_mission,
    wait_ready,
)
from groundstation.sitl.launcher import Sitl

REBOOT = mavutil.mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
STATUS_TIMEOUT_S = 30.0


def reboot_times(gcs: Gcs) -> tuple[float, float]:
    """Reboot a vehicle that is ready (so the first not-ready SYS_STATUS after the ACK is the
    new FC's); (wall s from the ACK to that SYS_STATUS, to the first ready one after it)."""
    wait_ready(gcs, STATUS_TIMEOUT_S)
    result = gcs.command(REBOOT, 1.0)
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"reboot refused ({result}): {gcs.texts[-3:]}")
    t0 = time.monotonic()
    down = None
    while (now := time.monotonic()) - t0 < STATUS_TIMEOUT_S:
        m = gcs.recv(["SYS_STATUS"], 2.0)
        if m is None:
            continue
        ready = bool(m.onboard_control_sensors_health & PREARM)
        if down is None and not ready:
            down = now - t0
        elif down is not None and ready:
            return down, now - t0
    raise TimeoutError(f"not ready within {STATUS_TIMEOUT_S:g} s of the reboot: "
                       f"{gcs.texts[-5:]}")


def run(workdir: Path, n: int, pacing: list[str]) -> list[tuple[float, float]]:
    port = free_udp_port()
    out = []
    with Sitl(workdir, pacing, sensors="px4-gazebo", estimator="ekf") as sitl:
        sitl.add_vehicle(1, f"127.0.0.1:{port}", "none")
        gcs = Gcs(port)
        try:
            pos = gcs.recv(["GLOBAL_POSITION_INT"], 30.0)
            if pos is None:
                raise TimeoutError("no GLOBAL_POSITION_INT within 30 s")
            home = (pos.lat * 1e-7, pos.lon * 1e-7)
            gcs.upload(short_mission(*home))
            for i in range(n):
                flown = fly_one(gcs, home)
                down_s, ready_s = reboot_times(gcs)
                out.append((down_s, ready_s))
                print(f"reboot {i + 1}: mission {'completed' if flown.completed else 'NOT'}; "
                      f"rebooting seen {down_s:.2f} s, ready {ready_s:.2f} s after the ACK",
                      flush=True)
        finally:
            gcs.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reboots", type=int, default=10)
    p.add_argument("--speed", type=float, default=1.0)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="reboot-") as tmp:
        times = run(Path(tmp), a.reboots, ["--speed", str(a.speed)])
    ready = [r for _, r in times]
    print(f"ready after the reboot's ACK: median {statistics.median(ready):.2f} s, "
          f"max {max(ready):.2f} s over {len(ready)} reboots (--speed {a.speed:g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
