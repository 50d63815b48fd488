"""Replans in flight (NAV_TRAJ 1, fc.core.cornering through fc.core.guidance and
fc.vehicle.navigation): a DO_CHANGE_SPEED in a corner blend or along a leg (cruising, speeding
up, braking) flows into the new speed without a stop and within MPC_ACC_HOR and MPC_JERK_AUTO,
closed loop on the plant model; PX4's emergency braking (FlightTaskAuto::_checkEmergencyBraking)
when a plan starts far beyond the speed limits, so a HOLD from a fast descent stops above the
ground."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from common.mavlink.modes import MISSION
from common.state_layout import X_DZ, X_Z
from fc.core.control import R_ACC, R_POS, R_VEL
from fc.core.cornering import brake, change_time, fits, join
from fc.core.guidance import (
    NAV_WAYPOINT,
    SEG_BLEND,
    SET_SPEED,
    T_DV_ENU,
    T_KIND,
    T_T0,
    T_T1,
    T_V0_ENU,
    GuidanceConfig,
    NavItem,
    plan_mission,
    reference_at,
)
from fc.core.shaping import EMERGENCY_ACC_MPS2, ShapingLimits, emergency_limits
from fc.vehicle.flight import Flight
from fc.vehicle.navigation import change_speed
from tests.unit.test_guidance_speed import DT, TILT_BOUND_DEG, flight_run

LIM = ShapingLimits()
NO_STOP_MPS = 0.5
"""The speed a replan in flight never drops below before the run's final stop: the slowest a
change here may fly is a 90 deg corner blend at 2 m/s, whose speed dips to 2 cos 45 deg."""
ACC_RAD_M = 5.0
"""NAV_ACC_RAD of the corner flights: a 90 deg corner at 2.7 m/s (PX4's formula at MPC_ACC_HOR
3, MPC_XY_TRAJ_P 0.5), so its blend lasts long enough to change speed inside it."""
CORNER = (100.0, 0.0, 25.0)
END = (100.0, 100.0, 25.0)


def _in_row(f: Flight, t: float, want: Callable[[np.ndarray, float], bool]) -> bool:
    """Whether the table row flown at ``t`` is one ``want`` accepts (row, share of it flown)."""
    i = min(int(np.searchsorted(f.table[:, T_T1], t, side="right")), len(f.table) - 1)
    row = f.table[i]
    return bool(want(row, (t - row[T_T0]) / (row[T_T1] - row[T_T0])))


def _turning(row: np.ndarray, share: float) -> bool:
    v0, dv = row[T_V0_ENU], row[T_DV_ENU]
    return int(row[T_KIND]) == SEG_BLEND and 0.4 < share < 0.6 and \
        float(np.linalg.norm(np.cross(v0, dv))) > 1e-3


WHEN: dict[str, Callable[[Flight, float], bool]] = {
    "corner": lambda f, t: _in_row(f, t, _turning),  # mid-blend, the waypoint not yet passed
    "cruising": lambda f, t: f.ref[R_VEL] >= 10.0 - 1e-9,
    "speeding up": lambda f, t: 5.0 < f.ref[R_VEL] < 6.0 and f.ref[R_ACC] > 1.0,
    "braking": lambda f, t: f.ref[R_VEL] < 6.0 and f.ref[R_ACC] < -1.0 and f.ref[R_VEL + 1] == 0,
}


def _fly_change(when: str, v_new: float) -> tuple[dict[str, np.ndarray], float]:
    """A 10 m/s run east then north through a 90 deg corner; DO_CHANGE_SPEED to ``v_new`` (as
    the MAVLink command calls it) once ``WHEN[when]`` holds. Returns the run and the time."""
    state = {"t": math.nan}

    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            f.fly_nav(MISSION, [NavItem(SET_SPEED, speed_mps=10.0),
                                NavItem(NAV_WAYPOINT, (0.0, 0.0, 25.0), seq=0),
                                NavItem(NAV_WAYPOINT, CORNER, seq=1),
                                NavItem(NAV_WAYPOINT, END, seq=2)])
        elif math.isnan(state["t"]) and t > 5.0 and WHEN[when](f, t):
            assert change_speed(f, f.registry, (1.0, v_new, -1.0, 0.0, 0.0, 0.0, 0.0)) is None
            state["t"] = t
    r = flight_run(script, 120.0, {"NAV_ACC_RAD": ACC_RAD_M})
    assert not math.isnan(state["t"]), f"never {when}"
    return r, state["t"]


@pytest.mark.parametrize("v_new", [2.0, 12.0], ids=["down", "up"])
@pytest.mark.parametrize("when", list(WHEN))
def test_a_speed_change_in_flight_flows_into_the_new_speed_without_a_stop(when: str,
                                                                        v_new: float) -> None:
    r, t_change = _fly_change(when, v_new)
    ref, k = r["ref"], int(round(t_change / DT))
    vel, acc = ref[:, R_VEL:R_VEL + 3], ref[:, R_ACC:R_ACC + 3]
    vh = np.hypot(vel[:, 0], vel[:, 1])
    # No stop: from the change to the last leg's braking (the run's end stops, 12 -> 0 at
    # MPC_ACC_HOR 3 takes 6 s), never below NO_STOP_MPS (before the fix: 2e-6 m/s).
    end = int(np.nonzero(vh > 0.01)[0][-1])
    assert vh[k:end - int(6.5 / DT)].min() > NO_STOP_MPS
    # The limits, and a continuous reference: no velocity step, no acceleration step.
    assert np.hypot(acc[k:, 0], acc[k:, 1]).max() <= LIM.acc_hor_mps2 + 1e-6
    jerk = np.linalg.norm(np.diff(acc, axis=0), axis=1) / DT
    assert jerk[k - 5:].max() <= LIM.jerk_mps3 * (1.0 + 1e-3) + 1e-6
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= LIM.acc_hor_mps2 * DT + 1e-6
    assert r["tilt"].max() <= TILT_BOUND_DEG
    # The new speed is flown: the last leg cruises at it halfway along.
    mid = int(np.argmin(np.abs(ref[:, R_POS + 1] - 50.0)))
    assert vh[mid] == pytest.approx(v_new, abs=1e-6)
    assert list(r["reached"]) == [0, 1, 2]  # the corner is still reported
    # The corner is still flown within NAV_ACC_RAD of its waypoint.
    assert np.linalg.norm(r["pos"] - np.array(CORNER), axis=1).min() <= ACC_RAD_M


def test_join_turns_onto_the_line_within_the_limits_from_any_acceleration() -> None:
    p0 = np.array([0.0, 0.0, 10.0])
    v0, a0 = np.array([3.0, 1.0, 0.0]), np.array([-1.5, 2.0, 0.5])
    piece = join(p0, v0, a0, np.array([30.0, 30.0, 10.0]), LIM)
    assert piece is not None and fits(piece.dv, piece.a0, piece.dur_s, LIM)
    end_v = piece.v0 + piece.dv
    to_target = np.array([30.0, 30.0, 10.0]) - piece.end_pos
    cos = float(end_v @ to_target) / (np.linalg.norm(end_v) * np.linalg.norm(to_target))
    assert cos == pytest.approx(1.0, abs=1e-12)  # it ends flying straight at the target
    # The table evaluates the same piece: the start state, then no acceleration at its end.
    cfg = GuidanceConfig(traj=1)
    plan = plan_mission([NavItem(NAV_WAYPOINT, (30.0, 30.0, 10.0))], p0, 0.0, 0.0, cfg,
                        start_vel_enu_mps=v0, start_acc_enu_mps2=a0)
    ref = np.zeros(12)
    reference_at(plan.table, 0.0, ref)
    np.testing.assert_allclose(ref[R_VEL:R_VEL + 3], v0, atol=1e-12)
    np.testing.assert_allclose(ref[R_ACC:R_ACC + 3], a0, atol=1e-12)
    reference_at(plan.table, piece.dur_s, ref)
    np.testing.assert_allclose(ref[R_POS:R_POS + 3], piece.end_pos, atol=1e-9)
    np.testing.assert_allclose(ref[R_ACC:R_ACC + 3], 0.0, atol=1e-9)


# --- PX4's emergency braking ------------------------------------------------------------

def test_emergency_braking_starts_beyond_1_3_times_the_speed_limits() -> None:
    # FlightTaskAuto::_checkEmergencyBraking: 1.3 x MPC_XY_VEL_MAX (12), MPC_Z_VEL_MAX_UP (3),
    # MPC_Z_VEL_MAX_DN (1.5); then 1 g and 9.80665 m/s^3 (_updateTrajConstraints).
    assert emergency_limits(np.array([15.5, 0.0, 0.0]), LIM) is None
    assert emergency_limits(np.array([0.0, 0.0, 3.8]), LIM) is None
    assert emergency_limits(np.array([0.0, 0.0, -1.9]), LIM) is None
    for v in ([15.7, 0.0, 0.0], [0.0, 0.0, 4.0], [0.0, 0.0, -2.0]):
        e = emergency_limits(np.array(v), LIM)
        assert e is not None and e.jerk_mps3 == EMERGENCY_ACC_MPS2
        assert e.acc_hor_mps2 == e.acc_up_mps2 == e.acc_dn_mps2 == EMERGENCY_ACC_MPS2


def test_a_plan_from_a_10_mps_climb_brakes_at_1_g() -> None:
    cfg = GuidanceConfig(traj=1)
    v0 = np.array([0.0, 0.0, 10.0])
    plan = plan_mission([], np.array([0.0, 0.0, 30.0]), 0.0, 0.0, cfg, start_vel_enu_mps=v0)
    g = EMERGENCY_ACC_MPS2
    stop_s = change_time(10.0, g, g)  # 2.47 s: jerk-bound; MPC_ACC_DOWN_MAX 3 would take 5 s
    assert plan.table[0, T_T1] == pytest.approx(stop_s, rel=1e-12)
    assert brake(v0, LIM).dur_s == pytest.approx(5.0)
    ref = np.zeros(12)
    rows = []
    for t in np.arange(0.0, stop_s + 0.5, DT):
        reference_at(plan.table, float(t), ref)
        rows.append(ref.copy())
    a = np.array(rows)[:, R_ACC:R_ACC + 3]
    assert -a[:, 2].min() <= g + 1e-9
    assert (np.linalg.norm(np.diff(a, axis=0), axis=1) / DT).max() <= g * (1.0 + 1e-3)
    assert np.array(rows)[-1, R_POS + 2] == pytest.approx(30.0 + 0.5 * 10.0 * stop_s)


def _fall_then(switch: Callable[[Flight], object], state: dict[str, float]
               ) -> Callable[[Flight, float], None]:
    """An offboard attitude climb (thrust 0.7) to 11 m, then thrust 0.1: a fall; ``switch`` at
    8 m/s down (12.5 m up, measured), beyond 1.3 x MPC_Z_VEL_MAX_DN; its time in ``state``."""
    state["phase"] = 0

    def script(f: Flight, t: float) -> None:
        if state["phase"] == 2:
            return
        if t == 0.0:
            f.set_attitude_target((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.7, t)
            assert f.offboard(t) is None
        if state["phase"] == 0 and f.x[X_Z] > 11.0:
            state["phase"] = 1
        f.set_attitude_target((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1 if state["phase"] else 0.7,
                              t)
        if state["phase"] == 1 and f.x[X_DZ] <= -8.0:
            switch(f)
            state["phase"], state["t"] = 2, t
    return script


@pytest.mark.parametrize("switch", [Flight.hold, Flight.land, Flight.rtl],
                         ids=["hold", "land", "rtl"])
def test_a_switch_from_a_fast_descent_stops_above_the_ground(switch) -> None:  # type: ignore[no-untyped-def]
    state: dict[str, float] = {}
    r = flight_run(_fall_then(switch, state), 60.0)
    k = int(round(state["t"] / DT))
    ref, pos = r["ref"][k:], r["pos"][k:]
    # At MPC_ACC_UP_MAX 4 and MPC_JERK_AUTO 4 the stop takes 13.9 m: the reference went to
    # -1.4 m and the vehicle into the ground. At 1 g it takes 8.8 m (measured: stopped at
    # 3.56 m).
    if switch is Flight.hold:
        assert ref[:, R_POS + 2].min() > 3.0 and pos[:, 2].min() > 3.0
    else:
        assert not r["armed"] and pos[-1, 2] < 0.05  # landed, not crashed
    assert ref[:, R_POS + 2].min() >= 0.0
    err = np.linalg.norm(pos - ref[:, R_POS:R_POS + 3], axis=1)
    assert err.max() < 0.05  # measured 1.6 cm
    assert r["tilt"].max() <= TILT_BOUND_DEG
