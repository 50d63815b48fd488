"""A goto or an offboard position target taken from any state (fc.core.shaping through the
FC's Flight, closed loop on the plant model with paper-pso): from a 12-15 m/s dash, a 10 m/s
climb or an 8 m/s fall the shaped reference continues the velocity in force (no step), brakes
within the MPC_* limits or, beyond 1.3 times them, at PX4's emergency braking (1 g, jerk
1 g/s: FlightTaskAuto::_checkEmergencyBraking), and the vehicle stays upright and in the
air."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from common.mavlink.modes import MISSION, OFFBOARD
from common.state_layout import X_DZ, X_Z
from fc.core.control import R_ACC, R_POS, R_VEL
from fc.core.guidance import NAV_WAYPOINT, SET_SPEED, NavItem
from fc.core.shaping import EMERGENCY_ACC_MPS2, ShapingLimits
from fc.vehicle.flight import Flight
from tests.unit.test_guidance_speed import DT, TILT_BOUND_DEG, flight_run

LIM = ShapingLimits()
G = EMERGENCY_ACC_MPS2
Switch = Callable[[Flight, float], None]


def goto_here(f: Flight, t: float) -> None:
    """A reposition to where the vehicle is (PX4's DO_REPOSITION to the current position)."""
    assert f.shaped_target(f.pos.copy(), math.nan) is None


def offboard_here(f: Flight, t: float) -> None:
    """OFFBOARD with a position setpoint where the vehicle is (OFB_SHAPE 1, the default)."""
    f.set_offboard_target(f.pos.copy(), math.nan, t)
    if f.mode != OFFBOARD:
        assert f.offboard(t) is None


SWITCHES = {"goto": goto_here, "offboard": offboard_here}


def _dash(speed: float, limit_after: float, switch: Switch, state: dict[str, float]
          ) -> Callable[[Flight, float], None]:
    """A dash east at ``speed`` (MPC_XY_VEL_MAX at least that), then, once the reference
    flies it, MPC_XY_VEL_MAX set to ``limit_after`` and ``switch``; its time in ``state``."""
    def script(f: Flight, t: float) -> None:
        if t == 0.0:
            _set(f, "MPC_XY_VEL_MAX", max(speed, LIM.xy_vel_max_mps))
            f.fly_nav(MISSION, [NavItem(SET_SPEED, speed_mps=speed),
                                NavItem(NAV_WAYPOINT, (0.0, 0.0, 25.0)),
                                NavItem(NAV_WAYPOINT, (600.0, 0.0, 25.0))])
        elif "t" not in state and f.ref[R_VEL] >= speed - 1e-9:
            _set(f, "MPC_XY_VEL_MAX", limit_after)
            switch(f, t)
            state["t"] = t
    return script


def _set(f: Flight, name: str, value: float) -> None:
    assert f.registry.set(name, value)[0]
    f.reload_params()


def _vertical(thrust: float, until: Callable[[Flight], bool], switch: Switch,
              state: dict[str, float]) -> Callable[[Flight, float], None]:
    """Offboard attitude, level: thrust 0.7 to 11 m, then ``thrust`` until ``until`` holds,
    then ``switch`` (its time in ``state``)."""
    state["phase"] = 0

    def script(f: Flight, t: float) -> None:
        if "t" in state:
            return
        if state["phase"] == 0 and f.x[X_Z] > 11.0:
            state["phase"] = 1
        f.set_attitude_target((0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                              thrust if state["phase"] else 0.7, t)
        if t == 0.0:
            assert f.offboard(t) is None
        if state["phase"] == 1 and until(f):
            switch(f, t)
            state["t"] = t
    return script


def _measure(r: dict[str, np.ndarray], t_switch: float) -> dict[str, float]:
    """From the tick before the switch on: the largest velocity change of the reference in
    one tick, its acceleration (horizontal, vertical) and jerk, the vehicle's lowest point,
    its largest tilt and tracking error."""
    k = int(round(t_switch / DT))
    ref, pos = r["ref"][k - 1:], r["pos"][k - 1:]
    v, a = ref[:, R_VEL:R_VEL + 3], ref[:, R_ACC:R_ACC + 3]
    return {"dv_tick": float(np.linalg.norm(np.diff(v, axis=0), axis=1).max()),
            "acc_h": float(np.hypot(a[1:, 0], a[1:, 1]).max()),
            "acc_z": float(np.abs(a[1:, 2]).max()),
            "jerk": float((np.linalg.norm(np.diff(a[1:], axis=0), axis=1) / DT).max()),
            "z_min": float(pos[:, 2].min()), "tilt": float(r["tilt"][k - 1:].max()),
            "err": float(np.linalg.norm(pos - ref[:, R_POS:R_POS + 3], axis=1).max()),
            "speed_end": float(np.linalg.norm(v[-1]))}


def _check(m: dict[str, float], acc_h: float, acc_z: float, jerk: float) -> None:
    tol = 1.0 + 1e-9
    assert m["dv_tick"] <= math.hypot(acc_h, acc_z) * DT * tol  # no velocity step
    assert m["acc_h"] <= acc_h * tol and m["acc_z"] <= acc_z * tol
    assert m["jerk"] <= jerk * tol
    assert m["tilt"] <= TILT_BOUND_DEG
    assert m["speed_end"] < 0.05  # stopped, holding the target


@pytest.mark.parametrize("switch", SWITCHES)
@pytest.mark.parametrize(("speed", "limit_after", "emergency"), [
    (12.0, 12.0, False),  # at the limit
    (15.0, 12.0, False),  # beyond it, within 1.3 x: braked to it at MPC_ACC_HOR
    (15.0, 10.0, True),   # beyond 1.3 x: emergency braking
], ids=["12-at-12", "15-at-12", "15-at-10"])
def test_a_target_from_a_dash_brakes_without_a_velocity_step(
        switch: str, speed: float, limit_after: float, emergency: bool) -> None:
    state: dict[str, float] = {}
    r = flight_run(_dash(speed, limit_after, SWITCHES[switch], state), 40.0)
    m = _measure(r, state["t"])
    print(switch, speed, limit_after, m)
    acc = G if emergency else LIM.acc_hor_mps2
    _check(m, acc, G if emergency else LIM.acc_up_mps2, G if emergency else LIM.jerk_mps3)
    assert m["z_min"] > 24.0 and m["err"] < 0.2


@pytest.mark.parametrize("switch", SWITCHES)
@pytest.mark.parametrize(("thrust", "vz"), [(1.0, 10.0), (0.1, -8.0)], ids=["climb", "fall"])
def test_a_target_from_a_fast_climb_or_fall_brakes_at_1_g_above_the_ground(
        switch: str, thrust: float, vz: float) -> None:
    state: dict[str, float] = {}
    until = (lambda f: f.x[X_DZ] >= vz) if vz > 0 else (lambda f: f.x[X_DZ] <= vz)
    r = flight_run(_vertical(thrust, until, SWITCHES[switch], state), 30.0)
    m = _measure(r, state["t"])
    k = int(round(state["t"] / DT))
    print(switch, vz, r["pos"][k, 2], m)
    _check(m, G, G, G)
    assert m["z_min"] > 1.0 and bool(r["armed"])  # no ground strike
