"""The controller kernel (docs/architecture.md section 5): eq (38), desired angles, mixer,
variants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.airframe import QuadParams
from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
from common.state_layout import X_DX, X_DZ
from fc.core.control import (
    N_CSTATE,
    N_OUT,
    O_OMEGA,
    O_PHI_D,
    O_SURF,
    O_THETA_D,
    O_U,
    O_UEQ,
    O_USW,
    ControllerConfig,
    controller_update,
    gains_array,
)
from fc.core.mixer import MIX_DESATURATE, mix
from fc.core.smc import SW_SAT, SW_SIGN, SW_TANH, adapt_gain, smc_axis, switching
from missions import Loop
from sim_plant.params import initial_state

P = QuadParams()


@given(u1=st.floats(2.0, 15.0), u2=st.floats(-0.3, 0.3), u3=st.floats(-0.3, 0.3),
       u4=st.floats(-0.01, 0.01))
@settings(max_examples=100, deadline=None)
def test_mixer_inverts_eq16(u1: float, u2: float, u3: float, u4: float) -> None:
    w = np.zeros(4)
    clipped = mix(u1, u2, u3, u4, P.b_ns2, P.d_nms2, 1e4, w)
    s = w**2
    if clipped:
        return
    b, d = P.b_ns2, P.d_nms2
    assert b * s.sum() == pytest.approx(u1, rel=1e-9)
    assert b * (s[3] - s[1]) == pytest.approx(u2, abs=1e-9)
    assert b * (s[2] - s[0]) == pytest.approx(u3, abs=1e-9)
    assert d * (s[0] - s[1] + s[2] - s[3]) == pytest.approx(u4, abs=1e-11)


def test_mixer_clips_to_rotor_limits() -> None:
    w = np.zeros(4)
    assert mix(100.0, 0.0, 0.0, 0.0, P.b_ns2, P.d_nms2, 400.0, w)
    np.testing.assert_array_equal(w, 400.0)
    assert mix(1.0, 5.0, 0.0, 0.0, P.b_ns2, P.d_nms2, 400.0, w)
    assert w[1] == 0.0


def _made(w: np.ndarray) -> tuple[float, float, float, float]:
    """(U1, U2, U3, U4) the rotor speeds ``w`` make (eq 16)."""
    s, b, d = w**2, P.b_ns2, P.d_nms2
    return b * s.sum(), b * (s[3] - s[1]), b * (s[2] - s[0]), d * (s[0] - s[1] + s[2] - s[3])


@given(u1=st.floats(0.5, 25.0), u2=st.floats(-3.0, 3.0), u3=st.floats(-3.0, 3.0),
       u4=st.floats(-0.05, 0.05))
@settings(max_examples=300, deadline=None)
def test_desaturation_keeps_each_torque_s_sign_never_raises_thrust_and_fits(
        u1: float, u2: float, u3: float, u4: float) -> None:
    """CA_DESAT 1 (PX4's sequential desaturation, airmode off): within the rotor limits;
    the collective never above the one asked; each torque a share in [0, 1] of the one
    asked (same sign, no axis turned into another); unchanged when it fits."""
    w = np.zeros(4)
    clipped = mix(u1, u2, u3, u4, P.b_ns2, P.d_nms2, 400.0, w, 0, MIX_DESATURATE)
    assert np.all((w >= 0.0) & (w <= 400.0))
    made = _made(w)
    assert made[0] <= u1 * (1 + 1e-9) + 1e-12
    for got, asked in zip(made[1:], (u2, u3, u4), strict=True):
        assert got * asked >= -1e-12 and abs(got) <= abs(asked) * (1 + 1e-9) + 1e-12
    plain = np.zeros(4)
    if not mix(u1, u2, u3, u4, P.b_ns2, P.d_nms2, 400.0, plain):
        assert not clipped and np.array_equal(w, plain)


def test_desaturation_at_a_low_collective_keeps_the_roll_a_roll() -> None:
    """What clipping each rotor does wrong and desaturation does not: a roll demand too big
    for a low collective stops rotor 2 and leaves a pitch-free, yaw-free but weaker roll
    only when desaturated; clipped on its own, rotor 2's stop also makes yaw."""
    u1, u2 = 2.0, 2.0
    w = np.zeros(4)
    assert mix(u1, u2, 0.0, 0.0, P.b_ns2, P.d_nms2, 400.0, w, 0, MIX_DESATURATE)
    made = _made(w)
    assert 0.0 < made[1] < u2 and made[2] == pytest.approx(0.0, abs=1e-12)
    assert made[3] == pytest.approx(0.0, abs=1e-12)
    assert mix(u1, u2, 0.0, 0.0, P.b_ns2, P.d_nms2, 400.0, w)
    assert abs(_made(w)[3]) > 1e-4  # the clip's stray yaw torque


def test_smc_axis_is_eq38() -> None:
    e, de, xdd, f, inv_b, lam, k = 0.2, -0.1, 0.5, 0.3, 2.0, 3.0, 0.7
    s, ueq, usw = smc_axis(e, de, xdd, f, inv_b, lam, k, SW_SIGN, 0.1)
    assert s == pytest.approx(de + lam * e)
    assert ueq + usw == pytest.approx(inv_b * (-f + xdd - k * 1.0 - 2 * lam * de - lam**2 * e))
    # With the model X'' = f + b u exactly, s' = -lam s - k sgn(s): the reaching law (36).
    sdot = (f + (ueq + usw) / inv_b - xdd) + lam * de
    assert sdot == pytest.approx(-lam * s - k * np.sign(s))


def test_switching_functions() -> None:
    assert switching(0.3, SW_SIGN, 0.1) == 1.0 and switching(-1e-9, SW_SIGN, 0.1) == -1.0
    assert switching(0.05, SW_SAT, 0.1) == pytest.approx(0.5)
    assert switching(5.0, SW_SAT, 0.1) == 1.0
    assert switching(0.05, SW_TANH, 0.1) == pytest.approx(math.tanh(0.5))


@given(s=st.floats(-5, 5), k=st.floats(0, 50))
@settings(max_examples=50, deadline=None)
def test_adaptive_gain_stays_in_bounds(s: float, k: float) -> None:
    k_new = adapt_gain(k, 1.0, s, 0.002, 100.0, 0.01, 0.1, 20.0)
    assert 0.0 <= k_new <= 20.0


def test_adaptive_gain_dead_zone_and_leakage() -> None:
    assert adapt_gain(1.0, 1.0, 0.005, 0.01, 10.0, 0.01, 0.0, 5.0) == 1.0  # inside dead zone
    assert adapt_gain(2.0, 1.0, 0.0, 0.01, 10.0, 0.01, 1.0, 5.0) == pytest.approx(1.99)


def update(x: np.ndarray, ref: np.ndarray, cfg: ControllerConfig | None = None) -> np.ndarray:
    g = gains_array(PAPER_PSO_LAMBDA, PAPER_PSO_K)
    out = np.zeros(N_OUT)
    controller_update(g, (cfg or ControllerConfig()).as_array(), ref, x, np.zeros(N_CSTATE), out)
    return out


ENVELOPE = ControllerConfig(tilt_max_rad=math.radians(45.0))
_FULL_THRUST_N = QuadParams().mass_kg * QuadParams().g_mps2 / ENVELOPE.thr_hover_frac


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[st.floats(-50.0, 50.0)] * 3), st.tuples(*[st.floats(-15.0, 15.0)] * 3),
       st.tuples(*[st.floats(-60.0, 60.0)] * 3), st.floats(-3.0, 3.0))
