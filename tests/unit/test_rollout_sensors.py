"""Offline rollouts on sensors and the EKF (groundstation.tuning.rollout_sensors, issue 13):
the same flight as the truth path on ideal sensors, a noisy flight that still flies, seeded
and per-candidate noise, the wire's rounding as common.hil_sensors has it, and the metrics
taken against the true state."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common import mavlink as ml
from common import measurements as ms
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil_sensors import gps_wire, sensor_fields, take_gps, take_sensor
from fc.core import flightlog
from fc.core.config import estimator_config_from_params
from fc.core.estimator import estimator_update, new_estimator_state
from fc.core.guidance import GuidanceConfig, reference_at
from groundstation.sitl.compare import FlightLog, estimation_rms, sensed_scenario, to_trace
from groundstation.tuning import cli as tune_cli
from groundstation.tuning import run as tune_run
from groundstation.tuning.metrics import (
    M_DIVERGED,
    M_DURATION,
    M_EST_ATT,
    M_EST_POS,
    M_EST_VEL,
    M_F,
    M_ISE,
    M_RES,
    N_ACC,
    N_METRICS,
    estimation_update,
)
from groundstation.tuning.options import model_setup
from groundstation.tuning.rollout import TR_OUT, TR_X
from groundstation.tuning.rollout_sensors import wire_geo, wire_round
from groundstation.tuning.scenarios import circle_land, hover, plan_from_file
from groundstation.tuning.sim import ALIGN_S, Sensing, evaluate_batch, simulate
from missions import PAPER_PSO, mission_path, read_parm
from sim_plant.params import Disturbance, initial_state
from sim_plant.sensors import (
    load_profile,
    new_accel_scratch,
    new_sensor_state,
    sensors_sample,
    true_acceleration,
)
from sim_plant.wind import WindProfile

PSO = PAPER_PSO.as_array()
EKF_IDEAL = Sensing("ideal", "ekf", 0, align_s=5.0)
EKF_GAZEBO = Sensing("px4-gazebo", "ekf", 0, align_s=5.0)


def _ise(row: np.ndarray) -> np.ndarray:
    return row[M_ISE:M_ISE + 6]


def test_ideal_sensors_and_ekf_fly_the_truth_paths_hover_within_2_percent() -> None:
    truth = simulate(hover(), PSO).metrics
    ekf = simulate(hover(), PSO, sensing=EKF_IDEAL).metrics
    assert ekf[M_DIVERGED] == 0.0 and ekf[M_DURATION] == pytest.approx(20.0)
    rel = np.abs(_ise(ekf) - _ise(truth)) / _ise(truth)
    assert rel.max() < 0.02, rel
    # On ideal sensors the estimate is the truth to within millimetres and hundredths of a deg.
    assert ekf[M_EST_POS] < 0.002 and ekf[M_EST_VEL] < 0.01 and ekf[M_EST_ATT] < 0.05


def test_idealised_sensing_is_the_truth_path_bit_for_bit() -> None:
    plain = simulate(hover(), PSO)
    same = simulate(hover(), PSO, sensing=Sensing())
    assert Sensing().idealised
    assert np.array_equal(plain.metrics, same.metrics, equal_nan=True)
    assert np.array_equal(plain.trace, same.trace)
    assert np.isnan(plain.metrics[M_EST_POS])  # no estimate flown: no estimation error
    batch = evaluate_batch(hover(), np.vstack([PSO, PSO]), sensing=Sensing())
    assert np.array_equal(batch, evaluate_batch(hover(), np.vstack([PSO, PSO])),
                          equal_nan=True)


def test_the_sensed_kernel_on_the_truth_flies_the_truth_paths_flight() -> None:
    # Sensors sampled but the controller on the true state: the same flight as rollout_one
    # (the kernels differ only in how time is summed, microseconds apart at most).
    truth = simulate(hover(), PSO).metrics
    sensed = simulate(hover(), PSO, sensing=Sensing("px4-gazebo", "truth")).metrics
    np.testing.assert_allclose(_ise(sensed), _ise(truth), rtol=1e-6)


def test_px4_gazebo_and_ekf_fly_hover_to_the_end_with_small_estimation_error() -> None:
    r = simulate(hover(), PSO, sensing=EKF_GAZEBO)
    m = r.metrics
    assert m[M_DIVERGED] == 0.0 and m[M_DURATION] == pytest.approx(20.0)
    assert r.estimate is not None and r.estimate.shape == (10000, 12)
    # Settled at the target: the TRUE position (the trace's state columns) ends within 10 cm.
    assert np.abs(r.trace[-1, TR_X + 3:TR_X + 6] - (1.0, 2.0, 2.0)).max() < 0.1
    assert m[M_EST_POS] < 0.05 and m[M_EST_VEL] < 0.1
    assert m[M_EST_ATT] < 5.0  # the filter's tilt error from the accelerometer's turn-on bias
    # Noise costs tracking: the true state's ISE is not the truth path's.
    truth = simulate(hover(), PSO).metrics
    assert not np.allclose(_ise(m), _ise(truth), rtol=1e-3)


def test_the_trace_carries_the_true_state_and_its_errors() -> None:
    r = simulate(hover(), PSO, sensing=EKF_GAZEBO)
    x, err = r.trace[:, TR_X:TR_X + 12], r.trace[:, TR_OUT + 4:TR_OUT + 10]
    ref = r.trace[:, TR_X + 16:TR_X + 16 + 12]
    np.testing.assert_array_equal(err[:, 3:6], x[:, 3:6] - ref[:, 0:3])
    assert r.estimate is not None
    assert not np.array_equal(r.estimate[:, 3:6], x[:, 3:6])  # the estimate is not the truth
    # The ISE row is the trace's true errors summed.
    dt = 0.002
    np.testing.assert_allclose(r.metrics[M_ISE + 3:M_ISE + 6], (err[:, 3:6] ** 2).sum(0) * dt,
                               rtol=1e-12)


def test_a_seed_gives_the_same_flight_and_another_seed_another() -> None:
    a = simulate(hover(), PSO, sensing=EKF_GAZEBO).metrics
    b = simulate(hover(), PSO, sensing=EKF_GAZEBO).metrics
    c = simulate(hover(), PSO, sensing=dataclasses.replace(EKF_GAZEBO, seed=1)).metrics
    assert np.array_equal(a, b, equal_nan=True)
    assert a[M_F] != c[M_F]


def test_every_candidate_draws_its_own_noise_and_candidate_0_is_the_single_run() -> None:
    g = np.tile(PSO, (4, 1))
    m = evaluate_batch(hover(), g, sensing=EKF_GAZEBO)
    assert len(set(m[:, M_F].tolist())) == 4  # same gains, four noise streams
    single = simulate(hover(), PSO, sensing=EKF_GAZEBO).metrics
    assert np.array_equal(m[0], single, equal_nan=True)
    # A chunk of the batch, told its first row, draws the same streams (dask splits).
    tail = evaluate_batch(hover(), g[2:], sensing=EKF_GAZEBO, first_index=2)
    assert np.array_equal(tail, m[2:], equal_nan=True)
    s3 = simulate(hover(), PSO, sensing=dataclasses.replace(EKF_GAZEBO, seed=3)).metrics
    assert not np.array_equal(s3, m[3], equal_nan=True)  # stream 3 of seed 0 is not seed 3


def test_wind_pushes_the_vehicle_and_the_gusts_differ_per_candidate() -> None:
    calm = simulate(hover(), PSO, sensing=EKF_IDEAL).metrics
    wind = WindProfile((4.0, 0.0, 0.0), "moderate")
    windy = dataclasses.replace(EKF_IDEAL, wind=wind)
    m = evaluate_batch(hover(), np.tile(PSO, (2, 1)), sensing=windy)
    assert (m[:, M_DIVERGED] == 0.0).all()
    # Blown downwind: the x error late in the hover (the SMC holds it, but not to zero).
    assert (m[:, M_RES + 3] > 2.0 * calm[M_RES + 3]).all()
    assert m[0, M_F] != m[1, M_F]  # each candidate its own gusts


def test_the_wire_rounding_is_what_the_fc_takes_off_the_wire() -> None:
    plane = LocalTangentPlane(Home())
    rng = np.random.default_rng(5)
    for _ in range(200):
        meas = ms.new_measurement()
        meas[ms.M_GPS_POS:ms.M_GPS_POS + 3] = rng.normal(0.0, 30.0, 3)
        meas[ms.M_GPS_VEL:ms.M_GPS_VEL + 3] = rng.normal(0.0, 5.0, 3)
        meas[ms.M_GPS_T_S] = int(rng.integers(0, 10 ** 8)) * 1e-6
        meas[ms.M_GPS_FIX], meas[ms.M_GPS_SATS] = 3.0, 10.0
        meas[ms.M_GPS_EPH_M], meas[ms.M_GPS_EPV_M] = rng.uniform(0.1, 3.0, 2)
        meas[ms.M_UPDATED] = float(ms.UPD_GPS)
        fix = ml.message_from_fields("HIL_GPS", gps_wire(meas.tolist(), plane))
        fc = ms.new_measurement()
        assert take_gps(fix, fc, plane)
        ours = meas.copy()
        wire_round(ours, wire_geo(plane))
        # To the bit, as the FC's estimator must see it.
        sl = slice(ms.M_GPS_POS, ms.M_GPS_EPV_M + 1)
        np.testing.assert_array_equal(ours[sl], fc[sl])
        pos = slice(ms.M_GPS_POS, ms.M_GPS_POS + 3)
        assert np.abs(ours[pos] - meas[pos]).max() < 0.006  # 1e-7 deg, 1 mm: under 6 mm


def test_estimation_error_is_zero_for_the_truth_and_the_rotation_angle_otherwise() -> None:
    acc = np.zeros(N_ACC)
    x = np.array([0.1, -0.2, 3.0, 1.0, 2.0, 3.0, 0, 0, 0, 0.5, 0.0, -0.5])
    estimation_update(acc, x, x.copy())
    assert acc[32:35].tolist() == pytest.approx([0.0, 0.0, 0.0], abs=1e-14)
    est = x.copy()
    est[2] += 0.01  # 0.01 rad of yaw
    est[3] += 0.3
    acc[:] = 0.0
    estimation_update(acc, x, est)
    assert acc[32] == pytest.approx(0.09) and acc[34] == pytest.approx(1e-4, rel=1e-6)


@pytest.mark.parametrize("kw, needle", [
    ({"estimator": "kalman"}, "estimator 'kalman'"),
    ({"seed": -1}, "sensor seed -1"),
    ({"align_s": float("nan")}, "align time nan"),
    ({"profile": "no-such-profile"}, "no-such-profile"),
])
def test_bad_sensing_is_refused_naming_the_value(kw: dict[str, object], needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        Sensing(**kw)  # type: ignore[arg-type]


def test_an_align_time_off_the_control_grid_is_refused() -> None:
    with pytest.raises(ValueError, match="align time 0.003 s"):
        simulate(hover(), PSO, sensing=Sensing("ideal", "ekf", align_s=0.003))


def test_quad_tune_options_give_the_sensing_and_default_to_the_idealised_loop() -> None:
    ap = tune_cli.build_parser()
    gains = "missions/gains/paper-pso.parm"
    plain = model_setup(ap.parse_args(["eval", "--gains", gains]), read_parm(gains))
    assert plain.sensing is None
    args = ap.parse_args(["eval", "--gains", gains, "--sensors", "px4-gazebo", "--estimator",
                          "ekf", "--sensor-seed", "4", "--wind", "1,2,0"])
    sn = model_setup(args, read_parm(gains)).sensing
    assert sn is not None and (sn.profile, sn.estimator, sn.seed) == ("px4-gazebo", "ekf", 4)
    assert sn.ground_s == ALIGN_S and sn.wind.mean_enu_mps == (1.0, 2.0, 0.0)
    assert sn.ekf == estimator_config_from_params(read_parm(gains))
    run = ap.parse_args(["run", "--algo", "pso", "-o", "x.parm", "--estimator", "ekf",
                         "--align-s", "2"])
    spec = tune_run.build_spec(run)
    assert spec.sensing is not None and spec.sensing.ground_s == 2.0
    assert spec.describe()["sensing"]["estimator"] == "ekf"
    with pytest.raises(ValueError, match="--wind 'east'"):
        model_setup(ap.parse_args(["eval", "--gains", gains, "--wind", "east"]), {})


def _log_of(x_est: np.ndarray, truth: np.ndarray, ref: np.ndarray, angles_d: np.ndarray
            ) -> FlightLog:
    """A FlightLog of len(x_est) ticks at 500 Hz with the given columns, float32 as logged."""
    n = x_est.shape[0]
    rows = np.zeros((n, flightlog.WIDTH))
    cols = flightlog.OFFSETS
    rows[:, cols["armed"]] = 1.0
    rows[:, cols["x"]] = x_est
    rows[:, cols["ref"]] = ref
    rows[:, cols["angles_d"]] = angles_d
    t_s = np.arange(n, dtype=np.float64) * 0.002
    return FlightLog(t_s, rows.astype(np.float32).astype(np.float64), [], truth)


def test_a_logs_trace_on_the_truth_takes_the_true_state_and_its_errors() -> None:
    rng = np.random.default_rng(1)
    n = 50
    truth = rng.normal(0.0, 0.3, (n, 12))
    est = truth + rng.normal(0.0, 0.01, (n, 12))
    ref = rng.normal(0.0, 1.0, (n, 12))
    log = _log_of(est, truth, ref, rng.normal(0.0, 0.1, (n, 2)))
    tr = to_trace(log, 10, 30, truth=True)
    np.testing.assert_array_equal(tr[:, TR_X:TR_X + 12], truth[10:40])
    err = tr[:, TR_OUT + 4:TR_OUT + 10]
    np.testing.assert_allclose(err[:, 3:6], truth[10:40, 3:6] - log.column("ref")[10:40, 0:3])
    angles = log.column("angles_d")[10:40]
    np.testing.assert_allclose(err[:, 0:2], truth[10:40, 0:2] - angles)
    seen = to_trace(log, 10, 30)  # the controller's view: the estimate
    np.testing.assert_array_equal(seen[:, TR_X:TR_X + 12], log.column("x")[10:40])
    out = np.zeros(N_METRICS)
    estimation_rms(log, 10, 30, out)
    assert 0.0 < out[M_EST_POS] < 0.05
    no_truth = dataclasses.replace(log, truth=np.full((n, 12), np.nan))
    with pytest.raises(ValueError, match="STATE64"):
        to_trace(no_truth, 10, 30, truth=True)


def test_the_offline_mission_is_the_plan_whose_reference_the_fc_logged() -> None:
    # About half of all start yaws make guidance add a 0.2 s hold (a one-ulp turn); the log
    # has the yaw in float32, so the plan is told apart by the reference it flew.
    path = mission_path("circle_land")
    pos = (0.01188824, -0.00043303, 0.0226106)
    y32 = float(np.float32(-0.06301324814558029))
    yaws = [y32, float(np.nextafter(y32, 1.0))]
    plans = [plan_from_file(path, start_enu_m=pos, start_yaw_rad=y, start_t_s=0.0)
             for y in yaws]
    assert {len(p.table) for p in plans} == {6, 7}  # the two timings, one ulp apart
    n, start = 5000, 1
    for plan in plans:
        ref = np.zeros((n, 12))
        r = np.zeros(12)
        for k in range(n):
            reference_at(plan.table, k * 0.002, r)  # the FC's clock: sim time
            ref[k] = r
        x = np.zeros((n, 12))
        x[:, 3:6], x[:, 2] = pos, y32
        log = _log_of(x, x, ref, np.zeros((n, 2)))
        got, sensing = sensed_scenario(circle_land(), log, start, (n - start) * 0.002,
                                       GuidanceConfig(), EKF_GAZEBO, path)
        assert got.table.shape == plan.table.shape and sensing.sim_clock
        np.testing.assert_allclose(got.table, plan.table, atol=1e-6)


def test_the_offline_estimate_is_the_fcs_on_what_came_over_the_wire() -> None:
    # The plant's samples through HIL_SENSOR/HIL_GPS bytes into the FC's estimator, against
    # the offline kernel's alignment on the same seed: the same estimate, to the bit.
    n = 1500  # 3 s at rest: the EKF initialises, takes GPS fixes, converges
    qp = QuadParams()
    prof = load_profile("px4-gazebo").as_array(500.0, qp.g_mps2)
    ss, rng = new_sensor_state(prof, 0)
    plane = LocalTangentPlane(Home())
    est = new_estimator_state()
    cfg = estimator_config_from_params({}).as_array()
    x, acc, scratch = initial_state(), np.zeros(3), new_accel_scratch()
    meas, fc_meas, x12 = ms.new_measurement(), ms.new_measurement(), np.zeros(12)
    plant, fc = ml.MemoryLink.pair(1, 51, 1, 1)
    for k in range(n + 1):
        t_us = k * 2000
        true_acceleration(x, np.zeros(4), t_us * 1e-6, qp.as_array(),
                          Disturbance("off").as_array(), scratch, acc)
        sensors_sample(x, acc, t_us * 1e-6, Home().alt_m, prof, ss, rng, meas)
        for name, flat in sensor_fields(meas, t_us, plane):
            plant.send(ml.message_from_fields(name, flat))
        got = [m for m, _ in fc.recv(0.0)]
        assert take_sensor(got[0], fc_meas)
        for fix in got[1:]:
            assert take_gps(fix, fc_meas, plane)
        estimator_update(est, fc_meas, cfg, x12)
    run = simulate(hover(duration_s=0.002), PSO,
                   sensing=Sensing("px4-gazebo", "ekf", 0, align_s=n * 0.002, wire=True))
    assert run.estimate is not None
    assert run.estimate[0].tolist() == x12.tolist()
