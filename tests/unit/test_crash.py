"""The plant's crash detection (sim_plant.crash) and what the plant does after a crash
(sim_plant.plant.Plant: hold, report, reset), without sockets (issue 16). The FC's side is
tests/protocol/test_flip_detector.py, the processes tests/process/test_crash.py."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home
from common.hil import (
    PLANT_COMPID,
    StateAssembler,
    actuator_message,
    crash_reason,
    crash_report,
)
from sim_plant.crash import (
    CRASH_IMPACT,
    CRASH_IMPACT_MPS,
    CRASH_NONE,
    CRASH_NONFINITE,
    CRASH_RATE,
    CRASH_SPEED,
    CRASH_TILT,
    CRASH_TIPPED,
    advance_checked,
    crash_code,
    crashed_state,
)
from sim_plant.crash import (
    crash_reason as describe,
)
from sim_plant.dynamics import new_work
from sim_plant.params import Disturbance, initial_state
from sim_plant.plant import Plant

P = QuadParams()
PA = P.as_array()
NO_DIST = Disturbance("off").as_array()
HOVER = np.full(4, P.hover_omega_radps)


def _step(x: np.ndarray, omega: np.ndarray = HOVER) -> tuple[int, np.ndarray]:
    """One 2 ms state step (two 1 ms physics steps); the code and the state before."""
    x_prev = np.zeros_like(x)
    return int(advance_checked(x, x_prev, omega, 0.0, 2, 1e-3, PA, NO_DIST, new_work())), x_prev


def _fall_from(h_m: float) -> tuple[int, np.ndarray, np.ndarray]:
    """Rotors off from rest at ``h_m``: step until a crash or 5 s; (code, x_prev, x)."""
    x, x_prev, w = initial_state((1.0, 2.0, h_m)), np.zeros(16), new_work()
    for k in range(2500):
        code = int(advance_checked(x, x_prev, np.zeros(4), k * 2e-3, 2, 1e-3, PA, NO_DIST, w))
        if code != CRASH_NONE:
            return code, x_prev, x
    return CRASH_NONE, x_prev, x


def test_a_fall_from_one_metre_is_an_impact_and_says_how_fast() -> None:
    code, x_prev, x = _fall_from(1.0)
    assert code == CRASH_IMPACT
    v = math.sqrt(2 * P.g_mps2 * 1.0)  # drag is negligible over a metre
    assert -x_prev[11] == pytest.approx(v, rel=0.01)
    assert describe(code, x_prev, x) == f"hit the ground at {v:.1f} m/s (> 3)"


def test_a_drop_just_below_the_impact_speed_lands_and_rests() -> None:
    h = 0.95 * CRASH_IMPACT_MPS ** 2 / (2 * P.g_mps2)
    code, _, x = _fall_from(h)
    assert code == CRASH_NONE
    assert x[5] == 0.0 and np.all(x[6:12] == 0.0)  # on its legs, at rest


@pytest.mark.parametrize("phi_deg, theta_deg, crashed", [
    (89.0, 0.0, False), (91.0, 0.0, True), (0.0, -91.0, True), (60.0, 60.0, False),
    (120.0, 120.0, False),  # cos(phi) cos(theta) > 0: upright again (ZYX angles unwrapped)
    (179.0, 10.0, True)])
def test_tilt_past_90_degrees_is_a_crash(phi_deg: float, theta_deg: float,
                                         crashed: bool) -> None:
    x = initial_state((0.0, 0.0, 5.0))
    x[0], x[1] = math.radians(phi_deg), math.radians(theta_deg)
    assert crash_code(x.copy(), x) == (CRASH_TILT if crashed else CRASH_NONE)


def test_the_rigid_body_flies_upside_down_and_crashes_tipped_on_the_ground() -> None:
    """SIM_RIGID_BODY 1: tilt is no crash in the air; reaching the ground leaning past 60
    deg is (CRASH_TIPPED), at 50 deg it is not."""
    x = initial_state((0.0, 0.0, 5.0))
    x[0] = math.radians(179.0)
    assert crash_code(x.copy(), x, True) == CRASH_NONE
    before = x.copy()
    x[5] = 0.0
    assert crash_code(before, x, True) == CRASH_TIPPED
    assert describe(CRASH_TIPPED, before, x) == "tipped over on the ground at 179 deg"
    before[0] = math.radians(50.0)
    assert crash_code(before, x, True) == CRASH_NONE


def test_tilt_reason_names_the_angle() -> None:
    x = initial_state((0.0, 0.0, 5.0))
    x[0] = math.radians(93.4)
    assert describe(CRASH_TILT, x.copy(), x) == "tilt 93 deg past 90 deg"


@pytest.mark.parametrize("index, value, code", [
    (8, 34.0, CRASH_NONE), (8, 36.0, CRASH_RATE), (6, -36.0, CRASH_RATE),
    (9, 49.0, CRASH_NONE), (10, 51.0, CRASH_SPEED), (11, 51.0, CRASH_SPEED)])
def test_body_rate_and_speed_bounds(index: int, value: float, code: int) -> None:
    x = initial_state((0.0, 0.0, 50.0))
    x[index] = value
    assert crash_code(x.copy(), x) == code
    if code == CRASH_RATE:
        assert describe(code, x, x) == "body rate 36 rad/s (> 35)"
    if code == CRASH_SPEED:
        assert describe(code, x, x) == "speed 51 m/s (> 50)"


def test_a_non_finite_state_is_a_crash_and_the_state_before_is_kept() -> None:
    x = initial_state((0.0, 0.0, 5.0))
    x[6] = math.inf
    before = x.copy()
    code, x_prev = _step(x)
    assert code == CRASH_NONFINITE and not np.all(np.isfinite(x))
    assert np.array_equal(x_prev, before, equal_nan=True)


def test_crashed_state_is_at_rest_level_on_the_ground_below_the_last_state() -> None:
    x = initial_state((3.0, -4.0, 7.0), yaw_rad=1.2)
    x[0], x[1], x[6:12], x[12:16] = 1.0, 0.5, 2.0, 300.0
    held = crashed_state(x)
    assert held.tolist() == initial_state((3.0, -4.0, 0.0), yaw_rad=1.2).tolist()


def test_the_paper_scenarios_never_cross_a_bound() -> None:
    # Every control tick of hover and circle_land, with and without the paper's
    # disturbance, with the paper's PSO gains (Table II): no step is a crash.
    from common.parameters import defaults
    from fc.core.config import configs_from_params
    from groundstation.tuning.rollout import TR_X
    from groundstation.tuning.scenarios import scenario_named
    from groundstation.tuning.sim import simulate
    from missions import read_gains
    from tests.sitl_helpers import PSO

    for gains in (PSO,):
        values = defaults()
        values.update(read_gains(gains).to_params())
        vc = configs_from_params(values)
        for name in ("hover", "circle_land"):
            for dist in ("off", "paper"):
                run = simulate(scenario_named(name, dist), vc.gains, vc.ctrl, vc.plant)
                xs = run.trace[:, TR_X:TR_X + 16]
                assert len(xs) > 5000, (gains.name, name, dist)
                codes = {int(crash_code(a, b)) for a, b in zip(xs[:-1], xs[1:], strict=True)}
                assert codes == {CRASH_NONE}, (gains.name, name, dist, codes)


# --- the plant after a crash (sim_plant.plant.Plant, no socket) -------------------------------

def _plant() -> Plant:
    return Plant(P, Disturbance("off"), 1000.0, 500.0, Home())


def _command(plant: Plant, armed: bool, frac: float = 0.0) -> None:
    plant.command(actuator_message(plant.t_us, np.full(4, frac * P.omega_max_radps),
                                   P.omega_max_radps, armed, True))


class _Packer:
    """What Plant.packets needs of a UdpLink, packing as the plant's component."""

    def __init__(self) -> None:
        self.mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=PLANT_COMPID)

    def pack(self, msg: object) -> bytes:
        return bytes(msg.pack(self.mav))  # type: ignore[attr-defined]

    def pack_fields(self, name: str, flat: tuple[object, ...]) -> bytes:
        return self.pack(ml.message_from_fields(name, flat))

    def pack_compiled(self, frame: Any) -> bytes | None:
        got = frame(self.mav.seq, self.mav.srcSystem, self.mav.srcComponent)
        if got is None:
            return None
        self.mav.seq = (self.mav.seq + got[1]) % 256
        return bytes(got[0])


