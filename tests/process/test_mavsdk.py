"""MAVSDK (the `mavsdk` package: the C++ library in-process) flies the FC (issue 5): health,
the SMC gains through its Param plugin, arm / take-off / land, a three-waypoint mission to
the end, an offboard position step; the flight modes it reports are the FC's.

The FC reports MAV_AUTOPILOT_PX4 with PX4's custom-mode layout (issue 15, for MAVProxy's and
QGC's mode names): MAVSDK then treats it as PX4, decodes its modes and sets them with
DO_SET_MODE in PX4's encoding; its parameters are all REAL32, so PX4's byte-wise integer
parameter encoding never comes into it."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.sitl.launcher import Sitl
from tests.sitl_helpers import wait_until

pytestmark = [pytest.mark.timeout(150), pytest.mark.usefixtures("kernels_warm")]
mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionNedYaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

HOME = (47.397742, 8.545594)


def free_port() -> int:
    # Below the ephemeral range: another worker's bind to port 0 cannot take it before
    # MAVSDK binds it.
    return ml.free_udp_port()


class MavsdkClient:
    """One Mavsdk instance listening on ``port`` (udpin), its first autopilot, plugins."""

    def __init__(self, port: int, sysid: int = 1) -> None:
        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        self.m = mavsdk.Mavsdk(cfg)
        assert self.m.add_any_connection(f"udpin://127.0.0.1:{port}") == \
            mavsdk.ConnectionResult.SUCCESS
        self.system = wait_until(lambda: next((s for s in self.m.get_systems()
                                               if s.get_system_id() == sysid
                                               and s.has_autopilot()), None), 30,
                                 f"MAVSDK to discover system {sysid}")
        self.tel, self.action = Telemetry(self.system), Action(self.system)
        self.param, self.mission = Param(self.system), Mission(self.system)
        self.offboard = Offboard(self.system)
        self.modes: list[FlightMode] = []
        self._lock = threading.Lock()

        def on_mode(mode: FlightMode, _ud: object) -> None:
            with self._lock:
                if not self.modes or self.modes[-1] != mode:
                    self.modes.append(FlightMode(mode))
        self._sub = self.tel.subscribe_flight_mode(on_mode)

    def seen_modes(self) -> list[FlightMode]:
        with self._lock:
            return list(self.modes)

    def rel_alt(self) -> float:
        return float(self.tel.position().relative_altitude_m)

    def close(self) -> None:
        self.m.destroy()


def healthy(c: MavsdkClient) -> bool:
    h = c.tel.health()
    return all((h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                h.is_local_position_ok, h.is_global_position_ok, h.is_home_position_ok,
                h.is_armable))


def fly_with_mavsdk(c: MavsdkClient) -> None:
    """The whole MAVSDK session the issue asks for, on one vehicle."""
    wait_until(lambda: healthy(c), 30, f"MAVSDK health all good ({c.tel.health()})")
    # Param plugin: get and set an SMC gain.
    k = c.param.get_param_float("SMC_K_Z")
    assert k == pytest.approx(0.33234, rel=1e-6)
    c.param.set_param_float("SMC_K_Z", 0.4)
    assert c.param.get_param_float("SMC_K_Z") == pytest.approx(0.4, rel=1e-6)
    # Arm, take off, land.
    c.action.set_takeoff_altitude(2.0)
    c.action.arm()
    wait_until(c.tel.armed, 5, "armed")
    c.action.takeoff()
    wait_until(lambda: c.rel_alt() > 1.8, 30, "climb to 2 m")
    wait_until(lambda: c.tel.flight_mode() == FlightMode.HOLD, 20, "HOLD after take-off")
    c.action.land()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.LAND, 5, "LAND mode")
    wait_until(lambda: not c.tel.armed(), 40, "landed and disarmed")
    modes = c.seen_modes()
    i_takeoff, i_land = modes.index(FlightMode.TAKEOFF), modes.index(FlightMode.LAND)
    assert i_takeoff < i_land and FlightMode.HOLD in modes[i_takeoff:i_land], modes
    # A three-waypoint mission, to the end.
    d = 2.0e-5  # ~2.2 m of latitude, ~1.5 m of longitude
    wps = [(HOME[0] + d, HOME[1], 3.0), (HOME[0] + d, HOME[1] + d, 3.0),
           (HOME[0], HOME[1] + d, 3.0)]
    items = [MissionItem(latitude_deg=la, longitude_deg=lo, relative_altitude_m=alt,
                         is_fly_through=False, acceptance_radius_m=0.5) for la, lo, alt in wps]
    c.mission.upload_mission(MissionPlan(items))
    progress: list[tuple[int, int]] = []
    c.mission.subscribe_mission_progress(
        lambda p, _ud: progress.append((int(p.current), int(p.total))))
    c.action.arm()
    c.mission.start_mission()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.MISSION, 5, "MISSION mode")
    wait_until(c.mission.is_mission_finished, 60, f"mission finished (progress {progress})")
    assert (3, 3) in progress and any(cur == 1 for cur, _ in progress), progress
    pos = c.tel.position()
    assert pos.latitude_deg == pytest.approx(HOME[0], abs=5e-6)
    assert pos.longitude_deg == pytest.approx(HOME[1] + d, abs=5e-6)
    # Offboard position step from where the mission ended: 2 m north, 1 m higher.
    ned = c.tel.position_velocity_ned().position
    target = PositionNedYaw(ned.north_m + 2.0, ned.east_m, ned.down_m - 1.0, 0.0)
    c.offboard.set_position_ned(target)
    c.offboard.start()
    wait_until(lambda: c.tel.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD mode")

    def near() -> bool:
        p = c.tel.position_velocity_ned().position
        c.offboard.set_position_ned(target)  # MAVSDK resends too; keep it fresh
        return math.dist((p.north_m, p.east_m, p.down_m),
                         (target.north_m, target.east_m, target.down_m)) < 0.15
    wait_until(near, 30, "offboard step reached")
    c.action.land()  # leaves offboard
    wait_until(lambda: not c.tel.armed(), 40, "landed and disarmed after the mission")


def test_mavsdk_health_params_takeoff_land_mission_offboard(tmp_path: Path) -> None:
    port = free_port()
    with Sitl(tmp_path, ["--speed", "3"], "off") as sitl:
        sitl.add_vehicle(1, "none", f"127.0.0.1:{port}")
        c = MavsdkClient(port)
        try:
            fly_with_mavsdk(c)
        finally:
            c.close()
