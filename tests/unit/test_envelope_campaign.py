"""The envelope campaign (the flight envelope's item 5): seeded random missions (speeds 1-12
m/s, corners 0-180 deg, altitude changes, yaw steps) flown by every controller with its
shipped gains in the declared defaults (the envelope), every flight on the px4-gazebo
sensor models and the FC's EKF, in two harnesses:

- through the offline rollout (the same kernels as SITL:
  groundstation/tuning/rollout_sensors.py), the mission planned as the FC plans it
  (NAV_TRAJ 1), up to where the FC would disarm: tilt never past MPC_TILTMAX_AIR + 5 deg,
  landed within 1 m of its landing point;
- on the FC's `Flight` and the rigid-body plant in process (OnSensors of
  groundstation.tuning.onplant: the sensors sampled, rounded as the wire carries them and
  fused by the EKF, the Flight flying the estimate), with a mode switch in the middle of
  each mission (HOLD, then RTL or LAND, at a random time), and offboard position, velocity
  and attitude steps in a random order followed by RTL or LAND: the same tilt bound (on
  the true state), no crash, nothing disarmed in the air, and the flight ends landed and
  disarmed, within 1 m of home after an RTL.

`make test` flies one seed per controller in each harness; `pytest -m envelope` flies
ENVELOPE_SEEDS more of each. The CS sets are left out: on the EKF's estimate paper-cs tips
over at take-off and tuned-cs leaves its reference (docs/controllers.md, "What the gains can
fly in the envelope")."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from common.mavlink.modes import MISSION, OFFBOARD
from common.state_layout import N_RIGID, X_DZ, X_OMEGA0, X_PHI, X_THETA, X_X, X_Y, X_Z
from fc.core.config import configs_from_params, estimator_config_from_params
from fc.core.control import R_POS
from fc.core.guidance import (
    NAV_LAND,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SET_SPEED,
    SET_YAW,
    NavItem,
    plan_mission,
)
from fc.core.tick import LANDED_VZ_MPS, LANDED_Z_M
from fc.vehicle.flight import Flight, Source
from groundstation.tuning.onplant import OnSensors
from groundstation.tuning.rollout import TR_REF, TR_X
from groundstation.tuning.scenarios import Scenario
from groundstation.tuning.sim import Sensing, simulate
from missions import read_parm
from missions.gains import gains_dir
from sim_plant.params import Disturbance, initial_state

SHIPPED = {"smc": "paper-pso", "smc-adapt": "smc-adapt", "pid": "pid", "sta": "sta",
           "ismc": "ismc"}
TILT_BOUND_DEG = 45.0 + 5.0  # MPC_TILTMAX_AIR and a margin
LANDED_WITHIN_M = 1.0
ENVELOPE_SEEDS = range(1, 6)
TRANSITION_S = 0.0  # after an offboard attitude setpoint: no bound of its own
TRANSITION_TILT_BOUND_DEG = TILT_BOUND_DEG
OFFBOARD_CONTROLLERS = sorted(SHIPPED)
DT_S = 0.002


def random_mission(rng: np.random.Generator) -> tuple[list[NavItem], tuple[float, float]]:
    """Take-off, 2-4 waypoints (legs 10-60 m, any corner, 5-30 m up, a speed of 1-12 m/s
    each, a yaw step now and then), then RTL or a landing at the last waypoint; and the
    landing point (ENU east, north, m)."""
    items = [NavItem(NAV_TAKEOFF, (math.nan, math.nan, float(rng.uniform(5.0, 15.0))))]
    pos, heading = np.zeros(2), float(rng.uniform(-math.pi, math.pi))
    for _ in range(int(rng.integers(2, 5))):
        heading += float(rng.uniform(-math.pi, math.pi))  # a corner of 0-180 deg either way
        pos = pos + float(rng.uniform(10.0, 60.0)) * np.array([math.cos(heading),
                                                                math.sin(heading)])
        items.append(NavItem(SET_SPEED, speed_mps=float(rng.uniform(1.0, 12.0))))
        if rng.random() < 0.3:
            items.append(NavItem(SET_YAW, yaw_rad=float(rng.uniform(-math.pi, math.pi))))
        items.append(NavItem(NAV_WAYPOINT, (float(pos[0]), float(pos[1]),
                                            float(rng.uniform(5.0, 30.0)))))
    if rng.random() < 0.5:
        return items + [NavItem(NAV_RTL)], (0.0, 0.0)
    return items + [NavItem(NAV_LAND)], (float(pos[0]), float(pos[1]))


def _params(controller: str) -> dict[str, float]:
    return read_parm(gains_dir() / f"{SHIPPED[controller]}.parm")


def _tilt_deg(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0)))


def tr_ref_z(trace: np.ndarray) -> np.ndarray:
    return trace[:, TR_REF + R_POS + 2]


def _disarmed_at(est: np.ndarray, ref_z: np.ndarray, values: dict[str, float]) -> int:
    """The tick the FC would disarm at, as Flight._detect_landing decides on the estimate:
    on the ground (below LANDED_Z_M, |vz| < LANDED_VZ_MPS) with the reference at the ground,
    COM_DISARM_LAND s on end. The rollout has no land detector: past that it would fly on a
    vehicle standing on its legs, whose estimate drifts (the integrating laws then lift it)."""
    down = (est[:, X_Z] < LANDED_Z_M) & (np.abs(est[:, X_DZ]) < LANDED_VZ_MPS) & \
        (ref_z <= 0.01)
    start = int(np.argmax(ref_z > 1.0))  # after the take-off
    landed = np.flatnonzero(down[start:])
    assert landed.size, "never landed"
    return start + int(landed[0]) + int(round(values["COM_DISARM_LAND"] / DT_S))


def fly_on_sensors(controller: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    items, landing = random_mission(rng)
    params = _params(controller)
    vc = configs_from_params(params)
    plan = plan_mission(items, (0.0, 0.0, 0.0), 0.0, 0.0, vc.guidance)
    duration = math.ceil(plan.end_s + 1.0)
    scn = Scenario("campaign", plan.table, initial_state(), float(duration), (0.0,) * 6,
                   Disturbance("off"), plan)
    # The plan timed from the scenario's start: MISSION_START once the EKF has aligned.
    sensing = Sensing("px4-gazebo", "ekf", seed, ekf=estimator_config_from_params(params))
    res = simulate(scn, vc.gains, vc.ctrl, vc.plant, sensing=sensing)
    tr = res.trace[:_disarmed_at(res.estimate, tr_ref_z(res.trace), vc.values)]
    assert not np.isnan(tr).any()  # flown to the disarm
    assert _tilt_deg(tr[:, TR_X + X_PHI], tr[:, TR_X + X_THETA]).max() <= TILT_BOUND_DEG
    end = tr[-1, TR_X:TR_X + N_RIGID]
    assert math.hypot(end[X_X] - landing[0], end[X_Y] - landing[1]) <= LANDED_WITHIN_M
    assert end[X_Z] < 0.1


def on_sensors(controller: str, seed: int) -> OnSensors:
    """The FC's Flight with ``controller``'s shipped gains on the plant, flying its EKF on
    the px4-gazebo sensors (groundstation.tuning.onplant; a crash raises there)."""
    return OnSensors(_params(controller), seed)


def fly_with_a_switch(vehicle: OnSensors, seed: int) -> None:
    """The mission in the FC's Flight; at a random time after take-off HOLD for 3 s, then
    RTL or LAND; flown to the disarm (at most 400 s)."""
    rng = np.random.default_rng(1000 + seed)
    items, _ = random_mission(rng)
    flight, x = vehicle.flight, vehicle.x
    assert flight.arm(True) is None
    plan = plan_mission(items, (0.0, 0.0, 0.0), 0.0, 0.0, flight.guidance)
    t_hold = vehicle.t_s + float(rng.uniform(0.3, 0.9)) * plan.end_s
    then = flight.rtl if rng.random() < 0.5 else flight.land
    flight.fly_nav(MISSION, items)  # the items as start_mission hands them to the planner
    tilts: list[float] = []
    t, switched = vehicle.t_s, 0
    while flight.armed and t < vehicle.t_s + 400.0:
        if switched == 0 and t >= t_hold:
            assert flight.hold() is None
            switched = 1
        elif switched == 1 and t >= t_hold + 3.0:
            assert then() is None
            switched = 2
        vehicle.step(t)
        tilts.append(float(_tilt_deg(np.array(x[X_PHI]), np.array(x[X_THETA]))))
        t += DT_S
    assert switched == 2 and not flight.armed  # landed and disarmed, never in the air
    assert x[X_Z] < 0.1 and max(tilts) <= TILT_BOUND_DEG
    assert np.all(x[X_OMEGA0:X_OMEGA0 + 4] == 0.0)
    if then == flight.rtl:
        assert math.hypot(x[X_X], x[X_Y]) <= LANDED_WITHIN_M


Setpoint = Callable[[Flight, float], None]


def random_offboard(rng: np.random.Generator) -> list[tuple[float, Setpoint]]:
    """Three offboard setpoints in a random order: a position step up to 30 m away, a
    velocity (up to 8 m/s across, 2 up or down), each held 3-6 s (sim), and an attitude
    (roll and pitch up to 30 deg, the thrust that holds the height within -5..+10 %) held
    2-4 s."""
    pos = (float(rng.uniform(-30, 30)), float(rng.uniform(-30, 30)), float(rng.uniform(20, 45)))
    vel = (float(rng.uniform(-8, 8)), float(rng.uniform(-8, 8)), float(rng.uniform(-2, 2)))
    att = (float(rng.uniform(-0.52, 0.52)), float(rng.uniform(-0.52, 0.52)), 0.0)
    thrust = 0.5 / (math.cos(att[0]) * math.cos(att[1])) * float(rng.uniform(0.95, 1.1))
    steps: list[Setpoint] = [
        lambda f, t: f.set_offboard_target(np.array(pos), math.nan, t),
        lambda f, t: f.set_offboard_target(None, math.nan, t, np.array(vel)),
        lambda f, t: f.set_attitude_target(att, (0.0, 0.0, 0.0), thrust, t)]
    held = (float(rng.uniform(3.0, 6.0)), float(rng.uniform(3.0, 6.0)),
            float(rng.uniform(2.0, 4.0)))
    return [(held[int(i)], steps[int(i)]) for i in rng.permutation(len(steps))]


def fly_offboard_then_switch(vehicle: OnSensors, seed: int) -> None:
    """Take off to 30 m, fly the offboard setpoints, then RTL or LAND; to the disarm. The
    tilt bound holds in the position modes (an attitude setpoint's tilt is the user's),
    from the tick an attitude setpoint is left (braking from the 13 m/s seed 0's leaves:
    41-45 deg measured, every controller)."""
    rng = np.random.default_rng(2000 + seed)
    script = random_offboard(rng)
    flight, x = vehicle.flight, vehicle.x
    assert flight.arm(True) is None and flight.takeoff(30.0) is None
    then = flight.rtl if rng.random() < 0.5 else flight.land
    # take-off, then each step
    bounds = vehicle.t_s + np.cumsum([50.0] + [held for held, _ in script])
    t, tilts, after_attitude = vehicle.t_s, [], []
    attitude_until = -math.inf
    while flight.armed and t < vehicle.t_s + 400.0:
        k = int(np.searchsorted(bounds, t, side="right"))
        if 1 <= k <= len(script):
            script[k - 1][1](flight, t)
            if flight.mode != OFFBOARD:
                assert flight.offboard(t) is None
        elif k > len(script) and flight.mode == OFFBOARD:
            assert then() is None
        vehicle.step(t)
        tilt = float(_tilt_deg(np.array(x[X_PHI]), np.array(x[X_THETA])))
        if flight.source is Source.ATTITUDE:
            attitude_until = t
        else:
            (after_attitude if t - attitude_until < TRANSITION_S else tilts).append(tilt)
        t += DT_S
    assert not flight.armed and x[X_Z] < 0.1 and max(tilts) <= TILT_BOUND_DEG
    assert max(after_attitude, default=0.0) <= TRANSITION_TILT_BOUND_DEG
    if then == flight.rtl:
        assert math.hypot(x[X_X], x[X_Y]) <= LANDED_WITHIN_M


@pytest.mark.parametrize("controller", OFFBOARD_CONTROLLERS)
def test_offboard_steps_then_a_mode_switch_stay_in_the_envelope(controller: str) -> None:
    fly_offboard_then_switch(on_sensors(controller, 0), 0)


@pytest.mark.parametrize("controller", sorted(SHIPPED))
def test_a_random_mission_on_sensors_and_the_ekf_stays_in_the_envelope(controller: str) -> None:
    fly_on_sensors(controller, 0)


@pytest.mark.parametrize("controller", sorted(SHIPPED))
def test_a_random_mission_with_a_mode_switch_stays_in_the_envelope(controller: str) -> None:
    fly_with_a_switch(on_sensors(controller, 0), 0)


@pytest.mark.envelope
@pytest.mark.parametrize("seed", ENVELOPE_SEEDS)
@pytest.mark.parametrize("controller", sorted(SHIPPED))
def test_the_campaign_on_sensors(controller: str, seed: int) -> None:
    fly_on_sensors(controller, seed)


@pytest.mark.envelope
@pytest.mark.parametrize("seed", ENVELOPE_SEEDS)
@pytest.mark.parametrize("controller", OFFBOARD_CONTROLLERS)
def test_the_campaign_offboard(controller: str, seed: int) -> None:
    fly_offboard_then_switch(on_sensors(controller, seed), seed)


@pytest.mark.envelope
@pytest.mark.parametrize("seed", ENVELOPE_SEEDS)
@pytest.mark.parametrize("controller", sorted(SHIPPED))
def test_the_campaign_with_mode_switches(controller: str, seed: int) -> None:
    fly_with_a_switch(on_sensors(controller, seed), seed)
