"""The controllers behind CTRL_TYPE (fc.core.controllers): the contract, each law's discrete
form, and each shipped gain set holding hover with and without the paper's disturbance."""

from __future__ import annotations

import numpy as np
import pytest

from common.parameters import AXES, PAPER_PSO_K, PAPER_PSO_LAMBDA, SPEC_BY_NAME, CtrlType
from fc.core.config import configs_from_params
from fc.core.control import (
    KINDS,
    N_CSTATE,
    N_GAINS,
    N_OUT,
    O_SURF,
    O_USW,
    ControllerConfig,
    controller_update,
    gains_array,
)
from fc.core.controllers import (
    CONTROLLERS,
    CTRL_TYPES,
    controller_named,
    controller_of_params,
    gains_from_params,
)
from fc.core.ismc import ismc_axis
from fc.core.smc import adaptive_excess
from fc.core.sta import sta_axis
from groundstation.tuning.metrics import M_DIVERGED, M_F, M_RES, M_T_DIV
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import simulate
from missions import Loop, read_parm
from missions.gains import gains_dir, read_gains

SHIPPED = {"smc": "paper-pso", "smc-adapt": "smc-adapt", "pid": "pid", "sta": "sta",
           "ismc": "ismc"}


def fly(params: dict[str, float], scenario: str = "hover", dist: str = "paper") -> np.ndarray:
    """The paper's scenario in the paper's loop (the shipped sets were tuned there)."""
    vc = configs_from_params(Loop.PAPER.applied(params))
    return simulate(scenario_named(scenario, dist, vc.guidance), vc.gains, vc.ctrl,
                    vc.plant).metrics


# --- the contract ---------------------------------------------------------------------------

def test_every_controller_has_a_kind_a_ctrl_type_and_18_declared_slots() -> None:
    assert set(CONTROLLERS) == set(KINDS) == {"smc", "pid", "sta", "ismc"}
    assert CTRL_TYPES == tuple(sorted(CONTROLLERS, key=lambda n: CONTROLLERS[n].ctrl_type))
    assert [CONTROLLERS[n].ctrl_type for n in CTRL_TYPES] == list(range(len(CONTROLLERS)))
    for name, spec in CONTROLLERS.items():
        assert spec.kind == KINDS[name]
        assert len(spec.params) == len(spec.boxes) == N_GAINS
        assert spec.slots[:6] == tuple(range(6))  # slots 0..5: a positive per-axis gain
        for p, box in zip(spec.params, spec.boxes, strict=True):
            if p is None:
                continue
            d = SPEC_BY_NAME[p]
            assert d.unit, p
            assert box is not None and box.lo <= d.default <= box.hi, p
            assert p.endswith(AXES), p
        assert spec.units == tuple(SPEC_BY_NAME[p].unit for p in spec.param_names)
    assert SPEC_BY_NAME["CTRL_TYPE"].max == len(CONTROLLERS) - 1


def test_controller_names_and_ctrl_types_are_the_parameters_declared_choices() -> None:
    assert CTRL_TYPES == tuple(CONTROLLERS) == tuple(t.name.lower() for t in CtrlType)
    for t in CtrlType:
        assert CONTROLLERS[t.name.lower()].ctrl_type == int(t)
        assert controller_of_params({"CTRL_TYPE": float(t)}) == t.name.lower()
    assert controller_of_params({}) == CTRL_TYPES[int(SPEC_BY_NAME["CTRL_TYPE"].default)]


def test_smc_gains_are_todays_layout_bit_for_bit() -> None:
    g = gains_from_params({}, "smc")
    assert np.array_equal(g, gains_array(PAPER_PSO_LAMBDA, PAPER_PSO_K))
    vc = configs_from_params(Loop.PAPER.applied({}))
    assert vc.ctrl.kind == "smc" and np.array_equal(vc.gains, g)
    assert np.array_equal(vc.ctrl.as_array(), ControllerConfig(
        model=vc.ctrl.model).as_array())


def test_ctrl_type_selects_the_controller_and_its_gains() -> None:
    for name, spec in CONTROLLERS.items():
        vc = configs_from_params({"CTRL_TYPE": spec.ctrl_type})
        assert vc.ctrl.kind == name
        assert np.array_equal(vc.gains, spec.defaults())
        assert controller_of_params({"CTRL_TYPE": spec.ctrl_type}) == name
    g = gains_from_params({"PID_KD_Z": 7.5}, "pid")
    assert g[17] == 7.5 and g[0] == SPEC_BY_NAME["PID_KP_ROLL"].default
    spec = CONTROLLERS["sta"]
    assert spec.to_params(spec.expand(np.arange(18.0))) == dict(
        zip(spec.param_names, np.arange(18.0), strict=True))


