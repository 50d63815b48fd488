"""Starting a mission at an item (issue 5): MAV_CMD_MISSION_START's first_item, and the
current item a MISSION_SET_CURRENT chooses, on the real plant and FC processes."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from common import mavlink as ml
from common.frames import Home
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from missions import mission_path, read_gains, read_mission_file
from tests.sitl_helpers import PSO, Vehicle

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]

MISSION, _HOME = read_mission_file(mission_path("circle_land"))
# circle_land: 0 take-off, 1 yaw, 2 speed, 3 circle (loiter turns), 4 land.
LOITER, LAND = 3, 4


def _flight() -> Flight:
    f = Flight(ParamRegistry(None), Home())
    f.set_state(f.x[:12].copy(), 0.0)
    assert f.arm(plant_alive=True) is None
    return f


def test_start_at_an_item_skips_the_ones_before_but_keeps_their_settings() -> None:
    f = _flight()
    assert f.start_mission(MISSION, LOITER) is None
    seqs = [seq for seq, _ in f.plan_items_left]
    # On the ground and not starting at a take-off: a take-off first (not a mission item,
    # seq -1), the yaw and speed settings of items 1 and 2 carried over (seq -1), then the
    # circle and the landing.
    assert [s for s in seqs if s >= 0] == [LOITER, LAND]
    assert f.start_mission(MISSION, 0) is None
    assert [s for s, _ in f.plan_items_left if s >= 0] == list(range(len(MISSION)))
    assert "no item 9" in (f.start_mission(MISSION, 9) or "")


def test_start_at_a_later_item_on_the_ground_takes_off_first() -> None:
    import numpy as np

    from fc.core.control import N_REF
    from fc.core.guidance import reference_at
    f = _flight()
    assert f.start_mission(MISSION, LAND) is None
    # A take-off (seq -1) in front of the carried-over settings and the landing; when it is
    # done the reference is at MIS_TAKEOFF_ALT.
    seqs = [seq for seq, _ in f.plan_items_left]
    assert seqs[0] == -1 and seqs[-1] == LAND and LOITER not in seqs
    ref = np.zeros(N_REF)
    reference_at(f.table, f.plan_items_left[0][1], ref)
    assert ref[2] == pytest.approx(f.registry.get("MIS_TAKEOFF_ALT"), abs=1e-6)
    # Started at the take-off itself, nothing is added.
    g = _flight()
    assert g.start_mission(MISSION, 0) is None
    assert [seq for seq, _ in g.plan_items_left][0] == 0


def _reached_until_disarmed(client, timeout_s: float) -> list[int]:
    reached: list[int] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = client.wait_for(lambda m: m.get_type() in ("MISSION_ITEM_REACHED", "HEARTBEAT"),
                            deadline - time.monotonic(), "mission progress")
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(int(m.seq))
        elif not m.base_mode & 128 and reached:
            return reached
    raise AssertionError(f"not disarmed within {timeout_s} s; reached {reached}")


def _armed_with_the_mission(veh: Vehicle):
    """The paper's PSO gains, circle_land uploaded, armed: the client."""
    c = veh.client
    for name, value in read_gains(PSO).to_params().items():
        c.param_set(name, value)
    c.mission_upload(MISSION)
    c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
    return c


def test_mission_start_first_item_flies_from_there(tmp_path: Path) -> None:
    with Vehicle(tmp_path) as veh:
        c = _armed_with_the_mission(veh)
        # An item that is not one is refused.
        assert c.command_long(ml.MAV_CMD_MISSION_START, (2.5, 0.0),
                              require_accepted=False) == ml.MAV_RESULT_DENIED
        c.command_long(ml.MAV_CMD_MISSION_START, (float(LOITER), 0.0), require_accepted=True)
        veh.resume()
        reached = _reached_until_disarmed(c, 120.0)
        assert reached == [LOITER, LAND]
        # After the last item the current item is the first again (PX4).
        cur = c.wait_for(lambda m: m.get_type() == "MISSION_CURRENT", 5.0, "MISSION_CURRENT")
        assert cur.seq == 0


def test_set_current_in_flight_jumps_to_that_item(tmp_path: Path) -> None:
    with Vehicle(tmp_path) as veh:
        c = _armed_with_the_mission(veh)
        c.command_long(ml.MAV_CMD_MISSION_START, (0.0, 0.0), require_accepted=True)
        veh.resume()
        c.wait_for(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 0, 60.0,
                   "take-off reached")
        veh.client.link.send(ml.mission_set_current(1, 1, LAND))
        cur = c.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == LAND, 10.0,
                         "MISSION_CURRENT at the landing")
        assert cur.seq == LAND
        reached = _reached_until_disarmed(c, 120.0)
        assert LOITER not in reached and reached[-1] == LAND