def _messages(plant: Plant) -> list[Any]:
    parser = ml.mavlink.MAVLink(None)
    return list(parser.parse_buffer(plant.packets(_Packer())) or [])  # type: ignore[arg-type]


def test_an_injected_nan_crashes_the_plant_which_holds_reports_and_lives_on() -> None:
    plant = _plant()
    plant.inject_nan_at_us = 1_000_000
    _command(plant, True, 0.9)  # climbing hard
    while plant.crash is None:
        plant.advance()
        assert plant.t_us <= 1_000_000
    assert plant.t_us == 1_000_000 and plant.crash == "state not finite" and plant.crashes == 1
    held = plant.x.copy()
    assert np.all(np.isfinite(held)) and held[5] == 0.0 and np.all(held[6:16] == 0.0)
    assert held[3:5].tolist() == plant.x_prev[3:5].tolist()  # below the last state
    msgs = _messages(plant)
    kinds = [m.get_type() for m in msgs]
    assert kinds == ["STATUSTEXT", "HIL_SENSOR", "HIL_GPS", "DEBUG_FLOAT_ARRAY",
                     "LOCAL_POSITION_NED", "HIL_STATE_QUATERNION"]  # a GPS fix is due at 1 s
    assert crash_reason(msgs[0]) == "state not finite"
    for _ in range(50):  # still armed, full thrust: ignored; the report goes on
        _command(plant, True, 1.0)
        plant.advance()
    assert plant.x.tolist() == held.tolist() and plant.report_crash
    _command(plant, False)  # the FC disarmed: no more reports, still crashed
    plant.advance()
    assert plant.crash is not None and not plant.report_crash
    assert [m.get_type() for m in _messages(plant)][0] == "HIL_SENSOR"
    _command(plant, True, 0.9)  # armed again: flies from where it lies
    assert plant.crash is None
    for _ in range(250):
        plant.advance()
    assert plant.x[5] > 0.3 and plant.x[3:5].tolist() == pytest.approx(held[3:5].tolist())
    assert plant.crashes == 1  # injected once only


