"""MAVSDK's ordinary calls against the real plant and FC processes (issue 16): info.get_version,
action.goto_location (DO_REPOSITION), action.set_current_speed (DO_CHANGE_SPEED),
action.do_orbit (DO_ORBIT), action.hold; a mission with return-to-launch uploaded by
mission.upload_mission and one imported from a QGC `.plan` by mission_raw, each flown to the
end and landed; rally points uploaded by mission_raw and used by RTL; and `quad-gcs mission
upload` of that `.plan`. Each call succeeds as PX4 SITL answers it, and the vehicle stays
upright throughout (tilt within MPC_TILTMAX_AIR and a margin)."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import pytest

from common.frames import Home, enu_to_geodetic, geodetic_to_enu
from common.parameters import SPEC_BY_NAME
from groundstation.sitl.launcher import Sitl
from tests.process.test_mavsdk import HOME, MavsdkClient, free_port, healthy, wait_until
from tests.sitl_helpers import ROOT, Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import OrbitYawBehavior  # noqa: E402
from mavsdk.plugins.info import Info  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

RTL_PLAN = ROOT / "missions" / "circle_rtl.plan"
HOME_AMSL_M = 488.0
TILT_LIMIT_DEG = SPEC_BY_NAME["MPC_TILTMAX_AIR"].default + 5.0
"""No ordinary command may tilt the vehicle past MPC_TILTMAX_AIR and a small margin (the
issue's bound)."""


class Watch:
    """The largest tilt (deg) and the lowest relative altitude while airborne, from MAVSDK's
    attitude and position callbacks."""

    def __init__(self, c: MavsdkClient) -> None:
        self.tilt_deg = 0.0
        self.phase = ""  # what the test was doing (set by it)
        self.worst = ""  # the phase of the largest tilt
        self.lock = threading.Lock()

        def on_att(att: object, _ud: object) -> None:
            roll, pitch = att.roll_deg, att.pitch_deg  # type: ignore[attr-defined]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(math.radians(roll))
                                                        * math.cos(math.radians(pitch))))))
            with self.lock:
                if tilt > self.tilt_deg:
                    self.tilt_deg, self.worst = tilt, self.phase
        self._sub = c.tel.subscribe_attitude_euler(on_att)
        self.texts: list[str] = []
        self._sub_text = c.tel.subscribe_status_text(
            lambda st, _ud: self.texts.append(str(st.text)))


def _enu(c: MavsdkClient) -> tuple[float, float, float]:
    p = c.tel.position()
    e, n, _ = geodetic_to_enu(p.latitude_deg, p.longitude_deg, HOME_AMSL_M, Home(*HOME, 488.0))
    return e, n, float(p.relative_altitude_m)


