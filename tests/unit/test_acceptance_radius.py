"""A mission item's own acceptance radius (MAV_CMD_NAV_WAYPOINT param2) replaces NAV_ACC_RAD
for that waypoint, as PX4's navigator does (0: NAV_ACC_RAD): read from a .plan and a WPL file
into the planner's items (fc.core.mission_nav), its corner flown at the speed that radius
allows (PX4's sqrt(MPC_XY_TRAJ_P MPC_ACC_HOR r tan(alpha/2))) and passed within it (NAV_TRAJ
1), closed loop with the FC's Flight on the plant model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.frames import Home, geodetic_to_enu
from fc.core.control import R_POS, R_VEL
from fc.core.cornering import corner_speed
from fc.core.guidance import NAV_WAYPOINT, GuidanceConfig, plan_mission, reference_at
from fc.core.mission_nav import nav_items
from fc.core.shaping import ShapingLimits
from fc.vehicle.flight import Flight
from missions import read_mission_file, write_mission_file
from missions.model import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from tests.unit.test_guidance_speed import DT, TILT_BOUND_DEG, flight_run

HOME = Home()
LIM = ShapingLimits()
NAV_ACC_RAD_M = 10.0
CORNER_ENU = (120.0, 0.0, 25.0)  # a 90 deg corner between two 120 m legs at 25 m


def _latlon(e: float, n: float) -> tuple[float, float]:
    """WGS84 of an ENU point near home (small offsets: the local tangent plane)."""
    lat = HOME.lat_deg + math.degrees(n / 6378137.0)
    lon = HOME.lon_deg + math.degrees(e / (6378137.0 * math.cos(math.radians(HOME.lat_deg))))
    return lat, lon


def _mission(corner_radius_m: float) -> tuple[MissionItem, ...]:
    """Up to 25 m, east 120 m, the corner (param2 ``corner_radius_m``), north 120 m, RTL."""
    out = [MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, param1=1.0, param2=10.0,
                       param3=-1.0)]
    for e, n, r in ((0.0, 0.0, 0.0), (CORNER_ENU[0], CORNER_ENU[1], corner_radius_m),
                    (120.0, 120.0, 0.0)):
        lat, lon = _latlon(e, n)
        out.append(MissionItem(MAV_CMD_NAV_WAYPOINT, param2=r, lat_deg=lat, lon_deg=lon,
                               alt_m=25.0))
    out.append(MissionItem(MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return tuple(out)


def _corner_enu() -> np.ndarray:
    e, n, _ = geodetic_to_enu(*_latlon(CORNER_ENU[0], CORNER_ENU[1]), HOME.alt_m + 25.0, HOME)
    return np.array([e, n, 25.0])


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_param2_is_read_from_the_file_into_the_waypoint(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"corner{suffix}"
    write_mission_file(path, _mission(2.0), (HOME.lat_deg, HOME.lon_deg, HOME.alt_m))
    mission, _ = read_mission_file(path)
    wps = [it for it in nav_items(mission, HOME) if it.kind == NAV_WAYPOINT]
    assert [it.acc_rad_m for it in wps] == [0.0, 2.0, 0.0]


def _plan_rows(corner_radius_m: float) -> np.ndarray:
    cfg = GuidanceConfig(traj=1, xy_cruise_mps=10.0, acc_rad_m=NAV_ACC_RAD_M)
    plan = plan_mission(nav_items(_mission(corner_radius_m), HOME), np.array([0, 0, 25.0]),
                        0.0, 0.0, cfg)
    ref, rows = np.zeros(12), []
    for t in np.arange(0.0, plan.table[-1, 1], DT):
        reference_at(plan.table, float(t), ref)
        rows.append(ref.copy())
    return np.array(rows)


@pytest.mark.parametrize("radius", [0.5, 2.0, 5.0])
def test_the_items_radius_sets_its_corner_speed_and_how_near_it_is_passed(radius: float
                                                                          ) -> None:
    rows = _plan_rows(radius)
    d = np.linalg.norm(rows[:, R_POS:R_POS + 3] - _corner_enu(), axis=1)
    k = int(np.argmin(d[: len(d) // 2]))  # nearest the corner (the RTL flies back later)
    assert d[k] <= radius + 1e-6
    v_corner = float(np.hypot(rows[k, R_VEL], rows[k, R_VEL + 1]))
    # PX4's corner speed with the item's radius (not NAV_ACC_RAD's 3.87 m/s) bounds it.
    assert v_corner <= corner_speed(math.pi / 2, LIM.acc_hor_mps2, radius, 0.5) + 1e-6
    assert v_corner > 0.5 * corner_speed(math.pi / 2, LIM.acc_hor_mps2, radius, 0.5)


def test_param2_zero_is_nav_acc_rad_bit_for_bit() -> None:
    cfg = GuidanceConfig(traj=1, xy_cruise_mps=10.0, acc_rad_m=NAV_ACC_RAD_M)
    start = np.array([0.0, 0.0, 25.0])
    zero = plan_mission(nav_items(_mission(0.0), HOME), start, 0.0, 0.0, cfg)
    same = plan_mission(nav_items(_mission(NAV_ACC_RAD_M), HOME), start, 0.0, 0.0, cfg)
    np.testing.assert_array_equal(zero.table, same.table)
    assert zero.item_done_s == same.item_done_s


def test_a_mission_with_a_tight_corner_is_flown_within_it() -> None:
    state = {"started": False}

    def script(f: Flight, t: float) -> None:
        if not state["started"]:
            assert f.start_mission(_mission(1.0)) is None
            state["started"] = True
    r = flight_run(script, 200.0)
    pos = r["pos"]
    d = np.linalg.norm(pos - _corner_enu(), axis=1)
    assert d.min() <= 1.0  # the vehicle, not only its reference (measured 0.26 m)
    assert r["tilt"].max() <= TILT_BOUND_DEG
    assert list(r["reached"]) == [0, 1, 2, 3, 4] and not r["armed"]