def test_the_envelope_keeps_the_thrust_vector_within_its_tilt_and_thrust_bounds(
        pos_err, vel_err, acc_ff, yaw) -> None:  # type: ignore[no-untyped-def]
    """Any demand, a brake from a climb (uz < 0) and a vanishing one included, gives a
    desired attitude within MPC_TILTMAX_AIR and a collective within MPC_THR_MIN..MAX."""
    x = initial_state((0.0, 0.0, 10.0), yaw)
    ref = np.zeros(12)
    ref[0:3] = np.add((0.0, 0.0, 10.0), pos_err)
    ref[3:6], ref[6:9], ref[9] = vel_err, acc_ff, yaw
    out = update(x, ref, ENVELOPE)
    phi_d, theta_d, u1 = out[O_PHI_D], out[O_THETA_D], out[O_U]
    assert np.all(np.isfinite(out))
    tilt = math.acos(min(1.0, math.cos(phi_d) * math.cos(theta_d)))  # body z from world z
    assert tilt <= math.radians(45.0) + 1e-9
    assert ENVELOPE.thr_min_frac * _FULL_THRUST_N - 1e-9 <= u1 * math.cos(tilt)
    assert u1 <= ENVELOPE.thr_max_frac * _FULL_THRUST_N + 1e-9