def _latlon(e_m: float, n_m: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(e_m, n_m, 0.0, Home(*HOME, HOME_AMSL_M))
    return lat, lon


def _is_a_commit(prefix: str) -> bool:
    """Is ``prefix`` the start of a commit of this checkout's history (its HEAD or one of
    the last commits on its branch, read from .git's logs without running git)?"""
    from fc.vehicle.streams import ROOT_DIR
    log = ROOT_DIR / ".git" / "logs" / "HEAD"
    hashes = [line.split()[1] for line in log.read_text().splitlines() if line.strip()]
    return any(h.startswith(prefix) for h in hashes[-200:])


def _version_and_commands(c: MavsdkClient, watch: Watch) -> None:
    # info.get_version: the package version and the checkout's commit.
    import importlib.metadata

    from fc.vehicle.streams import ROOT_DIR, git_commit
    v = Info(c.system).get_version()
    major, minor, patch = (int(p) for p in
                           importlib.metadata.version("quad-smc-sitl").split(".")[:3])
    assert (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch) == (major, minor, patch)
    commit = git_commit(ROOT_DIR)
    # The commit the FC read when it started (others may commit while the test runs) is
    # in the log; MAVSDK's binding may cut the string short, never to less than 8 digits.
    reported = v.flight_sw_git_hash
    assert commit and len(reported) >= 8 and reported != "0" * len(reported), reported
    assert _is_a_commit(reported), reported
    # Take off, then goto 8 m north, 4 m up, facing east.
    c.action.set_takeoff_altitude(2.5)
    c.action.arm()
    c.action.takeoff()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.HOLD and c.rel_alt() > 2.3, 40,
               "take-off to 2.5 m, then HOLD")
    lat, lon = _latlon(0.0, 8.0)
    watch.phase = "goto"
    c.action.goto_location(lat, lon, HOME_AMSL_M + 4.0, 90.0)  # deg; sent as rad
    wait_until(lambda: math.dist(_enu(c), (0.0, 8.0, 4.0)) < 0.3, 60,
               f"goto 8 m north, 4 m up (at {_enu(c)})")
    assert c.tel.flight_mode() == FlightMode.HOLD
    wait_until(lambda: abs(math.remainder(c.tel.attitude_euler().yaw_deg - 90.0, 360.0)) < 5.0,
               20, f"facing east (yaw {c.tel.attitude_euler().yaw_deg} deg)")
    # Another goto, at the same altitude, and a speed change on the way (DO_CHANGE_SPEED).
    lat, lon = _latlon(6.0, 8.0)
    c.action.goto_location(lat, lon, HOME_AMSL_M + 4.0, float("nan"))
    watch.phase = "goto, speed"
    c.action.set_current_speed(2.0)
    wait_until(lambda: math.dist(_enu(c), (6.0, 8.0, 4.0)) < 0.3, 40, "second goto")
    # Orbit 3 m about a point 3 m west, 1.5 m/s, facing the centre.
    lat, lon = _latlon(3.0, 8.0)
    watch.phase = "orbit"
    c.action.do_orbit(3.0, 1.5, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon,
                      HOME_AMSL_M + 4.0)
    wait_until(lambda: math.hypot(c.tel.velocity_ned().north_m_s,
                                  c.tel.velocity_ned().east_m_s) > 1.3, 40, "orbit at speed")
    seen = []
    for _ in range(40):  # 4 s of orbit at a 0.1 s sampling (not paced: a few laps at most)
        e, n, up = _enu(c)
        seen.append((math.hypot(e - 3.0, n - 8.0), up))
        threading.Event().wait(0.1)
    assert all(abs(r - 3.0) < 0.4 and abs(up - 4.0) < 0.3 for r, up in seen), seen
    watch.phase = "hold"
    c.action.hold()
    wait_until(lambda: math.hypot(c.tel.velocity_ned().north_m_s,
                                  c.tel.velocity_ned().east_m_s) < 0.2, 30, "hold stops")
    assert c.tel.armed(), watch.texts
    watch.phase = "land"
    c.action.land()
    wait_until(lambda: not c.tel.armed(), 60, "landed and disarmed")
    assert watch.tilt_deg < TILT_LIMIT_DEG, (watch.tilt_deg, watch.worst, watch.texts)


def _mission_with_rtl(c: MavsdkClient, watch: Watch) -> None:
    """mission.upload_mission with return-to-launch after it: MAVSDK appends
    NAV_RETURN_TO_LAUNCH in MAV_FRAME_MISSION."""
    d = 2.5e-5
    items = [MissionItem(latitude_deg=la, longitude_deg=lo, relative_altitude_m=3.0,
                         is_fly_through=False, acceptance_radius_m=0.5, speed_m_s=1.5)
             for la, lo in ((HOME[0] + d, HOME[1]), (HOME[0] + d, HOME[1] + d))]
    c.mission.set_return_to_launch_after_mission(True)
    c.mission.upload_mission(MissionPlan(items))
    texts_before = len(watch.texts)
    c.action.arm()
    c.mission.start_mission()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.MISSION, 10, "MISSION mode")
    wait_until(lambda: not c.tel.armed(), 120, "mission and its RTL flown, landed, disarmed")
    wait_until(lambda: "Landing detected: disarmed" in watch.texts[texts_before:], 10,
               f"the landing detector's text ({watch.texts[texts_before:]})")
    # The position MAVSDK holds may be a sample from the last of the descent: GLOBAL_POSITION_INT
    # streams at 5 Hz of wall time, 0.6 s of sim time at 3x (CI once read 0.31 m up at the
    # disarm, exactly over home). The next sample on the ground is waited for.
    wait_until(lambda: c.rel_alt() < 0.15, 10, f"the position on the ground ({_enu(c)})")
    e, n, up = _enu(c)
    assert math.hypot(e, n) < 0.3 and up < 0.15, (e, n, up)  # home again


