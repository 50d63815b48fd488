"""The airframe as parameters (common.airframe, missions/airframes): the paper's quadrotor is
the default to the last bit, the shipped airframes are what RotorPy's own parameter files
say, the general allocation inverts any geometry, and a geometry that cannot fly is refused
naming its parameters."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.airframe import (
    LAYOUT_GENERAL,
    LAYOUT_PLUS,
    P_LAYOUT,
    QuadParams,
    airframe_from_params,
    allocation_matrix,
)
from common.state_layout import X_X, X_Y, X_Z
from fc.core.config import configs_from_params
from fc.core.mixer import MIX_CLIP, MIX_DESATURATE, mix_general
from groundstation.tuning.rollout import TR_X
from groundstation.tuning.scenarios import HOVER_TARGET_ENU_M, scenario_named
from groundstation.tuning.sim import simulate
from missions import Loop, gains_path, read_airframe, read_parm

SHIPPED = ("paper-quad", "rotorpy-hummingbird", "px4-sih-quadx")


def test_the_paper_quad_file_is_the_declared_default_to_the_last_bit() -> None:
    p = airframe_from_params(read_airframe("paper-quad"))
    assert p == airframe_from_params({})
    # SIM_RIGID_BODY is the simulation's switch, not the airframe's (its default is 1).
    assert replace(p, rigid_body=False) == QuadParams()
    assert p.is_plus and p.arm_m == 0.23 and p.d_nms2 == 3.232e-6  # Table I's l and d
    np.testing.assert_array_equal(replace(p, rigid_body=False).as_array(),
                                  QuadParams().as_array())
    assert p.as_array()[P_LAYOUT] == LAYOUT_PLUS


def _frd(v: np.ndarray) -> tuple[float, float]:
    return float(v[0]), float(-v[1])  # RotorPy's FLU body (x, y) -> FRD


@pytest.mark.parametrize("name, module", [
    ("rotorpy-hummingbird", "rotorpy.vehicles.hummingbird_params"),
    ("px4-sih-quadx", "rotorpy.vehicles.px4_sihsim_quadx_params"),
])
def test_a_shipped_airframe_is_what_rotorpys_parameter_file_says(name: str, module: str) -> None:
    import importlib

    rp = importlib.import_module(module).quad_params
    p = airframe_from_params(read_airframe(name))
    assert p.mass_kg == rp["mass"]
    assert (p.ix_kgm2, p.iy_kgm2, p.iz_kgm2) == (rp["Ixx"], rp["Iyy"], rp["Izz"])
    assert p.b_ns2 == rp["k_eta"] and p.tau_motor_s == rp["tau_m"]
    assert p.omega_max_radps == rp["rotor_speed_max"] and rp["rotor_speed_min"] == 0
    for i, key in enumerate(sorted(rp["rotor_pos"])):  # r1..r4: controls[0..3]
        px, py = _frd(rp["rotor_pos"][key])
        assert (p.rotor_px_m[i], p.rotor_py_m[i]) == pytest.approx((px, py), abs=1e-9)
        # RotorPy: yaw torque +z FLU = direction k_m w^2; PX4's KM: torque +z FRD per thrust.
        km = -rp["rotor_directions"][i] * rp["k_m"] / rp["k_eta"]
        assert p.rotor_km[i] == pytest.approx(km, rel=1e-8)
    assert not p.is_plus and p.as_array()[P_LAYOUT] == LAYOUT_GENERAL


@pytest.mark.parametrize("name", SHIPPED)
@given(t=st.floats(0.2, 0.8), roll=st.floats(-0.1, 0.1), pitch=st.floats(-0.1, 0.1),
       yaw=st.floats(-0.1, 0.1))
@settings(max_examples=60, deadline=None)
def test_the_general_allocation_inverts_the_airframes_effectiveness(
        name: str, t: float, roll: float, pitch: float, yaw: float) -> None:
    p = airframe_from_params(read_airframe(name))
    a = allocation_matrix(p).ravel()
    t_max = 4 * p.b_ns2 * p.omega_max_radps ** 2
    # U2, U3 as forces over the arm, U4 a torque: fractions of what full thrust can make.
    u = np.array([t * t_max, roll * t_max / 4, pitch * t_max / 4, yaw * p.d_nms2 / p.b_ns2
                  * t_max / 4])
    w = np.zeros(4)
    for mode in (MIX_CLIP, MIX_DESATURATE):
        if mix_general(*u, p.b_ns2, p.d_nms2, p.omega_max_radps, a, 0, w, 0, mode):
            continue
        back = p.effectiveness() @ (w ** 2) * np.array([p.b_ns2, p.b_ns2, p.b_ns2, p.d_nms2])
        np.testing.assert_allclose(back, u, rtol=1e-9, atol=1e-9 * t_max)


def test_desaturation_gives_way_in_px4s_order_on_an_x_frame() -> None:
    """More roll than fits beside the pitch: the collective is lowered, roll is cut (never
    reversed), pitch and yaw are kept, as PX4's airmode-off sequence does."""
    p = airframe_from_params(read_airframe("rotorpy-hummingbird"))
    a = allocation_matrix(p).ravel()
    b, d = p.b_ns2, p.d_nms2
    t_max = 4 * b * p.omega_max_radps ** 2
    u = (0.5 * t_max, 0.8 * t_max, -0.05 * t_max, 0.0)
    w = np.zeros(4)
    assert mix_general(*u, b, d, p.omega_max_radps, a, 0, w, 0, MIX_DESATURATE)
    assert np.all(w >= 0) and np.all(w <= p.omega_max_radps)
    got = p.effectiveness() @ (w ** 2) * b
    assert got[0] <= u[0] * (1 + 1e-12)
    assert 0 < got[1] < u[1]  # roll cut, not reversed
    assert got[2] == pytest.approx(u[2], rel=1e-6) and abs(got[3]) < 1e-9 * t_max