def test_without_the_envelope_a_brake_from_a_climb_points_the_thrust_down() -> None:
    """What the envelope is for: the paper's eqs 23-24 alone, asked for a net downward
    force, give a desired pitch past 90 deg."""
    x = initial_state((0.0, 0.0, 10.0))
    x[X_DX], x[X_DZ] = 3.0, 10.0  # 3 m/s east, climbing at 10 m/s
    ref = np.zeros(12)
    ref[0:3] = (0.0, 0.0, 10.0)
    out = update(x, ref)
    assert abs(out[O_THETA_D]) > math.radians(90.0)
    assert abs(update(x, ref, ENVELOPE)[O_THETA_D]) <= math.radians(45.0) + 1e-9


def test_the_paper_loop_has_no_envelope() -> None:
    from fc.core.config import configs_from_params

    assert configs_from_params(Loop.PAPER.applied({})).ctrl.tilt_max_rad == 0.0
    assert Loop.ENVELOPE.applied({"SMC_K_X": 1.0}) == {"SMC_K_X": 1.0}


def test_hover_at_the_reference_commands_hover_speed() -> None:
    x = initial_state((1.0, 2.0, 3.0), 0.4)
    ref = np.zeros(12)
    ref[0:3] = (1.0, 2.0, 3.0)
    ref[9] = 0.4
    out = update(x, ref)
    assert out[O_U] == pytest.approx(P.mass_kg * P.g_mps2, rel=1e-6)
    assert out[O_PHI_D] == pytest.approx(0.0, abs=1e-9)
    # At zero error the switching term is zero (sgn(0) = 0) and the rotors are at hover.
    np.testing.assert_allclose(out[O_OMEGA:O_OMEGA + 4], P.hover_omega_radps, rtol=1e-6)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_desired_angles_point_the_thrust_along_the_virtual_control(yaw: float) -> None:
    x = initial_state((0.0, 0.0, 2.0), yaw)
    ref = np.zeros(12)
    ref[0:3] = (0.3, -0.2, 2.0)
    ref[9] = yaw
    out = update(x, ref)
    phi, th = out[O_PHI_D], out[O_THETA_D]
    u = out[O_U]
    # Eq (23) with the desired angles must give back (Ux, Uy, Uz).
    ux = (math.cos(yaw) * math.sin(th) * math.cos(phi) + math.sin(yaw) * math.sin(phi)) * u
    uy = (math.sin(yaw) * math.sin(th) * math.cos(phi) - math.cos(yaw) * math.sin(phi)) * u
    uz = math.cos(th) * math.cos(phi) * u
    np.testing.assert_allclose([ux, uy, uz], out[O_UEQ + 3:O_UEQ + 6] + out[O_USW + 3:O_USW + 6],
                               rtol=1e-9, atol=1e-12)


def test_tilt_limit() -> None:
    x = initial_state((0.0, 0.0, 2.0))
    ref = np.zeros(12)
    ref[0:3] = (30.0, 0.0, 2.0)
    assert abs(update(x, ref)[O_THETA_D]) > 0.3
    lim = update(x, ref, ControllerConfig(tilt_max_rad=0.2))
    assert abs(lim[O_THETA_D]) == pytest.approx(0.2)


def test_surfaces_are_reported() -> None:
    x = initial_state((0.0, 0.0, 2.0))
    x[9] = 0.5
    ref = np.zeros(12)
    ref[2] = 2.0
    out = update(x, ref)
    assert out[O_SURF + 3] == pytest.approx(0.5)  # s = de + lambda e with e = 0


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="switching"):
        ControllerConfig(switching="smooth")
    with pytest.raises(ValueError, match="rate_hz"):
        ControllerConfig(rate_hz=0.0)


# --- fc.core.config: a parameter set -> the controller, plant and planner -----------------

def test_configs_from_no_parameters_are_the_declared_defaults() -> None:
    from fc.core.config import configs_from_params
    from fc.core.guidance import GuidanceConfig

    vc = configs_from_params({})
    # The declared defaults fly the envelope; the class's defaults are the paper's loop.
    assert vc.ctrl == ControllerConfig(
        tilt_max_rad=math.radians(45.0), att_error="quaternion", mixer="desaturate",
        rate_max_radps=(math.radians(720.0), math.radians(720.0), math.radians(200.0)))
    assert configs_from_params(Loop.PAPER.applied({})).ctrl == ControllerConfig()
    assert vc.plant == QuadParams(rigid_body=True)
    assert vc.guidance == GuidanceConfig(traj=1)
    assert configs_from_params(Loop.PAPER.applied({})).guidance == GuidanceConfig()
    assert np.array_equal(vc.gains, gains_array(PAPER_PSO_LAMBDA, PAPER_PSO_K))


