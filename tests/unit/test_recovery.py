"""Recovery from any attitude (the flight envelope's item 3): the FC's flight in HOLD, with
the paper's PSO gains and with the PID's (pid.parm), in the declared defaults (the envelope:
the quaternion attitude error, SMC_ATT_ERR 1, with its rate limits, the attitude surfaces'
braking curve and the collective along the body's thrust axis, on the rigid-body plant,
SIM_RIGID_BODY 1; the PID as PX4's attitude and rate cascade), released at rest at 50 m
tilted 80 deg or upside down, comes upright within a bound, loses less height than a bound,
then stays within MPC_TILTMAX_AIR and holds its height again. The bounds are what was
measured on this harness plus about 20 %:

| gains | released at | upright (< 10 deg) after | tilt after that | height lost |
|---|---|---|---|---|
| paper-pso | roll 80 deg | 0.29 s | 27.3 deg | 0.36 m |
| paper-pso | pitch 80 deg | 0.29 s | 32.3 deg | 0.36 m |
| paper-pso | roll 179 deg (inverted) | 0.55 s | 34.4 deg | 2.64 m |
| paper-pso | pitch 179 deg (inverted, through 90 deg of pitch) | 0.55 s | 39.5 deg | 2.66 m |
| pid | roll 80 deg | 0.28 s | 32.0 deg | 0.35 m |
| pid | pitch 80 deg | 0.28 s | 32.0 deg | 0.35 m |
| pid | roll 179 deg (inverted) | 0.51 s | 44.7 deg | 2.58 m |
| pid | pitch 179 deg (inverted, through 90 deg of pitch) | 0.51 s | 44.7 deg | 2.58 m |

The plant integrates the rigid body's attitude on (q, w), regular at 90 deg of pitch: the
recoveries through it fly at PX4's default pitch rate limit too, MC_PITCHRATE_MAX 220
(ours is 720), slower (measured, same harness):

| released at, MC_PITCHRATE_MAX 220 | upright after | tilt after that | height lost |
|---|---|---|---|
| pitch 120 deg (through 90 deg of pitch) | 0.60 s | 45.0 deg | 1.85 m |
| pitch 179 deg (inverted, through 90 deg of pitch) | 0.87 s | 45.0 deg | 5.71 m |

(When the plant integrated Euler angles and rates, both ended in CRASH_RATE at 90 deg: the
Euler rates are singular there.)

The paper's loop cannot: its plant model is void past 90 deg of tilt (a crash there), which is
shown too. The plant is stepped with the crash checks (sim_plant.crash.advance_checked)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.airframe import airframe_from_params
from common.frames import Home
from common.state_layout import N_RIGID, X_OMEGA0, X_PHI, X_THETA, X_Z
from fc.core.control import O_OMEGA
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from missions import Loop, read_parm
from missions.gains import gains_dir
from sim_plant.crash import CRASH_NONE, CRASH_TILT, advance_checked
from sim_plant.dynamics import new_work
from sim_plant.params import Disturbance, initial_state

ALT_M = 50.0
DT_S = 0.002  # the controller's period; the plant steps 1 ms twice per tick
LEVEL_DEG = 10.0


def release(roll_deg: float, pitch_deg: float, seconds: float,
            params: dict[str, float] | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Tilt (deg) and height (m) per tick of a vehicle released at rest at ALT_M with the
    given Euler roll and pitch, its rotors at hover speed, the FC holding the point; and the
    crash code that ended the run (CRASH_NONE if none)."""
    reg = ParamRegistry()
    for k, v in {**read_parm(gains_dir() / "paper-pso.parm"), **(params or {})}.items():
        assert reg.set(k, v)[0], k
    plant = airframe_from_params(reg.values())
    flight = Flight(reg, Home())
    x = initial_state((0.0, 0.0, ALT_M))
    x[X_PHI], x[X_THETA] = math.radians(roll_deg), math.radians(pitch_deg)
    x[X_OMEGA0:X_OMEGA0 + 4] = plant.hover_omega_radps
    flight.set_state(x[:N_RIGID].copy(), 0.0)
    assert flight.arm(True) is None  # arming holds where the vehicle is: the point to regain
    p, dist, work, x_prev = plant.as_array(), Disturbance().as_array(), new_work(), x.copy()
    tilts, heights = [], []
    for k in range(int(round(seconds / DT_S))):
        t = k * DT_S
        flight.set_state(x[:N_RIGID].copy(), t)
        flight.tick()
        code = advance_checked(x, x_prev, flight.out[O_OMEGA:O_OMEGA + 4].copy(), t, 2, 1e-3, p,
                               dist, work)
        if code != CRASH_NONE:
            return np.array(tilts), np.array(heights), int(code)
        up_z = math.cos(x[X_PHI]) * math.cos(x[X_THETA])
        tilts.append(math.degrees(math.acos(max(-1.0, min(1.0, up_z)))))
        heights.append(x[X_Z])
    return np.array(tilts), np.array(heights), CRASH_NONE