def _permuted(p: QuadParams, order: tuple[int, ...]) -> QuadParams:
    def pick(v: tuple[float, ...]) -> tuple[float, float, float, float]:
        a, b_, c, d = (v[i] for i in order)
        return (a, b_, c, d)
    return replace(p, rotor_px_m=pick(p.rotor_px_m), rotor_py_m=pick(p.rotor_py_m),
                   rotor_km=pick(p.rotor_km))


def test_the_general_layout_flies_the_paper_quad_as_eq16_does() -> None:
    """The paper's rotors in another order go through the general allocation and the general
    rotor inputs: the same flight, to rounding."""
    vc = configs_from_params(Loop.PAPER.applied(read_parm(gains_path("paper-pso"))))
    general = _permuted(vc.plant, (2, 3, 0, 1))
    assert not general.is_plus and general.arm_m == vc.plant.arm_m
    scn = scenario_named("hover", "off")
    plus = simulate(scn, vc.gains, vc.ctrl, vc.plant)
    gen = simulate(scn, vc.gains, replace(vc.ctrl, model=general), general)
    assert len(gen.trace) == len(plus.trace) == round(scn.duration_s * 500)
    pos = slice(TR_X + X_X, TR_X + X_Z + 1)
    np.testing.assert_allclose(gen.trace[:, pos], plus.trace[:, pos], atol=1e-6)
    np.testing.assert_allclose(gen.metrics, plus.metrics, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("name, gains", [("paper-quad", "paper-pso"),
                                         ("rotorpy-hummingbird", "paper-pso"),
                                         ("px4-sih-quadx", "px4-sih-quadx-smc")])
def test_every_shipped_airframe_flies_the_hover_step_on_our_plant(name: str, gains: str) -> None:
    """With its motor lag and drag: Table II's gains on the first two, in the envelope;
    px4-sih-quadx with its own set (the paper's loop, which that file carries)."""
    params = {**read_parm(gains_path(gains)), **read_airframe(name)}
    vc = configs_from_params(params)  # the envelope: the declared defaults
    scn = scenario_named("hover", "off")
    r = simulate(scn, vc.gains, vc.ctrl, vc.plant)
    assert len(r.trace) == round(scn.duration_s * 500)  # flown to the end, no crash
    end = r.trace[-1]
    err = math.dist((end[TR_X + X_X], end[TR_X + X_Y], end[TR_X + X_Z]), HOVER_TARGET_ENU_M)
    assert err < 0.05


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "frame.parm"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, match", [
    ("".join(f"CA_ROTOR{i}_PY 0\n" for i in range(4)), r"CA_ROTOR0\.\.3_PY: all zero.*roll"),
    ("".join(f"CA_ROTOR{i}_KM 0\n" for i in range(4)), r"CA_ROTOR0\.\.3_KM: all zero.*yaw"),
    ("CA_ROTOR3_PY 0.23\n", r"not independent"),  # rotors 1 and 3 at one place, one spin
    ("AF_MASS -1\n", r"AF_MASS: -1 out of range"),
    ("AF_IXX nan\n", r"AF_IXX"),
    ("CA_ROTOR_COUNT 6\n", r"CA_ROTOR_COUNT: 6 out of range"),
    ("SMC_LAM_X 3\n", r"SMC_LAM_X not airframe parameters"),
])
def test_an_airframe_that_cannot_fly_is_refused_naming_the_parameter(
        tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match):
        read_airframe(path)
    if "SMC_LAM" not in text and "nan" not in text:  # the FC's mapping refuses it too
        with pytest.raises(ValueError, match=match):
            configs_from_params(read_parm(path))