_MAPPED = [  # (id, a non-default value, where configs_from_params puts it)
    *[(f"SMC_LAM_{a}", 7.5, lambda vc, i=i: vc.gains[i])
      for i, a in enumerate(("ROLL", "PITCH", "YAW", "X", "Y", "Z"))],
    *[(f"SMC_K_{a}", 0.25, lambda vc, i=i: vc.gains[6 + i])
      for i, a in enumerate(("ROLL", "PITCH", "YAW", "X", "Y", "Z"))],
    ("SMC_SW_MODE", 1.0, lambda vc: {"sat": 1.0}.get(vc.ctrl.switching)),
    ("SMC_SW_MODE", 2.0, lambda vc: {"tanh": 2.0}.get(vc.ctrl.switching)),
    ("SMC_BL_PHI", 0.3, lambda vc: vc.ctrl.bl_phi),
    ("SMC_ADAPT", 1.0, lambda vc: float(vc.ctrl.adaptive)),
    ("SMC_AD_GAMMA", 2.5, lambda vc: vc.ctrl.ad_gamma),
    ("SMC_AD_EPS", 0.5, lambda vc: vc.ctrl.ad_eps),
    ("SMC_AD_SIGMA", 0.5, lambda vc: vc.ctrl.ad_sigma),
    ("SMC_AD_KMAX", 9.0, lambda vc: vc.ctrl.ad_kmax),
    ("MPC_TILTMAX_AIR", 30.0, lambda vc: round(math.degrees(vc.ctrl.tilt_max_rad), 9)),
    ("MPC_THR_MIN", 0.2, lambda vc: vc.ctrl.thr_min_frac),
    ("MPC_THR_MAX", 0.9, lambda vc: vc.ctrl.thr_max_frac),
    ("MPC_THR_HOVER", 0.4, lambda vc: vc.ctrl.thr_hover_frac),
    ("CTRL_RATE_HZ", 250.0, lambda vc: vc.ctrl.rate_hz),
    ("MOT_OMEGA_MAX", 450.0, lambda vc: vc.plant.omega_max_radps),
    ("MOT_OMEGA_MAX", 450.0, lambda vc: vc.ctrl.model.omega_max_radps),
    ("NAV_TKO_SPD", 1.5, lambda vc: vc.guidance.takeoff_speed_mps),
    ("NAV_LND_SPD", 1.5, lambda vc: vc.guidance.land_speed_mps),
    ("NAV_CRUISE_SPD", 2.5, lambda vc: vc.guidance.cruise_speed_mps),
    ("NAV_SETTLE_S", 2.5, lambda vc: vc.guidance.settle_s),
    ("RTL_RETURN_ALT", 7.5, lambda vc: vc.guidance.rtl_alt_m),
]


@pytest.mark.parametrize(("name", "value", "where"), _MAPPED,
                         ids=[f"{n}={v:g}" for n, v, _ in _MAPPED])
def test_configs_from_params_honours_each_parameter_it_maps(name, value, where) -> None:  # type: ignore[no-untyped-def]
    from common.parameters import SPEC_BY_NAME
    from fc.core.config import configs_from_params

    assert value != SPEC_BY_NAME[name].default
    vc = configs_from_params({name: value})
    assert where(vc) == value
    assert where(configs_from_params({})) != value
    assert vc.values[name] == value


def test_switching_names_are_the_declared_choices_of_smc_sw_mode() -> None:
    from common.parameters import SPEC_BY_NAME, SwitchingMode
    from fc.core.config import SWITCHING_MODES, configs_from_params

    assert SWITCHING_MODES == ("sign", "sat", "tanh")
    assert SWITCHING_MODES == tuple(n.lower() for _, n in SPEC_BY_NAME["SMC_SW_MODE"].choices)
    for mode in SwitchingMode:
        vc = configs_from_params({"SMC_SW_MODE": float(mode)})
        assert vc.ctrl.switching == SWITCHING_MODES[int(mode)] == mode.name.lower()


