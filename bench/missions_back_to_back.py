"""Missions back to back on one vehicle with plain pymavlink, as a user's script flies them
(issue 26): for each mission, wait until SYS_STATUS says the pre-arm check is healthy, ARM
(COMMAND_LONG), MISSION_START, wait for the landing's disarm; again. A mission counts as
completed when the vehicle said "Mission finished, landed" and disarmed back at home.

Per mission it records the wait for ready after the previous disarm, the longest spell of
SYS_STATUS saying the AHRS unhealthy, any ARM refusal (with its STATUSTEXT) and the flight's
wall time; at the end the counts and times. The vehicle is one plant+FC pair on
px4-gazebo sensors and the EKF (as `quad-sitl up`), lockstep at ``--speed`` (or
``--unpaced``); the mission is short: take off to 2 m, 3 m north, back, land.

    PYTHONPATH=. python bench/missions_back_to_back.py [--missions 100] [--speed 10]

tests/process/test_missions_back_to_back.py flies a few with the same code.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from common import mavlink as ml
from groundstation.sitl.launcher import Sitl

PREARM = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
AHRS = mavutil.mavlink.MAV_SYS_STATUS_AHRS
ARMED = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NORTH_M = 3.0
ALT_M = 2.0
DEG_PER_M = 1.0 / 111_195.0  # latitude degrees per metre north (a sphere, close enough here)
READY_TIMEOUT_S = 60.0  # wall s: a vehicle not ready by then is reported, the run stops
FLIGHT_TIMEOUT_S = 120.0


@dataclass
class Flown:
    """One mission: waits and times in wall s."""

    ready_wait_s: float
    ahrs_unhealthy_s: float  # the longest SYS_STATUS spell with the AHRS bit unhealthy
    refusals: list[str] = field(default_factory=list)  # ARM refused although ready: texts
    flight_s: float = 0.0
    flight_sim_s: float = 0.0  # by GLOBAL_POSITION_INT's time_boot_ms (the FC's sim clock)
    completed: bool = False
    texts: list[str] = field(default_factory=list)


class Gcs:
    """A pymavlink connection to the vehicle (``udpin``: the FC sends to our port)."""

    def __init__(self, port: int) -> None:
        self.mav: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}",
                                                    source_system=255, source_component=190)
        self.texts: list[str] = []

    def recv(self, types: list[str], timeout_s: float) -> Any:
        """The next message of ``types`` within ``timeout_s`` (None if none), STATUSTEXTs kept
        on the way."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            m = self.mav.recv_match(blocking=True, timeout=min(left, 0.5))
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append(str(m.text))
            if m.get_type() in types:
                return m
        return None

    def command(self, cmd: int, *params: float, timeout_s: float = 5.0) -> int:
        """COMMAND_LONG, its COMMAND_ACK's result (re-sent once a second until answered)."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.mav.mav.command_long_send(1, 1, cmd, 0, *p)
            ack = self.recv(["COMMAND_ACK"], 1.0)
            if ack is not None and ack.command == cmd:
                return int(ack.result)
        raise TimeoutError(f"no COMMAND_ACK for command {cmd} within {timeout_s:g} s")

    def upload(self, items: list[tuple[int, float, float, float]]) -> None:
        """The mission protocol: (command, lat deg, lon deg, alt m) items."""
        mav = self.mav.mav
        mav.mission_count_send(1, 1, len(items), 0)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 2.0)
            if m is None:
                mav.mission_count_send(1, 1, len(items), 0)
            elif m.get_type() == "MISSION_ACK":
                if m.type != mavutil.mavlink.MAV_MISSION_ACCEPTED:
                    raise RuntimeError(f"mission refused: MISSION_ACK type {m.type}")
                return
            else:
                cmd, lat, lon, alt = items[m.seq]
                frame = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                mav.mission_item_int_send(1, 1, m.seq, frame, cmd, 0, 1, 0, 0, 0, float("nan"),
                                          int(lat * 1e7), int(lon * 1e7), alt, 0)
        raise TimeoutError("mission upload not acknowledged within 10 s")

    def close(self) -> None:
        self.mav.close()


def short_mission(lat: float, lon: float) -> list[tuple[int, float, float, float]]:
    nav = mavutil.mavlink
    north = lat + NORTH_M * DEG_PER_M
    return [(nav.MAV_CMD_NAV_TAKEOFF, lat, lon, ALT_M),
            (nav.MAV_CMD_NAV_WAYPOINT, north, lon, ALT_M),
            (nav.MAV_CMD_NAV_WAYPOINT, lat, lon, ALT_M), (nav.MAV_CMD_NAV_LAND, lat, lon, 0.0)]


def wait_ready(gcs: Gcs, timeout_s: float) -> tuple[float, float]:
    """Wait for a SYS_STATUS with the pre-arm bit healthy: (wall s waited, the longest spell
    of AHRS unhealthy seen meanwhile, wall s)."""
    t0 = time.monotonic()
    bad_since: float | None = None
    worst = 0.0
    while time.monotonic() - t0 < timeout_s:
        m = gcs.recv(["SYS_STATUS"], 2.0)
        if m is None:
            continue
        now = time.monotonic()
        health = m.onboard_control_sensors_health
        if not health & AHRS:
            bad_since = now if bad_since is None else bad_since
            worst = max(worst, now - bad_since)
        else:
            bad_since = None
        if health & PREARM:
            return now - t0, worst
    raise TimeoutError(f"not ready to arm within {timeout_s:g} s; said: {gcs.texts[-5:]}")


def fly_one(gcs: Gcs, home: tuple[float, float]) -> Flown:
    """Wait until ready, arm, start the mission, wait for the landing's disarm."""
    wait_s, ahrs_s = wait_ready(gcs, READY_TIMEOUT_S)
    flown = Flown(wait_s, ahrs_s)
    first_text = len(gcs.texts)
    nav = mavutil.mavlink
    while (result := gcs.command(nav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)) != nav.MAV_RESULT_ACCEPTED:
        flown.refusals.append(f"{result}: {gcs.texts[-1:]}")
        if len(flown.refusals) > 5:
            raise RuntimeError(f"ARM refused while ready: {flown.refusals}")
        wait_ready(gcs, READY_TIMEOUT_S)
    t0 = time.monotonic()
    start = gcs.recv(["GLOBAL_POSITION_INT"], 5.0)
    if gcs.command(nav.MAV_CMD_MISSION_START, 0.0, 3.0) != nav.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"MISSION_START refused: {gcs.texts[-3:]}")
    deadline = t0 + FLIGHT_TIMEOUT_S
    while time.monotonic() < deadline:
        hb = gcs.recv(["HEARTBEAT"], 2.0)
        if hb is not None and hb.get_srcComponent() == 1 and not hb.base_mode & ARMED:
            break
    else:
        raise TimeoutError(f"no disarm within {FLIGHT_TIMEOUT_S:g} s: {gcs.texts[-5:]}")
    flown.flight_s = time.monotonic() - t0
    flown.texts = gcs.texts[first_text:]
    pos = gcs.recv(["GLOBAL_POSITION_INT"], 5.0)
    at_home = pos is not None and abs(pos.lat * 1e-7 - home[0]) / DEG_PER_M < 1.0 and \
        abs(pos.lon * 1e-7 - home[1]) / DEG_PER_M < 1.0
    if start is not None and pos is not None:
        flown.flight_sim_s = (pos.time_boot_ms - start.time_boot_ms) * 1e-3
    flown.completed = at_home and "Mission finished, landed" in flown.texts
    return flown


