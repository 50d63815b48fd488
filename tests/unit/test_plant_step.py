"""The plant's state step as one compiled call (sim_plant.step, ``Plant.advance_framed``): the
same rotor speeds, states, sensor samples and datagram bytes, sequence numbers included,
as the separate calls it replaces (``Plant.command``'s Python, ``Plant.advance`` then
``Plant.packets``), on the paper's plant and the rigid body, ideal and px4-gazebo sensors
(its GPS fixes), wind, a crash, PX4's order of the step's messages (a simulator's, over
TCP), the float32 state without STATE64 and a signed link."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home
from common.hil import ARMED_MODE_FLAG, PLANT_COMPID, ActuatorControls, rotor_commands
from common.mavlink import codec as mlcodec
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensors import load_profile
from sim_plant.step import rotor_commands_into
from sim_plant.wind import WindProfile

OMEGA_MAX = 838.0
EDGES = (0.0, -0.0, 1.0, -1.0, 0.5, 1.5, 1e-300, -1e-300, 5e-324, -5e-324, 2e-308,
         math.nextafter(1.0, 2.0), math.nextafter(1.0, 0.0), 1e308, math.inf, -math.inf,
         math.nan)


def _controls(cs: tuple[float, ...], armed: bool, t_us: int = 0) -> ActuatorControls:
    return ActuatorControls([float(t_us), 1.0, *cs, *([0.0] * (16 - len(cs))),
                             float(ARMED_MODE_FLAG if armed else 0)])


@settings(max_examples=300, deadline=None)  # the first example loads the kernel
@given(st.lists(st.one_of(st.sampled_from(EDGES), st.floats(-2.0, 2.0)), min_size=4,
                max_size=4), st.booleans())
def test_rotor_commands_compiled_are_pythons_to_the_bit(cs: list[float], armed: bool) -> None:
    msg = _controls(tuple(cs), armed)
    want = rotor_commands(msg, OMEGA_MAX)
    got = np.full(4, 7.0)
    rotor_commands_into(*cs, armed, OMEGA_MAX, got)
    assert want.tobytes() == got.tobytes()  # -0.0 and 0.0 told apart


def _codec(signed: bool = False) -> mlcodec.Codec:
    c = mlcodec.Codec(1, PLANT_COMPID, ml.LinkStats())
    if signed:
        c.mav.signing.secret_key = bytes(range(32))
        c.mav.signing.sign_outgoing = True
    return c


def _plant(params: QuadParams, sensors: str, wind: WindProfile, exact: bool = True) -> Plant:
    return Plant(params, Disturbance("off"), 1000.0, 500.0, Home(), exact=exact,
                 sensors=load_profile(sensors, 500.0), wind=wind, seed=3)


HOVER = QuadParams().hover_omega_radps / QuadParams().omega_max_radps


def _command(k: int, crash_at: int | None) -> ActuatorControls:
    """Open loop, so no torque that tilts it: climb and hover turning to and fro about
    the vertical; then (``crash_at``) the rotors cut high up: a fall to the ground."""
    if crash_at is not None and k >= crash_at:
        return _controls((0.0, 0.0, 0.0, 0.0), True)
    yaw = 0.02 * math.sin(0.05 * k)
    base = HOVER * (1.1 if k < 500 else 1.0)
    return _controls((base + yaw, base - yaw, base + yaw, base - yaw), k > 10)


CASES = {
    "paper, ideal": (QuadParams(), "ideal", WindProfile(), None),
    "PX4's interface (HIL_SENSOR last)": (QuadParams(), "px4-gazebo", WindProfile(), None),
    "PX4's interface, float32 state": (QuadParams(), "px4-gazebo", WindProfile(), None),
    "float32 state": (QuadParams(), "px4-gazebo", WindProfile(), None),
    "paper, px4-gazebo, wind": (QuadParams(), "px4-gazebo",
                                WindProfile((2.0, -1.0, 0.0), "light"), None),
    "rigid body, px4-gazebo": (QuadParams(rigid_body=True), "px4-gazebo", WindProfile(), None),
    "a crash": (QuadParams(), "px4-gazebo", WindProfile(), 700),
}


@pytest.mark.parametrize("case", CASES)
def test_the_step_framed_with_the_physics_is_the_step_framed_at_the_send(case: str) -> None:
    params, sensors, wind, crash_at = CASES[case]
    exact = "float32" not in case  # --float32-state: no STATE64
    fused, split = (_plant(params, sensors, wind, exact) for _ in range(2))
    fused.sensor_last = split.sensor_last = case.startswith("PX4")  # a simulator's order
    link_f, link_s = _codec(), _codec()
    framed: bytes | None = None
    n_framed = 0
    for k in range(1500):
        sent_f = framed if framed is not None else fused.packets(link_f)
        assert sent_f == split.packets(link_s), f"tick {k}"
        msg = _command(k, crash_at)
        fused.command(msg)
        split.omega = rotor_commands(msg, split.omega_max)  # Plant.command's Python
        if split.crash is not None:
            split.command(msg)
        framed = fused.advance_framed(link_f)
        split.advance()
        n_framed += framed is not None
        assert fused.x.tobytes() == split.x.tobytes() and fused.crash == split.crash
    assert n_framed > (600 if crash_at else 1300)  # the compiled call framed most steps
    assert (fused.crash is not None) == (crash_at is not None)
    assert (framed if framed is not None else fused.packets(link_f)) == split.packets(link_s)
    assert link_f.mav.seq == link_s.mav.seq


def test_on_a_signed_link_the_step_is_advanced_and_packed_at_the_send() -> None:
    fused, split = (_plant(QuadParams(), "px4-gazebo", WindProfile()) for _ in range(2))
    link_f = _codec(signed=True)
    for k in range(200):
        msg = _command(k, None)
        fused.command(msg)
        split.command(msg)
        assert fused.advance_framed(link_f) is None
        split.advance()
        assert fused.x.tobytes() == split.x.tobytes()
        assert fused.meas.tobytes() == split.meas.tobytes()
    assert fused.x[5] > 0.0  # it flew


def test_a_nan_injected_then_a_reset_go_the_same_way_both_ways() -> None:
    """``--inject-nan-at-s`` pending (the separate calls), the crash it makes, then the FC's
    reboot resetting the plant (between a send and the answer, as in the loop)."""
    fused, split = (_plant(QuadParams(), "px4-gazebo", WindProfile()) for _ in range(2))
    link_f, link_s = _codec(), _codec()
    framed: bytes | None = None
    crashed_seen, framed_after_reset = False, 0
    for k in range(900):
        sent_f = framed if framed is not None else fused.packets(link_f)
        framed = None
        assert sent_f == split.packets(link_s), f"tick {k}"
        if k == 300:
            for p in (fused, split):
                p.inject_nan_at_us = p.t_us + 10_000
        if k == 600:
            for p in (fused, split):
                p.reset()
        msg = _command(k, None)
        fused.command(msg)
        split.omega = rotor_commands(msg, split.omega_max)
        if split.crash is not None:
            split.command(msg)
        framed = fused.advance_framed(link_f)
        split.advance()
        crashed_seen = crashed_seen or fused.crash == "state not finite"
        framed_after_reset += k > 600 and framed is not None
        assert fused.x.tobytes() == split.x.tobytes() and fused.crash == split.crash
    assert crashed_seen and fused.crash is None and framed_after_reset > 250
    assert (framed if framed is not None else fused.packets(link_f)) == split.packets(link_s)
    assert link_f.mav.seq == link_s.mav.seq
