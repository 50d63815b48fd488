"""The fence geometry (fc.core.geofence): point in polygon, zones in local metres, breach
semantics (inclusion/exclusion, the cylinder); and the fence failsafe built on it
(fc.vehicle.failsafes: once per excursion, the arming check, the action), and the shipped
example fence against the circle_land flight."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.frames import Home, enu_to_geodetic
from common.mavlink.modes import RTL
from fc.core.geofence import (
    Zone,
    distance_to_boundary,
    fence_violation,
    local_zones,
    point_in_polygon,
    zone_edge_distance,
    zone_violation,
)
from fc.vehicle.failsafes import Failsafes, Geofence
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services.mission import FenceStore, MissionStore
from missions import read_plan_file
from missions.model import Fence, FenceCircle, FencePolygon

HOME = Home()
ROOT = Path(__file__).resolve().parents[2]
SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))


def winding_number(x: float, y: float, vertices: tuple[tuple[float, float], ...]) -> int:
    """An independent inside test: the total angle the boundary turns about the point."""
    v = np.asarray(vertices) - (x, y)
    a = np.arctan2(v[:, 1], v[:, 0])
    d = np.diff(np.append(a, a[0]))
    d = (d + np.pi) % (2 * np.pi) - np.pi
    return int(round(d.sum() / (2 * np.pi)))


@st.composite
def star_polygons(draw: st.DrawFn) -> tuple[tuple[float, float], ...]:
    """Simple polygons: vertices at increasing angles about the origin, random radii."""
    n = draw(st.integers(3, 12))
    angles = sorted(draw(st.lists(st.floats(0.0, 2 * math.pi, exclude_max=True), min_size=n,
                                  max_size=n, unique=True)))
    if any(b - a < 1e-3 for a, b in zip(angles, angles[1:], strict=False)) or \
            angles[0] + 2 * math.pi - angles[-1] < 1e-3:
        angles = [2 * math.pi * i / n for i in range(n)]
    radii = draw(st.lists(st.floats(0.5, 50.0), min_size=n, max_size=n))
    return tuple((r * math.cos(t), r * math.sin(t)) for r, t in zip(radii, angles, strict=True))


@settings(max_examples=300, deadline=None)
@given(star_polygons(), st.floats(-60, 60), st.floats(-60, 60))
def test_point_in_polygon_agrees_with_the_winding_number(poly, x, y) -> None:
    if distance_to_boundary(x, y, poly) < 1e-6:
        return  # on an edge either answer is right
    inside = point_in_polygon(x, y, poly)
    assert inside == (winding_number(x, y, poly) != 0)
    # Neither the direction nor the first vertex matters.
    assert point_in_polygon(x, y, poly[::-1]) == inside
    assert point_in_polygon(x, y, poly[1:] + poly[:1]) == inside


@settings(max_examples=100, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_point_in_polygon_is_translation_invariant(x, y, dx, dy) -> None:
    moved = tuple((a + dx, b + dy) for a, b in SQUARE)
    if distance_to_boundary(x, y, SQUARE) < 1e-6:
        return
    assert point_in_polygon(x + dx, y + dy, moved) == point_in_polygon(x, y, SQUARE)


def test_square_and_concave_polygon_cases() -> None:
    assert point_in_polygon(0.5, 0.5, SQUARE) and not point_in_polygon(1.5, 0.5, SQUARE)
    assert distance_to_boundary(0.2, 0.5, SQUARE) == pytest.approx(0.2)
    assert distance_to_boundary(2.0, 2.0, SQUARE) == pytest.approx(math.sqrt(2))
    u_shape = ((0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3))
    assert point_in_polygon(0.5, 2.5, u_shape) and not point_in_polygon(1.5, 2.5, u_shape)


def _fence_from_enu(polys: list[tuple[bool, list[tuple[float, float]]]],
                    circles: list[tuple[bool, tuple[float, float], float]] = ()) -> Fence:  # type: ignore[assignment]
    def ll(e: float, n: float) -> tuple[float, float]:
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, HOME)
        return (lat, lon)
    return Fence(tuple(FencePolygon(inc, tuple(ll(*v) for v in vs)) for inc, vs in polys),
                 tuple(FenceCircle(inc, ll(*c), r) for inc, c, r in circles))


def test_local_zones_come_back_in_metres_about_home() -> None:
    fence = _fence_from_enu([(True, [(-10, -10), (10, -10), (10, 10), (-10, 10)])],
                            [(False, (3.0, 4.0), 2.0)])
    poly, circle = local_zones(fence, HOME)
    assert poly.name == "inclusion polygon 1" and circle.name == "exclusion circle 1"
    assert np.allclose(poly.vertices_m, [(-10, -10), (10, -10), (10, 10), (-10, 10)], atol=1e-3)
    assert np.allclose(circle.center_m, (3.0, 4.0), atol=1e-3) and circle.radius_m == 2.0


def test_breach_semantics_inclusion_exclusion_and_the_cylinder() -> None:
    a = Zone("inclusion polygon 1", True, ((-5, -5), (5, -5), (5, 5), (-5, 5)))
    b = Zone("inclusion circle 1", True, (), (4.0, 0.0), 4.0)
    hole = Zone("exclusion circle 1", False, (), (2.0, 0.0), 0.5)
    zones = (a, b, hole)
    assert zone_violation(zones, 1.0, 0.0) is None  # inside both inclusions, not in the hole
    # Several inclusion zones: inside all of them (PX4's navigator, ArduPilot's AC_Fence).
    why = zone_violation(zones, -2.0, 0.0)
    assert why is not None and why.startswith("outside inclusion circle 1 (2.0 m beyond")
    assert "inside exclusion circle 1" in (zone_violation(zones, 2.1, 0.0) or "")
    assert "outside inclusion polygon 1" in (zone_violation(zones, 6.0, 0.0) or "")
    assert zone_violation((hole,), 0.0, 0.0) is None  # only exclusions: anywhere else is fine
    f = Geofence(max_ver_m=3.0, zones=zones)
    assert f.breach((1.0, 0.0, 1.0)) is None
    assert "outside inclusion polygon 1" in (f.breach((6.0, 0.0, 1.0)) or "")
    assert f.breach((7.0, 0.0, 1.0)) is None  # once per excursion
    assert f.breach((1.0, 0.0, 1.0)) is None  # back inside: re-armed
    assert "ceiling 3 m" in (f.breach((1.0, 0.0, 4.0)) or "")  # the parameter limits stand


def test_fence_violation_checks_the_cylinder_first_then_the_zones() -> None:
    hole = Zone("exclusion circle 1", False, (), (30.0, 0.0), 5.0)
    assert fence_violation(3.0, 4.0, 2.0, 10.0, 5.0, ()) is None
    assert fence_violation(8.0, 7.0, 2.0, 10.0, 5.0, ()) == "10.6 m out, radius 10 m"
    assert fence_violation(0.0, 0.0, 6.0, 10.0, 5.0, ()) == "6.0 m up, ceiling 5 m"
    assert fence_violation(1e6, 0.0, 1e6, 0.0, 0.0, ()) is None  # both limits off
    assert fence_violation(0.0, 0.0, -50.0, 10.0, 5.0, ()) is None  # no floor
    # Inside the hole and outside the radius: the radius is told.
    assert fence_violation(30.0, 0.0, 1.0, 20.0, 0.0, (hole,)) == "30.0 m out, radius 20 m"
    assert fence_violation(30.0, 0.0, 1.0, 0.0, 0.0, (hole,)) == \
        "inside exclusion circle 1 (5.0 m within its edge)"
    # The zones are checked east, north: the hole is east of home, not north.
    assert fence_violation(0.0, 30.0, 1.0, 0.0, 0.0, (hole,)) is None


def _flight_and_failsafes(fence: Fence, action: float = 3.0
                          ) -> tuple[Flight, Failsafes, FenceStore]:
    reg = ParamRegistry(None)
    reg.set("GF_ACTION", action)
    flight = Flight(reg, HOME)
    store = FenceStore(None)
    store.set(fence)
    return flight, Failsafes(reg, flight, store), store


def _put(flight: Flight, e: float, n: float, u: float, t_s: float) -> None:
    x = np.zeros(12)
    x[3:6] = (e, n, u)
    flight.set_state(x, t_s)


def test_arming_outside_the_fence_is_refused_with_the_reason() -> None:
    fence = _fence_from_enu([(True, [(-3, -3), (3, -3), (3, 3), (-3, 3)])])
    flight, fs, store = _flight_and_failsafes(fence)
    _put(flight, 5.0, 0.0, 0.0, 0.0)
    assert fs.fence_status() == (True, False)  # standing outside: not healthy
    # fc.vehicle.arming's geofence check asks this (tests/protocol/test_arming.py: the ARM).
    why = fs.arm_problem()
    assert why is not None and why.startswith("outside the geofence: outside "
                                              "inclusion polygon 1 (2.0 m beyond its edge)")
    store.set(Fence())  # fence cleared: the store's new version is taken up at once
    assert fs.arm_problem() is None


def test_arming_is_not_checked_without_a_fence_action() -> None:
    fence = _fence_from_enu([(True, [(-3, -3), (3, -3), (3, 3), (-3, 3)])])
    flight, fs, _ = _flight_and_failsafes(fence, action=0.0)
    _put(flight, 5.0, 0.0, 0.0, 0.0)
    assert flight.arm(plant_alive=True) is None
    assert fs.fence_status() == (False, True)  # no action: no fence in SYS_STATUS


def test_breach_in_flight_takes_the_action_once_and_rearms() -> None:
    fence = _fence_from_enu([(True, [(-3, -3), (3, -3), (3, 3), (-3, 3)])],
                            [(False, (-2.0, -2.0), 0.5)])
    flight, fs, _ = _flight_and_failsafes(fence)
    _put(flight, 0.0, 0.0, 2.0, 0.0)
    assert flight.arm(plant_alive=True) is None
    assert fs.check_fence() == []
    _put(flight, 0.0, 3.2, 2.0, 0.01)
    ((sev, text),) = fs.check_fence()
    assert sev == 2 and text.startswith("Geofence: outside inclusion polygon 1 (0.2 m") \
        and text.endswith(": rtl")
    assert flight.mode == RTL
    assert fs.check_fence() == []  # reported once
    assert fs.fence_status() == (True, False)  # SYS_STATUS: a fence, breached
    _put(flight, 0.0, 0.0, 2.0, 0.02)
    assert fs.check_fence() == []
    assert fs.fence_status() == (True, True)
    _put(flight, -2.0, -2.1, 2.0, 0.03)  # re-armed: the exclusion circle fires
    ((_, text),) = fs.check_fence()
    assert "inside exclusion circle 1" in text


def test_the_vehicle_hands_the_mission_stores_fence_to_its_failsafes(tmp_path: Path) -> None:
    from common import mavlink as ml
    from fc.vehicle.vehicle import build_vehicle

    reg = ParamRegistry(tmp_path / "params.json")
    store = MissionStore(tmp_path / "mission.json")
    v = build_vehicle(reg, store, HOME, 1, ml.MemoryLink(1, 1))
    assert v.failsafes.fences is store.fence  # one fence per state dir, passed in


def test_circle_land_flown_inside_the_example_fence_never_breaches() -> None:
    from groundstation.tuning.rollout import TR_X
    from groundstation.tuning.scenarios import circle_land
    from groundstation.tuning.sim import simulate
    from missions import gains_path, read_gains

    plan = read_plan_file(ROOT / "missions" / "fence_example.plan")
    zones = local_zones(plan.fence, HOME)
    assert [z.name for z in zones] == ["inclusion polygon 1", "exclusion circle 1"]
    gains = read_gains(gains_path("paper-pso"))
    run = simulate(circle_land(path=ROOT / "missions" / "fence_example.plan"),
                   gains.as_array())
    xy = run.trace[:, TR_X + 3:TR_X + 5]
    assert np.ptp(xy[:, 0]) > 1.5  # the circle was flown
    margins = [min(distance_for(z, x, y) for z in zones) for x, y in xy[::10]]
    assert all(zone_violation(zones, float(x), float(y)) is None for x, y in xy)
    assert min(margins) > 1.0, min(margins)  # well clear of every edge, not just inside


def distance_for(zone: Zone, x: float, y: float) -> float:
    return zone_edge_distance(zone, float(x), float(y))