def free_udp_port() -> int:
    return ml.free_udp_port()


def upload_short_mission(gcs: Gcs) -> tuple[float, float]:
    """The vehicle's home (lat, lon deg), from its first GLOBAL_POSITION_INT, and the short
    mission there uploaded."""
    pos = gcs.recv(["GLOBAL_POSITION_INT"], 30.0)
    if pos is None:
        raise TimeoutError("no GLOBAL_POSITION_INT within 30 s")
    home = (pos.lat * 1e-7, pos.lon * 1e-7)
    gcs.upload(short_mission(*home))
    return home


def fly_missions(workdir: Path, n: int, pacing: list[str], report: Any = print) -> list[Flown]:
    """Start a vehicle in ``workdir``, fly ``n`` missions back to back, stop it (by PID)."""
    port = free_udp_port()
    with Sitl(workdir, pacing, sensors="px4-gazebo", estimator="ekf") as sitl:
        sitl.add_vehicle(1, f"127.0.0.1:{port}", "none")
        gcs = Gcs(port)
        try:
            home = upload_short_mission(gcs)
            out = []
            for i in range(n):
                flown = fly_one(gcs, home)
                out.append(flown)
                report(f"mission {i + 1}: ready after {flown.ready_wait_s:.2f} s (AHRS unhealthy "
                       f"{flown.ahrs_unhealthy_s:.2f} s), flew {flown.flight_s:.2f} s "
                       f"({flown.flight_sim_s:.1f} sim s), "
                       f"{'completed' if flown.completed else 'NOT completed'}"
                       + (f", refused {flown.refusals}" if flown.refusals else ""))
            return out
        finally:
            gcs.close()


def summary(flown: list[Flown]) -> str:
    def stats(xs: list[float]) -> str:
        return f"median {statistics.median(xs):.2f}, max {max(xs):.2f}"
    refused = sum(len(f.refusals) for f in flown)
    return (f"{sum(f.completed for f in flown)}/{len(flown)} completed; ARM refused while "
            f"ready: {refused}; ready wait s {stats([f.ready_wait_s for f in flown])}; AHRS "
            f"unhealthy s {stats([f.ahrs_unhealthy_s for f in flown])}; flight s "
            f"{stats([f.flight_s for f in flown])}; flight sim s "
            f"{stats([f.flight_sim_s for f in flown])}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--missions", type=int, default=100)
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=10.0)
    pace.add_argument("--unpaced", action="store_true")
    a = p.parse_args(argv)
    pacing = ["--unpaced"] if a.unpaced else ["--speed", str(a.speed)]
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="b2b-") as tmp:
        flown = fly_missions(Path(tmp), a.missions, pacing)
    print(summary(flown))
    print(f"wall {time.monotonic() - t0:.1f} s for {a.missions} missions ({' '.join(pacing)})")
    return 0 if all(f.completed and not f.refusals for f in flown) else 1


if __name__ == "__main__":
    sys.exit(main())
