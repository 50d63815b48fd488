"""MAVProxy (headless: no console or map module) attaches to the FC (issue 5): lists the SMC
parameters, sets one, loads a WPL 110 mission with ``wp load``, and the FC flies it.

Driven through its stdin, not ``--non-interactive``: with that flag MAVProxy reads no stdin
and runs ``--cmd`` at start-up, before it has seen the vehicle, so ``param set`` fails
("Unable to find parameter") and ``wp load`` goes nowhere (tried, MAVProxy 1.8.75). The FC
reports MAV_AUTOPILOT_PX4, so MAVProxy names its modes and sets them by name (``mode LAND``);
the mission here is started with ``long MISSION_START``, as a command. MAVProxy is a child
process ended by its PID."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from common import mavlink as ml
from common.mavlink.modes import LAND
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner
from groundstation.sitl.launcher import Sitl, wait_armable

pytestmark = [pytest.mark.timeout(150), pytest.mark.usefixtures("kernels_warm")]
# MAVProxy's `mode NAME` on a PX4 vehicle (1.8.75, pymavlink 2.4.50): the mode module passes
# px4_map's (base, main, sub) tuple as one argument and the packing fails with this; any
# PX4 vehicle meets it, ours included. PX4_MAP_LAND is that tuple for LAND.
MAVPROXY_PX4_MODE_BUG = "required argument is not a float"
PX4_MAP_LAND = (29, 4, 6)
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")

# WPL 110: line 0 is home (ArduPilot's slot, frame 0, AMSL), then take-off, two waypoints,
# land. MAVProxy uploads line 0 as item 0; the FC stores it relative to home (0 m, here).
WAYPOINTS = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t2.0\t1
2\t0\t3\t16\t0\t0.3\t0\t0\t47.397760\t8.545594\t2.0\t1
3\t0\t3\t16\t0\t0.3\t0\t0\t47.397760\t8.545620\t2.0\t1
4\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


class MavProxy:
    """A MAVProxy child process on ``udpin:127.0.0.1:port`` (groundstation.sitl.runner); its
    output collected."""

    def __init__(self, port: int, workdir: Path, modules: str = "") -> None:
        if not MAVPROXY.exists():
            pytest.fail(f"mavproxy.py not found beside {sys.executable} (test extra)")
        workdir.mkdir(parents=True, exist_ok=True)
        self.child = runner.spawn(
            "mavproxy", [f"--master=udpin:127.0.0.1:{port}", "--state-basedir", str(workdir),
                         "--default-modules", "cmdlong,param,wp,arm,mode,misc"
                         + (f",{modules}" if modules else "")],
            script=MAVPROXY, stdin=True, merge_stderr=True, cwd=workdir,
            env={"HOME": str(workdir)})

    @property
    def lines(self) -> list[str]:
        return [line.rstrip() for line in self.child.lines()]

    def send(self, command: str) -> None:
        self.child.send_line(command)

    def wait_line(self, pred: Callable[[str], bool], timeout_s: float, what: str,
                  start: int = 0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for ln in self.lines[start:]:
                if pred(ln):
                    return ln
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy: no {what} within {timeout_s:g} s:\n"
                             + "\n".join(self.lines[-40:]))

    def stop(self) -> None:
        self.child.stop()  # stdin closed first: MAVProxy's input loop ends on EOF


def fly_with_mavproxy(port: int, workdir: Path, observer: MavClient) -> None:
    """Params, `wp load`, arm and MISSION_START from one MAVProxy; the flight is watched
    through ``observer`` (another client of the same FC)."""
    wp = workdir / "square.waypoints"
    wp.parent.mkdir(parents=True, exist_ok=True)
    wp.write_text(WAYPOINTS)
    mp = MavProxy(port, workdir / "mavproxy")
    try:
        from common.parameters import PARAMS

        mp.wait_line(lambda ln: f"Received {len(PARAMS)} parameters" in ln, 40,
                     "the parameter list fetched")
        n = len(mp.lines)
        mp.send("param show SMC_*")
        mp.wait_line(lambda ln: "SMC_LAM_ROLL" in ln, 10, "SMC_LAM_ROLL listed", n)
        for name in ("SMC_LAM_Z", "SMC_K_X", "SMC_SW_MODE"):
            mp.wait_line(lambda ln, k=name: k in ln, 5, f"{name} listed", n)
        mp.send("param set SMC_K_Z 0.4")
        wait = time.monotonic() + 10
        while observer.param_get("SMC_K_Z") != pytest.approx(0.4, rel=1e-6):
            assert time.monotonic() < wait, "SMC_K_Z not set by MAVProxy"
            time.sleep(0.2)
        n = len(mp.lines)
        mp.send(f"wp load {wp}")
        mp.wait_line(lambda ln: "Sent all 5 waypoints" in ln, 30, "mission upload done", n)
        mission = observer.mission_download()
        assert [it.command for it in mission] == [16, 22, 16, 16, 21]
        assert mission[0].alt_m == pytest.approx(0.0, abs=1e-3)  # home slot: 488 m AMSL
        mp.send("arm throttle")
        mp.wait_line(lambda ln: "ARM_DISARM: ACCEPTED" in ln, 10, "arm accepted", n)
        mp.send("long MISSION_START")
        mp.wait_line(lambda ln: "MISSION_START: ACCEPTED" in ln, 10, "mission start accepted", n)
        reached: set[int] = set()

        def done(m: ml.MavMessage) -> bool:
            if m.get_type() == "MISSION_ITEM_REACHED":
                reached.add(int(m.seq))
            return m.get_type() == "HEARTBEAT" and not m.base_mode & 128 and 4 in reached
        observer.wait_for(done, 90, "the mission flown, landed and disarmed")
        assert reached >= {0, 1, 2, 3, 4}, reached
    finally:
        mp.stop()


def test_mavproxy_lists_sets_params_loads_and_flies_a_mission(tmp_path: Path) -> None:
    with ml.UdpLink(bind=("127.0.0.1", 0)) as probe:
        port = probe.port
    obs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=254, compid=190)
    try:
        with Sitl(tmp_path, ["--speed", "3"], "off") as sitl:
            v = sitl.add_vehicle(1, f"127.0.0.1:{port}", "none")
            obs.remote = ("127.0.0.1", int(v["listen"]))
            observer = MavClient(obs)
            observer.wait_heartbeat(30)
            fly_with_mavproxy(port, tmp_path, observer)
    finally:
        obs.close()


def test_mavproxy_names_px4_modes_and_mode_land_lands(tmp_path: Path) -> None:
    """The FC says MAV_AUTOPILOT_PX4 (issue 15): MAVProxy's ``mode`` lists PX4's mode names;
    after ``takeoff 2``, ``mode LAND`` (a name, not numbers) lands the vehicle, and MAVProxy
    shows the mode it is in by name."""
    with ml.UdpLink(bind=("127.0.0.1", 0)) as probe:
        port = probe.port
    obs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=254, compid=190)
    try:
        with Sitl(tmp_path, ["--speed", "3"], "off") as sitl:
            v = sitl.add_vehicle(1, f"127.0.0.1:{port}", "none")
            obs.remote = ("127.0.0.1", int(v["listen"]))
            observer = MavClient(obs)
            observer.wait_heartbeat(30)
            mp = MavProxy(port, tmp_path / "mavproxy")
            try:
                from common.parameters import PARAMS

                mp.wait_line(lambda ln: f"Received {len(PARAMS)} parameters" in ln, 40,
                             "the parameter list fetched")
                n = len(mp.lines)
                mp.send("mode")
                listed = mp.wait_line(lambda ln: "Available modes" in ln, 10,
                                      "the mode list", n)
                names = {s.strip() for s in listed.split(":", 1)[1].split(",")}
                assert {"LAND", "RTL", "MISSION", "LOITER", "OFFBOARD", "TAKEOFF",
                        "POSCTL"} <= names, listed
                wait_armable(observer)
                n = len(mp.lines)
                mp.send("arm throttle")
                mp.wait_line(lambda ln: "ARM_DISARM: ACCEPTED" in ln, 10, "arm accepted", n)
                mp.send("takeoff 2")
                mp.wait_line(lambda ln: "NAV_TAKEOFF: ACCEPTED" in ln, 10,
                             "take-off accepted", n)
                observer.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                                  and m.z < -1.0, 30, "the vehicle above 1 m")
                n = len(mp.lines)
                mp.send("mode LAND")
                got = mp.wait_line(lambda ln: "DO_SET_MODE: ACCEPTED" in ln
                                   or MAVPROXY_PX4_MODE_BUG in ln, 10, "mode LAND sent", n)
                if MAVPROXY_PX4_MODE_BUG in got:
                    # MAVProxy 1.8.75 hands pymavlink's px4_map triple to set_mode as one
                    # argument, for every PX4 vehicle: send that same triple by hand.
                    base, main, sub = PX4_MAP_LAND
                    mp.send(f"long DO_SET_MODE {base} {main} {sub}")
                    mp.wait_line(lambda ln: "DO_SET_MODE: ACCEPTED" in ln, 10,
                                 "DO_SET_MODE LAND accepted", n)
                hb = observer.wait_for(lambda m: m.get_type() == "HEARTBEAT"
                                       and ml.px4_decode_custom_mode(m.custom_mode) == LAND,
                                       5, "the vehicle in LAND")
                assert hb.autopilot == ml.MAV_AUTOPILOT_PX4
                # MAVProxy names the mode it sees (its prompt and mode line: "LAND").
                mp.wait_line(lambda ln: "LAND" in ln and "DO_SET_MODE" not in ln
                             and "Available" not in ln, 10, "LAND shown by name", n)
                observer.wait_for(lambda m: m.get_type() == "HEARTBEAT"
                                  and not m.base_mode & 128, 60, "landed and disarmed")
                low = observer.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5,
                                        "position")
                assert abs(low.z) < 0.1, low
            finally:
                mp.stop()
    finally:
        obs.close()