def test_armed_again_without_a_disarm_first_does_not_reset() -> None:
    plant = _plant()
    plant.inject_nan_at_us = 4000
    _command(plant, True, 0.9)
    for _ in range(3):
        plant.advance()
    assert plant.crash is not None
    _command(plant, True, 0.9)  # an FC that ignores the report: the vehicle stays down
    plant.advance()
    assert plant.crash is not None and plant.x[5] == 0.0


def test_a_real_divergence_crashes_without_raising() -> None:
    # Full thrust on two opposite rotors only: a flip, no injection.
    plant = _plant()
    plant.x[5] = 20.0
    plant.command(actuator_message(0, np.array([0.0, 400.0, 0.0, 0.0]), 400.0, True, True))
    for _ in range(2000):
        plant.advance()
        if plant.crash is not None:
            break
    assert plant.crash is not None and plant.crash.startswith(("tilt", "body rate"))
    assert np.all(np.isfinite(plant.x)) and plant.x[5] == 0.0


def test_crash_reports_are_recognised_only_from_the_plant() -> None:
    def parsed(msg: object, compid: int) -> object:
        mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=compid)
        return ml.mavlink.MAVLink(None).parse_char(msg.pack(mav))  # type: ignore[attr-defined]

    assert crash_reason(parsed(crash_report("tilt 95 deg past 90 deg"), PLANT_COMPID)) == \
        "tilt 95 deg past 90 deg"
    assert crash_reason(parsed(crash_report("x"), 1)) is None  # not the plant's component
    assert crash_reason(parsed(ml.statustext(0, "no prefix"), PLANT_COMPID)) is None
    assert crash_reason(parsed(ml.statustext(4, "CRASH: not an emergency"), PLANT_COMPID)) \
        is None
    a = StateAssembler()
    assert a.take(parsed(crash_report("speed 51 m/s (> 50)"), PLANT_COMPID)) is None
    assert a.take_crash() == "speed 51 m/s (> 50)" and a.take_crash() is None
    a.take(parsed(crash_report("y"), PLANT_COMPID))
    a.forget()  # a refused or resent step takes its report with it
    assert a.take_crash() is None
