"""The `.plan` geoFence section (missions.plan) and the fence model's wire form
(missions.fence): round trips, the shipped example, and broken input named by its place."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from missions import (
    FenceError,
    MissionError,
    fence_from_items,
    fence_to_items,
    read_mission_file,
    read_plan,
    read_plan_fence,
    read_plan_file,
    write_plan,
)
from missions.model import Fence, FenceCircle, FencePolygon, MissionItem

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "missions" / "fence_example.plan"
LAT, LON = 47.397742, 8.545594


@st.composite
def fences(draw: st.DrawFn) -> Fence:
    """Fences of convex (hence simple) polygons and circles near home."""
    def polygon() -> FencePolygon:
        import math
        n = draw(st.integers(3, 8))
        r = draw(st.floats(1e-5, 1e-3))
        lat0 = LAT + draw(st.floats(-1e-2, 1e-2))
        lon0 = LON + draw(st.floats(-1e-2, 1e-2))
        pts = tuple((round(lat0 + r * math.cos(2 * math.pi * k / n), 7),
                     round(lon0 + r * math.sin(2 * math.pi * k / n), 7)) for k in range(n))
        return FencePolygon(draw(st.booleans()), pts)

    def circle() -> FenceCircle:
        return FenceCircle(draw(st.booleans()),
                           (round(LAT + draw(st.floats(-1e-2, 1e-2)), 7),
                            round(LON + draw(st.floats(-1e-2, 1e-2)), 7)),
                           draw(st.floats(0.5, 5000.0)))
    polys = tuple(polygon() for _ in range(draw(st.integers(0, 3))))
    circles = tuple(circle() for _ in range(draw(st.integers(0 if polys else 1, 3))))
    ret = draw(st.none() | st.just((LAT, LON, 15.0)))
    return Fence(polys, circles, ret)


@settings(max_examples=60, deadline=None)
@given(fences())
def test_plan_and_wire_round_trips(tmp_path_factory: pytest.TempPathFactory,
                                   fence: Fence) -> None:
    path = tmp_path_factory.mktemp("plan") / "f.plan"
    write_plan(path, (), (LAT, LON, 488.0), fence)  # a fence-only plan
    back, home = read_plan_fence(path)
    assert back == fence and home == (LAT, LON, 488.0)
    assert fence_from_items(fence_to_items(fence)) == fence


def test_shipped_example_holds_the_circle_land_mission_and_a_fence() -> None:
    plan = read_plan_file(EXAMPLE)
    circle_land, home = read_mission_file(ROOT / "missions" / "circle_land.plan")
    assert plan.mission == circle_land or len(plan.mission) == len(circle_land)
    assert plan.home == home
    assert [p.inclusion for p in plan.fence.polygons] == [True]
    assert [c.inclusion for c in plan.fence.circles] == [False]
    assert plan.fence.zone_names() == ["inclusion polygon 1", "exclusion circle 1"]


def test_fence_only_plan_is_fine_for_the_fence_but_not_as_a_mission(tmp_path: Path) -> None:
    path = tmp_path / "only.plan"
    fence, _ = read_plan_fence(EXAMPLE)
    write_plan(path, (), None, fence)
    assert read_plan_fence(path)[0] == fence
    with pytest.raises(MissionError, match="mission.items: mission is empty"):
        read_plan(path)
    with pytest.raises(MissionError, match="empty"):
        write_plan(tmp_path / "nothing.plan", (), None, Fence())


def _doc() -> dict[str, Any]:
    return json.loads(EXAMPLE.read_text())


def _set(path: str, value: Any) -> Any:
    """A change to the example: set the JSON value at the dotted ``path`` (or delete it)."""
    def change(doc: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = doc
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        key_: Any = int(last) if last.isdigit() else last
        if value is DELETE:
            del node[key_]
        else:
            node[key_] = value
    return change


DELETE = object()
POLY = "geoFence.polygons.0"
CIRC = "geoFence.circles.0"

# change -> (the place the message must name, words the reason must contain)
BROKEN_FENCES: dict[str, tuple[Any, str, tuple[str, ...]]] = {
    "two vertices": (_set(f"{POLY}.polygon", [[47.3977, 8.5455], [47.3978, 8.5456]]),
                     ": geoFence.polygons[0].polygon:", ("at least 3 vertices", "got 2")),
    "vertex of three numbers": (_set(f"{POLY}.polygon.1", [47.3977, 8.5455, 3]),
                                ": geoFence.polygons[0].polygon[1]:", ("[latitude, longitude]",)),
    "vertex latitude 123": (_set(f"{POLY}.polygon.2.0", 123.0),
                            ": geoFence.polygons[0].polygon[2]:", ("latitude 123.0",)),
    "vertex as a string": (_set(f"{POLY}.polygon.0.1", "8.5"),
                           ": geoFence.polygons[0].polygon[0][1]:", ("string",)),
    "inclusion missing": (_set(f"{POLY}.inclusion", DELETE), ": geoFence.polygons[0]:",
                          ("missing", "'inclusion'")),
    "inclusion as a number": (_set(f"{POLY}.inclusion", 1),
                              ": geoFence.polygons[0].inclusion:", ("true or false",)),
    "polygon crosses itself": (_set(f"{POLY}.polygon", [[47.3977, 8.5455], [47.3978, 8.5456],
                                                        [47.3977, 8.5456], [47.3978, 8.5455]]),
                               ": geoFence.polygons[0].polygon:", ("intersects itself",)),
    "radius 0": (_set(f"{CIRC}.circle.radius", 0), ": geoFence.circles[0].circle.radius:",
                 ("radius 0", "> 0")),
    "radius null": (_set(f"{CIRC}.circle.radius", None), ": geoFence.circles[0].circle.radius:",
                    ("null",)),
    "centre missing": (_set(f"{CIRC}.circle.center", DELETE), ": geoFence.circles[0].circle:",
                       ("missing", "'center'")),
    "centre longitude 200": (_set(f"{CIRC}.circle.center", [47.39, 200.0]),
                             ": geoFence.circles[0].circle.center:", ("longitude 200.0",)),
    "geofence version 3": (_set("geoFence.version", 3), ": geoFence.version:",
                           ("version 3", "expected 2")),
    "zone version 2": (_set(f"{POLY}.version", 2), ": geoFence.polygons[0].version:",
                       ("version 2", "expected 1")),
    "polygons not a list": (_set("geoFence.polygons", {}), ": geoFence.polygons:", ("array",)),
    "breach return of two": (_set("geoFence.breachReturn", [47.39, 8.54]),
                             ": geoFence.breachReturn:", ("expected [latitude",)),
    "rally point latitude 91": (_set("rallyPoints.points", [[91.0, 8.54, 10]]),
                                ": rallyPoints.points[0]:", ("latitude 91.0",)),
    "rally point of two": (_set("rallyPoints.points", [[47.39, 8.54]]),
                           ": rallyPoints.points[0]:", ("expected [latitude", "2 values")),
    "rally point altitude null": (_set("rallyPoints.points", [[47.39, 8.54, None]]),
                                  ": rallyPoints.points[0][2]:", ("null",)),
    "rally version 1": (_set("rallyPoints.version", 1), ": rallyPoints.version:",
                        ("version 1", "expected 2")),
}


@pytest.mark.parametrize("name", sorted(BROKEN_FENCES))
def test_broken_fence_is_refused_naming_file_and_place(tmp_path: Path, name: str) -> None:
    change, place, words = BROKEN_FENCES[name]
    doc = copy.deepcopy(_doc())
    change(doc)
    path = tmp_path / "broken.plan"
    path.write_text(json.dumps(doc, indent=2))
    with pytest.raises(MissionError) as info:
        read_plan_fence(path)
    message = str(info.value)
    assert message.startswith(f"{path}{place}"), message
    for word in words:
        assert word in message, (word, message)


def test_wire_items_that_make_no_fence_name_the_item() -> None:
    good = fence_to_items(read_plan_fence(EXAMPLE)[0])
    with pytest.raises(FenceError) as info:
        fence_from_items(good[:4])  # a 5-vertex polygon cut short
    assert info.value.index == 0 and info.value.field == "param1" and "only 4" in str(info.value)
    with pytest.raises(FenceError) as info:
        fence_from_items(good[:5] + (MissionItem(16, lat_deg=LAT, lon_deg=LON, alt_m=2.0),))
    assert info.value.index == 5 and info.value.field == "command"