@pytest.mark.parametrize(("name", "value", "match"), [
    ("SMC_BL_PHI", 200.0, r"SMC_BL_PHI: 200 out of range; allowed range \[1e-06, 100\]"),
    ("MOT_OMEGA_MAX", 10.0, r"MOT_OMEGA_MAX: 10 out of range; allowed range \[50, 2000\] rad/s"),
    ("SMC_SW_MODE", 1.5, r"SMC_SW_MODE: 1.5 must be an integer in \[0, 2\]"),
    ("SMC_K_Z", math.nan, r"SMC_K_Z: nan is not finite"),
    ("SMC_NOPE", 1.0, r"unknown parameter 'SMC_NOPE'"),
])
def test_configs_from_params_refuses_a_value_outside_its_declaration(
        name: str, value: float, match: str) -> None:
    from common.airframe import airframe_from_params
    from fc.core.config import configs_from_params

    with pytest.raises(ValueError, match=match):
        configs_from_params({name: value})
    if name == "MOT_OMEGA_MAX":  # the plant's part refuses it on its own too
        with pytest.raises(ValueError, match=match):
            airframe_from_params({name: value})


def test_the_fc_flies_the_configuration_of_its_registry() -> None:
    from common.frames import Home
    from fc.core.config import configs_from_params
    from fc.vehicle.flight import Flight
    from fc.vehicle.params import ParamRegistry

    reg = ParamRegistry()
    flight = Flight(reg, Home())
    for name, value in (("SMC_SW_MODE", 2.0), ("SMC_BL_PHI", 0.1), ("MOT_OMEGA_MAX", 420.0),
                        ("NAV_CRUISE_SPD", 2.0), ("SMC_LAM_X", 3.5)):
        assert reg.set(name, value)[0]
    flight.reload_params()
    vc = configs_from_params(reg.values())
    assert flight.ctrl == vc.ctrl and flight.guidance == vc.guidance
    assert np.array_equal(flight.gains, vc.gains) and np.array_equal(flight.cfg, vc.ctrl.as_array())
    assert vc.ctrl.switching == "tanh" and vc.ctrl.bl_phi == 0.1 and vc.gains[3] == 3.5
    assert flight.omega_max == vc.plant.omega_max_radps == 420.0


# --- the quaternion attitude error (SMC_ATT_ERR 1) -------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-1.2, 1.2)] * 3), st.tuples(*[st.floats(-0.035, 0.035)] * 3))
def test_the_quaternion_error_is_the_euler_error_near_the_desired_attitude(att_d, d) -> None:  # type: ignore[no-untyped-def]
    """Within 2 deg of the desired attitude the body-axis error is the Euler-angle error of
    eq 31 mapped to body axes (eq 6's W), to second order: the paper's laws and gains
    carry over."""
    from fc.core.control import quaternion_attitude_error

    phi_d, theta_d, psi_d = att_d
    e = np.array(quaternion_attitude_error(phi_d + d[0], theta_d + d[1], psi_d + d[2], phi_d,
                                           theta_d, psi_d))
    sphi, cphi, sth, cth = math.sin(phi_d), math.cos(phi_d), math.sin(theta_d), math.cos(theta_d)
    w = np.array([[1.0, 0.0, -sth], [0.0, cphi, sphi * cth], [0.0, -sphi, cphi * cth]])
    np.testing.assert_allclose(e, w @ np.array(d), atol=2e-3)
    if abs(theta_d) < 1e-9 and abs(phi_d) < 1e-9:  # level: the Euler differences themselves
        np.testing.assert_allclose(e, d, atol=2e-3)


def test_the_quaternion_error_turns_the_short_way_and_is_finite_everywhere() -> None:
    from fc.core.control import quaternion_attitude_error

    # Rolled 170 deg, desired level: turn back by 170 (positive error), not on by 190.
    e = quaternion_attitude_error(math.radians(170.0), 0.0, 0.0, 0.0, 0.0, 0.0)
    assert e[0] == pytest.approx(2.0 * math.sin(math.radians(85.0))) and e[1:] == (0.0, 0.0)
    e = quaternion_attitude_error(math.radians(-170.0), 0.0, 0.0, 0.0, 0.0, 0.0)
    assert e[0] < 0.0
    # Pitch at and past 90 deg, yaw across the wrap: finite, bounded by 2.
    for args in ((0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 3.1, 0.0, 0.0, -3.1),
                 (math.pi, 0.0, 0.0, 0.0, math.pi / 2, 0.0)):
        e = np.array(quaternion_attitude_error(*args))
        assert np.all(np.isfinite(e)) and np.linalg.norm(e) <= 2.0 + 1e-12
    # Yaw 3.1 against -3.1: 0.083 rad apart the short way, not 6.2.
    e = quaternion_attitude_error(0.0, 0.0, 3.1, 0.0, 0.0, -3.1)
    assert e[2] == pytest.approx(-2.0 * math.sin(0.5 * (2 * math.pi - 6.2)), abs=1e-12)
