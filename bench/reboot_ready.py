"""How long a reboot takes until the vehicle is ready to arm again (issue 26, item 2), as a
user's pymavlink script sees it: fly a short mission, then MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
(param1 1) on the ground; from the command's ACK, the wall time to the first SYS_STATUS that
says not ready (the new FC, aligning), and to the first that says ready; again.

One plant+FC pair on px4-gazebo sensors and the EKF, as `quad-sitl up` starts it (lockstep
at ``--speed``, default 1: real time, where a ground station's wait is wall time). After
each reboot, once ready, the FC process's RSS and open file descriptors (psutil; the same
PID: the FC restarts in its own process), so whatever a reboot leaves behind shows;
``--telemetry`` runs the FC with its Zenoh session on (no endpoints), as `up` does.

    PYTHONPATH=. python bench/reboot_ready.py [--reboots 10] [--speed 1 | --realtime]
                                              [--telemetry]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil
from pymavlink import mavutil

from bench.missions_back_to_back import (
    PREARM,
    Gcs,
    fly_one,
    free_udp_port,
    upload_short_mission,
    wait_ready,
)
from groundstation.sitl.launcher import Sitl

REBOOT = mavutil.mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
STATUS_TIMEOUT_S = 30.0
STATUS_PERIOD_S = 0.05
ZENOH_ON = ["--telemetry", "zenoh", "--zenoh-connect", "none", "--zenoh-listen", "none"]


def fast_status(gcs: Gcs) -> None:
    """Ask for SYS_STATUS every STATUS_PERIOD_S (the FC's default is 1 Hz, too coarse here;
    a reboot resets it, so it is asked again until ready)."""
    gcs.mav.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  mavutil.mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                  STATUS_PERIOD_S * 1e6, 0, 0, 0, 0, 0)


def reboot_times(gcs: Gcs) -> tuple[float, float]:
    """Reboot a vehicle that is ready (so the first not-ready SYS_STATUS after the ACK is the
    new FC's); (wall s from the ACK to that SYS_STATUS, to the first ready one after it),
    to STATUS_PERIOD_S."""
    wait_ready(gcs, STATUS_TIMEOUT_S)
    result = gcs.command(REBOOT, 1.0)
    if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"reboot refused ({result}): {gcs.texts[-3:]}")
    t0 = time.monotonic()
    down = None
    next_ask = t0
    while (now := time.monotonic()) - t0 < STATUS_TIMEOUT_S:
        if now >= next_ask:
            fast_status(gcs)
            next_ask = now + 0.25
        m = gcs.recv(["SYS_STATUS"], 0.25)
        if m is None:
            continue
        ready = bool(m.onboard_control_sensors_health & PREARM)
        if down is None and not ready:
            down = now - t0
        elif down is not None and ready:
            return down, now - t0
    raise TimeoutError(f"not ready within {STATUS_TIMEOUT_S:g} s of the reboot: "
                       f"{gcs.texts[-5:]}")


def run(workdir: Path, n: int, pacing: list[str],
        fc_args: list[str]) -> list[tuple[float, float, float, int]]:
    """(not-ready s, ready s, FC RSS MiB, FC fds) per reboot; the first row is the boot."""
    port = free_udp_port()
    out = []
    with Sitl(workdir, pacing, sensors="px4-gazebo", estimator="ekf") as sitl:
        v = sitl.add_vehicle(1, f"127.0.0.1:{port}", "none", fc_args=fc_args)
        fc = psutil.Process(v["fc"].pid)
        gcs = Gcs(port)
        try:
            home = upload_short_mission(gcs)
            for i in range(n + 1):
                flown = fly_one(gcs, home)
                mem = (fc.memory_info().rss / 2**20, fc.num_fds())
                print(f"boot {i + 1}: mission {'completed' if flown.completed else 'NOT'}; FC "
                      f"RSS {mem[0]:.1f} MiB, {mem[1]} fds", flush=True)
                if i == n:
                    out.append((0.0, 0.0, *mem))
                    break
                down_s, ready_s = reboot_times(gcs)
                out.append((down_s, ready_s, *mem))
                print(f"reboot {i + 1}: rebooting seen {down_s:.2f} s, ready {ready_s:.2f} s "
                      "after the ACK", flush=True)
        finally:
            gcs.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reboots", type=int, default=10)
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--realtime", action="store_true",
                   help="plant and FC in real time (their own clocks), as the soak runs them")
    p.add_argument("--telemetry", action="store_true", help="the FC's Zenoh session on")
    p.add_argument("--ground-unpaced-s", type=float, default=0.0, metavar="T",
                   help="at --speed: the plant's unpaced start on the ground, as `quad-sitl "
                   "up` runs it (5); default 0, paced from the start")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="reboot-") as tmp:
        rows = run(Path(tmp), a.reboots, ["--realtime"] if a.realtime else
                   ["--speed", str(a.speed), "--ground-unpaced-s", str(a.ground_unpaced_s)],
                   ZENOH_ON if a.telemetry else [])
    ready = [r for _, r, _, _ in rows[:-1]]
    print(f"ready after the reboot's ACK: median {statistics.median(ready):.2f} s, "
          f"max {max(ready):.2f} s over {len(ready)} reboots (--speed {a.speed:g})")
    print("FC RSS MiB per boot: " + ", ".join(f"{m:.1f}" for _, _, m, _ in rows))
    print("FC fds per boot: " + ", ".join(str(f) for _, _, _, f in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
