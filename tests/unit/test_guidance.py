"""Guidance (fc.core.guidance): smooth references with consistent feed-forward, mission planning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fc.core.guidance import (
    NAV_LAND,
    NAV_LOITER,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SET_SPEED,
    SET_YAW,
    GuidanceConfig,
    NavItem,
    plan_mission,
    reference_at,
)
from fc.core.mission_nav import nav_items
from groundstation.tuning.scenarios import circle_land
from missions import mission_path, read_mission_file

CFG = GuidanceConfig()
NAN3 = (math.nan, math.nan, math.nan)


def sample(table: np.ndarray, t0: float, t1: float, dt: float = 1e-3) -> tuple[np.ndarray, ...]:
    ts = np.arange(t0, t1, dt)
    refs = np.zeros((ts.size, 12))
    r = np.zeros(12)
    for i, t in enumerate(ts):
        reference_at(table, t, r)
        refs[i] = r
    return ts, refs


def mixed_plan() -> object:
    items = [
        NavItem(NAV_TAKEOFF, (math.nan, math.nan, 3.0), yaw_rad=0.5, seq=0),
        NavItem(NAV_WAYPOINT, (4.0, -2.0, 3.0), yaw_rad=-1.0, hold_s=2.0, seq=1),
        NavItem(SET_SPEED, speed_mps=2.0, seq=2),
        NavItem(NAV_LOITER, (8.0, -2.0, 3.0), radius_m=1.5, turns=1.5, clockwise=False, seq=3),
        NavItem(SET_YAW, yaw_rad=3.0, seq=4),
        NavItem(NAV_RTL, seq=5),
    ]
    return plan_mission(items, (0.0, 0.0, 0.0), 0.0, 0.0, CFG)


def test_feed_forward_is_the_derivative_of_the_reference() -> None:
    plan = mixed_plan()
    dt = 1e-3
    ts, refs = sample(plan.table, 0.0, plan.end_s + 1.0, dt)
    # Velocity vs position to 2 mm/s; acceleration vs velocity to 0.03 m/s^2 (a finite
    # difference straddling a segment join, where the feed-forward is exactly 0, sees the
    # join's float rounding).
    for pos, vel, tol in ((slice(0, 3), slice(3, 6), 2e-3), (slice(3, 6), slice(6, 9), 3e-2)):
        num = np.gradient(refs[:, pos], dt, axis=0)
        np.testing.assert_allclose(num[2:-2], refs[2:-2, vel], atol=tol)
    num_yaw = np.gradient(refs[:, 9], dt)
    np.testing.assert_allclose(num_yaw[2:-2], refs[2:-2, 10], atol=2e-3)


def test_references_are_continuous_across_segments() -> None:
    plan = mixed_plan()
    _, refs = sample(plan.table, 0.0, plan.end_s + 1.0, 1e-3)
    jumps = np.abs(np.diff(refs, axis=0)).max(axis=0)
    assert jumps[0:3].max() < 0.01  # position: no steps
    assert jumps[3:6].max() < 0.02  # velocity: no steps either (minimum jerk)
    assert jumps[9] < 0.01  # yaw


def test_plan_visits_items_in_order_and_returns_home() -> None:
    plan = mixed_plan()
    seqs = [s for s, _ in plan.item_done_s]
    times = [t for _, t in plan.item_done_s]
    assert seqs == [0, 1, 2, 3, 4, 5] and times == sorted(times)
    r = np.zeros(12)
    reference_at(plan.table, times[0], r)
    assert r[2] == pytest.approx(3.0) and r[9] == pytest.approx(0.5)  # take-off height, yaw
    reference_at(plan.table, times[1] - 1.0, r)  # during the waypoint's 2 s hold
    np.testing.assert_allclose(r[0:3], (4.0, -2.0, 3.0), atol=1e-9)
    assert r[9] == pytest.approx(-1.0)
    reference_at(plan.table, plan.end_s + 5.0, r)
    np.testing.assert_allclose(r[0:3], (0.0, 0.0, 0.0), atol=1e-9)  # landed at home


def test_circle_keeps_its_radius_direction_and_speed() -> None:
    items = [NavItem(SET_SPEED, speed_mps=1.0), NavItem(NAV_LOITER, (1.0, 0.0, 2.0),
                                                         radius_m=1.0, turns=1.0)]
    plan = plan_mission(items, (0.0, 0.0, 2.0), 0.0, 0.0, CFG)
    assert plan.end_s == pytest.approx(2 * math.pi)  # mean speed 1 m/s over 2 pi m
    ts, refs = sample(plan.table, 0.0, plan.end_s, 1e-3)
    radius = np.hypot(refs[:, 0] - 1.0, refs[:, 1])
    np.testing.assert_allclose(radius, 1.0, atol=1e-12)
    # Clockwise seen from above: starting west of the centre, the vehicle heads north.
    quarter = ts.size // 4
    assert refs[quarter, 1] > 0.5
    speed = np.hypot(refs[:, 3], refs[:, 4])
    assert speed.max() == pytest.approx(1.875, rel=1e-3)  # minimum-jerk peak = 1.875 x mean


def test_loiter_off_the_circle_flies_to_its_edge_first() -> None:
    items = [NavItem(NAV_LOITER, (5.0, 0.0, 2.0), radius_m=1.0, turns=1.0)]
    plan = plan_mission(items, (0.0, 0.0, 2.0), 0.0, 0.0, CFG)
    r = np.zeros(12)
    reference_at(plan.table, plan.table[0, 2], r)
    np.testing.assert_allclose(r[0:3], (4.0, 0.0, 2.0), atol=1e-9)


def test_land_descends_to_the_ground_at_the_landing_speed() -> None:
    plan = plan_mission([NavItem(NAV_LAND)], (2.0, 3.0, 2.0), 0.3, 10.0, CFG)
    assert plan.end_s == pytest.approx(10.0 + 2.0 / CFG.land_speed_mps)
    r = np.zeros(12)
    reference_at(plan.table, plan.end_s, r)
    np.testing.assert_allclose(r[0:3], (2.0, 3.0, 0.0), atol=1e-12)


def test_shipped_circle_land_mission_is_the_papers_scenario() -> None:
    mission, home = read_mission_file(mission_path("circle_land"))
    from common.frames import Home

    items = nav_items(mission, Home(*home))
    kinds = [it.kind for it in items]
    assert kinds == [NAV_TAKEOFF, SET_YAW, SET_SPEED, NAV_LOITER, NAV_LAND]
    assert items[0].yaw_rad == pytest.approx(math.radians(5.0))  # heading 85 deg = ENU 5 deg
    scn = circle_land()
    _, refs = sample(scn.table, 0.0, scn.duration_s, 1e-2)
    assert refs[:, 2].max() == pytest.approx(2.0, abs=1e-6)
    np.testing.assert_allclose(refs[-1, 0:3], 0.0, atol=0.01)
    np.testing.assert_allclose(refs[:, 9], math.radians(5.0), atol=math.radians(5.0) + 1e-9)
    circle = scn.plan.table[scn.plan.table[:, 0] == 2]
    # One turn in 10 s, up to the 1e-7 deg rounding of the centre (a few mm of radius).
    assert circle.shape[0] == 1 and circle[0, 2] - circle[0, 1] == pytest.approx(10.0, rel=5e-3)