def level_after_s(tilts: np.ndarray) -> float:
    """When the tilt first came below LEVEL_DEG (s from the release; inf: never)."""
    below = np.flatnonzero(tilts < LEVEL_DEG)
    return math.inf if below.size == 0 else (below[0] + 1) * DT_S


@pytest.mark.parametrize(("gains", "roll_deg", "pitch_deg", "upright_s", "loss_m"), [
    ("paper-pso", 80.0, 0.0, 0.34, 0.44), ("paper-pso", 0.0, 80.0, 0.35, 0.44),
    ("paper-pso", 179.0, 0.0, 0.66, 3.2), ("paper-pso", 0.0, 179.0, 0.66, 3.2),
    ("pid", 80.0, 0.0, 0.33, 0.42), ("pid", 0.0, 80.0, 0.33, 0.42),
    ("pid", 179.0, 0.0, 0.62, 3.1), ("pid", 0.0, 179.0, 0.62, 3.1)],
    ids=["roll-80", "pitch-80", "inverted-roll", "inverted-pitch", "pid-roll-80",
         "pid-pitch-80", "pid-inverted-roll", "pid-inverted-pitch"])
def test_the_envelope_levels_from_any_attitude_within_its_bounds(
        gains: str, roll_deg: float, pitch_deg: float, upright_s: float, loss_m: float) -> None:
    params = None if gains == "paper-pso" else read_parm(gains_dir() / f"{gains}.parm")
    tilts, heights, code = release(roll_deg, pitch_deg, 6.0, params)
    assert code == CRASH_NONE
    t_up = level_after_s(tilts)
    assert t_up <= upright_s
    assert tilts[int(round(t_up / DT_S)):].max() <= 45.0  # then within MPC_TILTMAX_AIR
    assert ALT_M - heights.min() <= loss_m
    assert abs(heights[-1] - ALT_M) < 0.05 and tilts[-1] < 1.0  # the point held again


@pytest.mark.parametrize(("pitch_deg", "upright_s", "loss_m"), [(120.0, 0.71, 2.2),
                                                               (179.0, 1.03, 6.8)],
                         ids=["pitch-120", "inverted-pitch"])
def test_the_envelope_levels_through_90_deg_of_pitch_at_px4s_rate_limit(
        pitch_deg: float, upright_s: float, loss_m: float) -> None:
    tilts, heights, code = release(0.0, pitch_deg, 6.0, {"MC_PITCHRATE_MAX": 220.0})
    assert code == CRASH_NONE
    t_up = level_after_s(tilts)
    assert t_up <= upright_s
    assert tilts[int(round(t_up / DT_S)):].max() <= 45.0  # then within MPC_TILTMAX_AIR
    assert ALT_M - heights.min() <= loss_m
    assert abs(heights[-1] - ALT_M) < 0.05 and tilts[-1] < 1.0  # the point held again


def test_the_paper_loop_is_void_upside_down() -> None:
    """The paper's model (SIM_RIGID_BODY 0) ends the flight at once past 90 deg, and the
    Euler-angle attitude error flies the rigid body out of a pitch past 90 deg into the
    gyro's range: what the quaternion error and the rigid body are for."""
    _, _, code = release(179.0, 0.0, 1.0, Loop.PAPER.overlay())
    assert code == CRASH_TILT
    _, _, code = release(0.0, 179.0, 3.0, {"SMC_ATT_ERR": 0})
    assert code != CRASH_NONE
