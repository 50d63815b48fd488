"""The plant stepped LANES vehicles at a time (sim_plant.lanes) and the rollouts flown so
(groundstation.tuning.rollout_lanes): each lane is the one-vehicle step's arithmetic, each
candidate's numbers are its own whatever it shares a block with."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.airframe import QuadParams
from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
from common.state_layout import N_STATE, X_DPHI, X_DPSI, X_DX, X_DZ, X_PHI, X_PSI, X_X, X_Z
from fc.core.control import (
    G_2,
    N_CSTATE,
    N_GAINS,
    N_OUT,
    N_REF,
    O_OMEGA,
    O_PHI_D,
    O_SAT,
    R_POS,
    R_YAW,
    R_YAW_ACC,
    R_YAW_RATE,
    ControllerConfig,
    controller_update,
)
from groundstation.tuning.control_lanes import (
    control_lanes,
    lanes_control_fits,
    new_control_work,
    new_output_block,
)
from groundstation.tuning.metrics import M_DIVERGED, M_T_DIV
from groundstation.tuning.rollout import N_TRACE, rollout_one
from groundstation.tuning.rollout_lanes import blocks_for
from groundstation.tuning.scenarios import circle_land, hover
from groundstation.tuning.sim import _prepare, as_gains18, evaluate_batch, simulate
from sim_plant.dynamics import new_work, rk4_step
from sim_plant.lanes import (
    B_DIST,
    B_OMEGA_CMD,
    B_P,
    B_T,
    B_X,
    LANES,
    lane_fits,
    new_block,
    rk4_lanes,
    sin_cos_cephes,
)
from sim_plant.params import Disturbance

PSO = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
pytestmark = pytest.mark.usefixtures("kernels_warm")


def _lanes_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """LANES vehicles: varied airframes (one with the literal friction), each its own phase of
    the paper's disturbance; one spinning fast enough that its stages leave the series, one
    just below the ground."""
    plants = [QuadParams(mass_kg=0.5 + 0.05 * j, friction_literal=j == 2) for j in range(LANES)]
    p = np.stack([q.as_array() for q in plants])
    d = np.stack([dataclasses.replace(Disturbance("paper"), t0_s=0.3 * j).as_array()
                  for j in range(LANES)])
    x = np.zeros((LANES, N_STATE))
    x[:, :12] = rng.normal(0.0, 0.3, (LANES, 12))
    x[:, X_Z] += 1.0
    x[1, X_DPHI:X_DPHI + 3] = (150.0, -130.0, 120.0)  # 0.075 rad per half step
    x[3, X_Z] = -1e-3
    om = rng.uniform(250.0, 450.0, (LANES, 4))  # some beyond omega_max: clipped
    return x, om, p, d


def _block(x: np.ndarray, om: np.ndarray, p: np.ndarray, d: np.ndarray,
           t: np.ndarray | None = None) -> np.ndarray:
    b = new_block()
    for row, a in ((B_X, x), (B_OMEGA_CMD, om), (B_P, p), (B_DIST, d)):
        b[row * LANES:(row + a.shape[1]) * LANES] = a.T.ravel()
    if t is not None:
        b[B_T * LANES:(B_T + 1) * LANES] = t
    return b


def _state(b: np.ndarray) -> np.ndarray:
    return b[B_X * LANES:(B_X + N_STATE) * LANES].reshape(N_STATE, LANES).T


def test_every_lane_takes_the_one_vehicle_step() -> None:
    x, om, p, d = _lanes_case(np.random.default_rng(4))
    clock = 0.37 + 0.61 * np.arange(LANES)  # each lane on its own clock
    for step in range(20):
        t = clock + step * 1e-3
        b = _block(x, om, p, d, t)
        rk4_lanes(b, 1e-3)
        one = x.copy()
        for j in range(LANES):
            rk4_step(one[j], om[j].copy(), t[j], 1e-3, p[j].copy(), d[j].copy(), new_work())
        # The same model written for vector loops (reciprocals, Cephes' sine): to rounding.
        np.testing.assert_allclose(_state(b), one, rtol=1e-14, atol=1e-15)
        x = one
    assert x[3, X_Z] >= 0.0


def test_a_lane_does_not_depend_on_its_neighbours() -> None:
    x, om, p, d = _lanes_case(np.random.default_rng(5))
    t = np.linspace(0.0, 3.0, LANES)
    order = np.random.default_rng(6).permutation(LANES)
    b = _block(x, om, p, d, t)
    shuffled = _block(x[order], om[order], p[order], d[order], t[order])
    for _ in range(50):
        rk4_lanes(b, 1e-3)
        rk4_lanes(shuffled, 1e-3)
        for blk in (b, shuffled):
            blk[B_T * LANES:(B_T + 1) * LANES] += 1e-3
    assert np.array_equal(_state(b)[order], _state(shuffled))
    assert np.isfinite(_state(b)).all() and np.abs(_state(b)[:, X_PHI]).max() > 0.0


def test_the_lanes_sine_is_libms_to_two_ulp() -> None:
    a = np.random.default_rng(3).uniform(-1.6, 1.6, 200_000)
    sc = np.array([sin_cos_cephes(v) for v in a[:2000]])
    for got, want in ((sc[:, 0], np.sin(a[:2000])), (sc[:, 1], np.cos(a[:2000]))):
        assert np.all(np.abs(got - want) <= 2 * np.spacing(np.abs(want)))


def test_only_the_papers_loop_takes_the_lanes() -> None:
    assert lane_fits(QuadParams().as_array())
    assert lane_fits(QuadParams(friction_literal=True).scaled(mass=1.3).as_array())
    assert not lane_fits(QuadParams(rigid_body=True).as_array())
    assert not lane_fits(QuadParams(tau_motor_s=0.02).as_array())
    assert not lane_fits(QuadParams(rotor_px_m=(0.1, -0.1, -0.1, 0.1),
                                    rotor_py_m=(0.1, 0.1, -0.1, -0.1)).as_array())


def test_a_candidate_flies_the_same_numbers_alone_in_any_batch() -> None:
    rng = np.random.default_rng(8)
    n = 5 * LANES + 3  # more than a block's lanes: lanes are taken again as candidates end
    g = np.vstack([PSO, PSO * rng.uniform(0.6, 1.6, (n - 2, 12)), PSO * 8.0])  # the last diverges
    g[5::3] *= rng.uniform(3.0, 12.0, (len(g[5::3]), 1))  # lost at many moments
    plants = [[QuadParams(), QuadParams().scaled(mass=1.2), QuadParams(rigid_body=True),
               QuadParams(), QuadParams().scaled(inertia=0.8), QuadParams(tau_motor_s=0.02)][i % 6]
              for i in range(n)]
    in_lanes = sum(lane_fits(q.as_array()) for q in plants)
    assert in_lanes > LANES * blocks_for(in_lanes)  # every block takes lanes again
    dists = [dataclasses.replace(Disturbance("paper"), t0_s=0.25 * i) for i in range(n)]
    for scn in (hover(), circle_land()):
        batch = evaluate_batch(scn, g, plants=plants, disturbances=dists)
        alone = np.stack([simulate(scn.with_disturbance(dists[i]), g[i], plant=plants[i]).metrics
                          for i in range(n)])
        assert np.array_equal(batch, alone, equal_nan=True)
        order = rng.permutation(n)
        again = evaluate_batch(scn, g[order], plants=[plants[i] for i in order],
                               disturbances=[dists[i] for i in order])
        assert np.array_equal(again, batch[order], equal_nan=True)
        assert batch[-1, M_DIVERGED] == 1.0 and not batch[:4, M_DIVERGED].any()
        lost = batch[batch[:, M_DIVERGED] == 1.0, M_T_DIV]
        assert len(np.unique(lost)) > 5  # lanes freed at many ticks, mid-flight


def test_the_lanes_fly_the_one_vehicle_rollouts_flight() -> None:
    # The reference kernel (rollout.rollout_one, the one-vehicle step) and the lanes agree
    # to rounding on a flight that does not amplify it.
    for scn in (hover(Disturbance("paper")), circle_land()):
        ctrl = ControllerConfig()
        cfg, mc, spc, dt = _prepare(scn, ctrl, 1000.0)
        ref = np.zeros(len(simulate(scn, PSO).metrics))
        trace = np.zeros((0, N_TRACE))
        rollout_one(as_gains18(PSO), cfg, QuadParams().as_array(), scn.disturbance.as_array(),
                    scn.table, scn.x0, mc, spc, dt, ref, trace)
        lanes = simulate(scn, PSO).metrics
            # Every metric: the lanes' controller and metrics are the FC's and metrics.py's.
        flown = np.isfinite(ref)
        assert np.array_equal(np.isfinite(lanes), flown) and lanes[M_DIVERGED] == 0.0
        np.testing.assert_allclose(lanes[flown], ref[flown], rtol=1e-9, atol=1e-12)


def _control_case(rng: np.random.Generator, switching: str) -> tuple:
    """LANES random states and gains for the paper's controller, with the edges: a vanishing
    force (level), a yaw error past pi (wrapped), rotors past both limits (clipped)."""
    cfg = ControllerConfig(switching=switching).as_array()
    x = np.zeros((LANES, N_STATE))
    x[:, :12] = rng.normal(0.0, 0.5, (LANES, 12))
    g = np.zeros((LANES, N_GAINS))
    g[:, :12] = PSO * rng.uniform(0.5, 2.0, (LANES, 12))
    ref = np.zeros(N_REF)
    ref[R_POS:R_POS + 3] = (1.0, 2.0, 2.0)
    ref[R_YAW], ref[R_YAW_RATE], ref[R_YAW_ACC] = 0.3, 0.1, -0.05
    x[1, X_PSI] = ref[R_YAW] + 3.5  # past pi
    x[2, X_DX:X_DZ + 1] = 0.0
    x[2, X_X:X_Z + 1] = ref[R_POS:R_POS + 3]  # no error: the force is the weight ...
    g[2, G_2 + 3:G_2 + 6] = 0.0
    x[2, X_Z] += 9.806 / (g[2, 5] ** 2)  # ... cancelled by the height error: level
    x[3, X_DPHI:X_DPSI + 1] = 40.0  # saturating rates
    return cfg, x, g, ref


@pytest.mark.parametrize("switching", ["sign", "sat"])
def test_the_lanes_controller_is_the_fcs_to_rounding(switching: str) -> None:
    rng = np.random.default_rng(12)
    for _ in range(20):
        cfg, x, g, ref = _control_case(rng, switching)
        assert lanes_control_fits(cfg)
        b = _block(x, np.zeros((LANES, 4)), np.tile(QuadParams().as_array(), (LANES, 1)),
                   np.zeros((LANES, 12)))
        gb = np.ascontiguousarray(g.T).ravel()
        ob, w = new_output_block(), new_control_work()
        control_lanes(b, gb, cfg, np.repeat(ref, LANES), ob, w)
        lanes = ob.reshape(N_OUT, LANES).T
        for j in range(LANES):
            out = np.zeros(N_OUT)
            controller_update(g[j], cfg, ref, x[j].copy(), np.zeros(N_CSTATE), out)
            np.testing.assert_allclose(lanes[j], out, rtol=1e-12, atol=1e-12)
        cmd = b[B_OMEGA_CMD * LANES:(B_OMEGA_CMD + 4) * LANES].reshape(4, LANES).T
        assert np.array_equal(cmd, lanes[:, O_OMEGA:O_OMEGA + 4])
    assert lanes[3, O_SAT] == 1.0 and lanes[2, O_PHI_D] == 0.0


def test_only_the_papers_controller_takes_the_lanes() -> None:
    assert lanes_control_fits(ControllerConfig().as_array())
    for other in (ControllerConfig(kind="pid"), ControllerConfig(switching="tanh"),
                  ControllerConfig(adaptive=True), ControllerConfig(tilt_max_rad=0.6),
                  ControllerConfig(att_error="quaternion"), ControllerConfig(mixer="desaturate")):
        assert not lanes_control_fits(other.as_array())


@pytest.mark.parametrize("ctrl", [ControllerConfig(switching="sat"), ControllerConfig(kind="pid"),
                                  ControllerConfig(adaptive=True)])
def test_every_controller_flies_the_same_numbers_alone_and_in_a_batch(
        ctrl: ControllerConfig) -> None:
    rng = np.random.default_rng(9)
    n = LANES + 2
    if ctrl.kind == "pid":
        g = np.abs(rng.normal(1.0, 0.3, (n, N_GAINS)))
    else:
        g = PSO * rng.uniform(0.6, 1.6, (n, 12))
    scn = hover(Disturbance("paper"))
    batch = evaluate_batch(scn, g, ctrl)
    alone = np.stack([simulate(scn, gi, ctrl).metrics for gi in g])
    assert np.array_equal(batch, alone, equal_nan=True)