def _mission_raw_import(c: MavsdkClient, watch: Watch) -> None:
    raw = MissionRaw(c.system)
    data = raw.import_qgroundcontrol_mission(str(RTL_PLAN))
    assert [(i.command, i.frame) for i in data.mission_items][-1] == (20, 2)
    raw.upload_mission(data.mission_items)
    c.action.arm()
    raw.start_mission()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.MISSION, 10, "MISSION mode")
    wait_until(lambda: not c.tel.armed(), 120, "the .plan flown to its RTL, landed, disarmed")
    e, n, _ = _enu(c)
    assert math.hypot(e, n) < 0.3, (e, n)


def _rally_rtl(c: MavsdkClient, tmp_path: Path) -> None:
    """mission_raw.upload_rally_points: a rally point 6 m east, kept in the state dir; RTL
    from 5 m east of home returns to it (the nearer) and lands there."""
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    raw = MissionRaw(c.system)
    lat, lon = _latlon(6.0, 0.0)
    raw.upload_rally_points([RawItem(0, 6, 5100, 0, 1, 0.0, 0.0, 0.0, 0.0,
                                     int(round(lat * 1e7)), int(round(lon * 1e7)), 5.0, 2)])
    assert list(tmp_path.rglob("rally.json")), "rally points kept in the state dir"
    c.action.arm()
    c.action.takeoff()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.HOLD and c.rel_alt() > 2.3, 40,
               "take-off")
    lat, lon = _latlon(5.0, 0.0)
    c.action.goto_location(lat, lon, HOME_AMSL_M + 2.5, float("nan"))
    wait_until(lambda: math.dist(_enu(c), (5.0, 0.0, 2.5)) < 0.3, 40, "5 m east")
    c.action.return_to_launch()
    wait_until(lambda: not c.tel.armed(), 90, "RTL to the rally point, landed, disarmed")
    e, n, _ = _enu(c)
    assert math.hypot(e - 6.0, n) < 0.3, (e, n)


def test_mavsdk_version_goto_speed_orbit_and_missions_with_rtl(tmp_path: Path) -> None:
    port = free_port()
    with Sitl(tmp_path, ["--speed", "3"], "off") as sitl:
        sitl.add_vehicle(1, "none", f"127.0.0.1:{port}")
        c = MavsdkClient(port)
        try:
            watch = Watch(c)
            wait_until(lambda: healthy(c), 30, f"MAVSDK health all good ({c.tel.health()})")
            _version_and_commands(c, watch)
            watch.phase = "mission.upload_mission + RTL"
            _mission_with_rtl(c, watch)
            watch.phase = "mission_raw import + RTL"
            _mission_raw_import(c, watch)
            watch.phase = "rally points + RTL"
            _rally_rtl(c, tmp_path)
            assert watch.tilt_deg < TILT_LIMIT_DEG, (watch.tilt_deg, watch.worst)
            print(f"largest tilt {watch.tilt_deg:.1f} deg, in {watch.worst}")
        finally:
            c.close()


def test_quad_gcs_uploads_and_flies_a_qgc_plan_with_rtl(tmp_path: Path) -> None:
    with Vehicle(tmp_path, ["--speed", "4"], paused=False) as v:
        r = quad_gcs("--connect", v.listen, "mission", "upload", str(RTL_PLAN))
        assert r.returncode == 0, r.stdout + r.stderr
        assert quad_gcs("--connect", v.listen, "arm").returncode == 0
        r = quad_gcs("--connect", v.listen, "mission", "start")
        assert r.returncode == 0, r.stdout + r.stderr
        # The wait is the vehicle's flight: its wall time is the plant's pace, less on a
        # loaded machine (quad-gcs's default, 10 s, is about the flight at --speed 4).
        r = quad_gcs("--connect", v.listen, "wait-landed", "--timeout", "100", timeout=120.0)
        assert r.returncode == 0, r.stdout + r.stderr
        mission = v.client.mission_download()
        assert [(i.command, i.frame) for i in mission][-1] == (20, 2)