def test_bad_controller_input_is_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match="'lqr'"):
        controller_named("lqr")
    with pytest.raises(ValueError, match="CTRL_TYPE: 7 out of range"):
        configs_from_params({"CTRL_TYPE": 7})
    with pytest.raises(ValueError, match="STA_K2_X: -1 out of range"):
        gains_from_params({"STA_K2_X": -1.0}, "sta")
    with pytest.raises(ValueError, match="expected 12 gains"):
        CONTROLLERS["smc"].expand(np.zeros(18))
    with pytest.raises(ValueError, match="kind 'lqr'"):
        ControllerConfig(kind="lqr")


# --- the laws' discrete forms ---------------------------------------------------------------

def test_super_twisting_discrete_form() -> None:
    dt, lam, k1, k2, v = 0.002, 3.0, 1.5, 2.0, 0.4
    s, u_eq, u_sw, v_next = sta_axis(0.1, 0.2, v, 0.0, 0.0, 2.0, lam, k1, k2, dt)
    assert s == pytest.approx(0.2 + 3.0 * 0.1)
    assert u_sw == pytest.approx(2.0 * (-k1 * np.sqrt(s) + v))
    assert v_next == pytest.approx(v - dt * k2)
    # Continuous at s = 0: only the integral v acts there.
    up = sta_axis(1e-12, 0.0, v, 0.0, 0.0, 1.0, lam, k1, k2, dt)[2]
    dn = sta_axis(-1e-12, 0.0, v, 0.0, 0.0, 1.0, lam, k1, k2, dt)[2]
    assert up == pytest.approx(v, abs=1e-5) and dn == pytest.approx(v, abs=1e-5)


def test_integral_smc_has_no_reaching_phase() -> None:
    """s = 0 on the first tick whatever the initial error (z_0 = -sigma_0), then it moves by
    the mismatch with the nominal loop only."""
    vc = configs_from_params({"CTRL_TYPE": 3})
    cfg, cs, out = vc.ctrl.as_array(), np.zeros(N_CSTATE), np.zeros(N_OUT)
    x = np.zeros(16)
    x[3:6] = (0.3, -0.2, 1.0)
    x[9] = 0.5
    ref = np.zeros(12)
    ref[2] = 2.0
    controller_update(vc.gains, cfg, ref, x, cs, out)
    assert np.all(out[O_SURF:O_SURF + 6] == 0.0)
    assert np.all(out[O_USW:O_USW + 6] == 0.0)
    x[9] = 0.6  # the nominal loop would not have done that
    controller_update(vc.gains, cfg, ref, x, cs, out)
    assert out[O_SURF + 3] != 0.0


def test_integral_smc_discrete_form_and_anti_windup() -> None:
    dt, lam, k, phi = 0.002, 3.0, 1.5, 0.2
    # Inside the layer: s = sigma + z, u1 = -(k/b) s/phi, z advances by T lambda sigma.
    s, u0, u1, z = ismc_axis(0.01, 0.02, 0.05, 0.0, 0.0, 2.0, lam, k, phi, dt)
    sigma = 0.02 + lam * 0.01
    assert s == pytest.approx(sigma + 0.05)
    assert u0 == pytest.approx(2.0 * (-2.0 * lam * 0.02 - lam * lam * 0.01))
    assert u1 == pytest.approx(-2.0 * k * s / phi)
    assert z == pytest.approx(0.05 + dt * lam * sigma)
    # A wound-up z (the rotors saturated, the reference jumped) is re-anchored to the edge.
    s, _, u1, z = ismc_axis(0.01, 0.02, 10.0, 0.0, 0.0, 2.0, lam, k, phi, dt)
    assert s == phi and u1 == pytest.approx(-2.0 * k)
    assert z == pytest.approx(phi - sigma + dt * lam * sigma)
    # phi = 0: sign(s), no re-anchoring.
    s, _, u1, z = ismc_axis(0.01, 0.02, 10.0, 0.0, 0.0, 2.0, lam, k, 0.0, dt)
    assert s == pytest.approx(10.0 + sigma) and u1 == -2.0 * k


def test_adaptive_excess_is_continuous_in_s() -> None:
    assert adaptive_excess(1e-9, 2.0, 1.0, 0.05) == pytest.approx(0.0, abs=1e-6)
    assert adaptive_excess(-1.0, 2.0, 0.5, 0.05) == pytest.approx(1.0)


# --- the adaptive SMC of section III.B --------------------------------------------------------

def test_adaptive_smc_with_its_shipped_defaults_holds_hover_under_the_paper_disturbance() -> None:
    """Issue 14: with sgn switching, the adapted position k (about 0.5-1.3 m/s^2 by t = 0.9 s)
    made the desired attitude jump at every sign change of s, and the vehicle was lost at
    t = 1.75 s (1.86 s without disturbance). It must hold, and beat the fixed gains."""
    base = read_parm(gains_dir() / "paper-pso.parm")
    fixed = fly(base)
    for dist in ("off", "paper"):
        m = fly({**base, "SMC_ADAPT": 1.0}, dist=dist)
        assert m[M_DIVERGED] == 0.0, f"{dist}: diverged at t = {m[M_T_DIV]:.2f} s"
    adapt = fly({**base, "SMC_ADAPT": 1.0})
    assert adapt[M_F] < fixed[M_F]
    assert np.all(adapt[M_RES + 3:M_RES + 6] < fixed[M_RES + 3:M_RES + 6])


# --- each shipped gain set flies --------------------------------------------------------------

RESIDUAL_M = {"smc": 0.2, "smc-adapt": 0.06, "pid": 0.08, "sta": 0.01, "ismc": 0.02}
"""Largest residual position error each shipped set may leave under the paper's disturbance
(the figures measured are well inside these)."""


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_gain_set_holds_hover_nominal_and_disturbed(name: str) -> None:
    path = gains_dir() / f"{SHIPPED[name]}.parm"
    params = read_parm(path)
    read_gains(path)  # the SMC gains quad-sitl's loader requires are there too
    kind = configs_from_params(params).ctrl.kind
    assert kind == name.removesuffix("-adapt")
    for dist in ("off", "paper"):
        m = fly(params, dist=dist)
        assert m[M_DIVERGED] == 0.0, f"{name} {dist}: diverged at {m[M_T_DIV]:.2f} s"
        assert m[M_F] < 5.0, f"{name} {dist}: F = {m[M_F]}"
    m = fly(params)
    assert np.all(m[M_RES + 3:M_RES + 6] < RESIDUAL_M[name]), m[M_RES:M_RES + 6]


# --- the tuner: --controller and the per-controller gain vector ------------------------------

def test_controller_option_selects_ctrl_type_over_the_file() -> None:
    import argparse

    from groundstation.tuning.options import add_model_options, model_setup

    p = argparse.ArgumentParser()
    add_model_options(p)
    setup = model_setup(p.parse_args(["--controller", "sta"]), read_parm(
        gains_dir() / "paper-pso.parm"))
    assert setup.vehicle.ctrl.kind == "sta"
    assert np.array_equal(setup.vehicle.gains, CONTROLLERS["sta"].defaults())
    assert "CTRL_TYPE 2 (--controller)" in setup.describe()
    # A file's gains are not listed as "other parameters" it sets.
    sta = model_setup(p.parse_args([]), read_parm(gains_dir() / "sta.parm"))
    assert sta.vehicle.ctrl.kind == "sta" and "STA_" not in sta.describe()
    with pytest.raises(SystemExit):
        p.parse_args(["--controller", "lqr"])


def test_batch_fitness_takes_each_controllers_gain_vector() -> None:
    from groundstation.tuning.fitness import BatchFitness, FitnessSpec

    for name in CONTROLLERS:
        vc = configs_from_params({"CTRL_TYPE": CONTROLLERS[name].ctrl_type})
        fit = BatchFitness(FitnessSpec(ctrl=vc.ctrl, plant=vc.plant))
        spec = CONTROLLERS[name]
        used = spec.defaults()[list(spec.slots)]
        got = fit.gains(used[None, :])
        assert np.array_equal(got, (used if name == "smc" else spec.defaults())[None, :])
    pid = configs_from_params(Loop.PAPER.applied({"CTRL_TYPE": 1}))
    fit = BatchFitness(FitnessSpec(ctrl=pid.ctrl, plant=pid.plant))
    with pytest.raises(ValueError, match="controller pid: expected 18 gains per row, got 12"):
        fit.gains(np.ones((1, 12)))
    f = fit(pid.gains[None, :])[0]
    assert f == pytest.approx(fly({"CTRL_TYPE": 1}, dist="off")[M_F], rel=1e-12)
