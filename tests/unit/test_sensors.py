"""Sensor models (issue 13): ideal is the truth; px4-gazebo's noise, bias walk, seeds,
latency and rates are what the profile says; profile files are checked; the kernels are
pure."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from common import measurements as ms
from common.airframe import QuadParams
from sim_plant.params import Disturbance, initial_state
from sim_plant.rng import (
    N_RNG,
    next_u64,
    reference_outputs,
    rng_state,
    seeded_state,
    seeded_states,
    uniform,
)
from sim_plant.sensors import (
    PROFILES,
    SS_ACC_BIAS,
    SS_ACC_BIAS0,
    SS_GYRO_BIAS,
    SS_GYRO_BIAS0,
    load_profile,
    new_accel_scratch,
    new_sensor_state,
    new_sensor_states,
    sensors_sample,
    true_acceleration,
)
from tests.unit.test_purity import FORBIDDEN, closure

DT = 0.002
HOME_ALT = 488.0
P = QuadParams()
PA = P.as_array()
G = P.g_mps2
IDEAL = PROFILES["ideal"].as_array()
PX4 = PROFILES["px4-gazebo"].as_array()


def body_rates(x: np.ndarray) -> np.ndarray:
    """Eq (6) with c(theta) restored, as sim_plant.dynamics forms them."""
    sphi, cphi, sth, cth = math.sin(x[0]), math.cos(x[0]), math.sin(x[1]), math.cos(x[1])
    return np.array([x[6] - x[8] * sth, x[7] * cphi + x[8] * sphi * cth,
                     -x[7] * sphi + x[8] * cphi * cth])


def rot(x: np.ndarray) -> np.ndarray:
    """Body FLU -> ENU, ZYX Euler."""
    f, t, p = x[0], x[1], x[2]
    rz = np.array([[math.cos(p), -math.sin(p), 0], [math.sin(p), math.cos(p), 0], [0, 0, 1]])
    ry = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    rx = np.array([[1, 0, 0], [0, math.cos(f), -math.sin(f)], [0, math.sin(f), math.cos(f)]])
    return rz @ ry @ rx


def accel_of(x: np.ndarray, omega: np.ndarray, t: float = 0.0) -> np.ndarray:
    out = np.zeros(3)
    true_acceleration(x, omega, t, PA, Disturbance().as_array(), new_accel_scratch(), out)
    return out


def test_ideal_is_the_truth() -> None:
    rs = np.random.default_rng(0)
    ss, rng = new_sensor_state(IDEAL, 3)
    m = ms.new_measurement()
    field = np.array(PROFILES["ideal"].earth_field_enu_gauss())
    for k in range(200):
        x = initial_state(tuple(rs.uniform(-20, 20, 3)), rs.uniform(-3, 3))
        x[0:2] = rs.uniform(-0.6, 0.6, 2)
        x[6:12] = rs.uniform(-2, 2, 6)
        a = rs.uniform(-5, 5, 3)
        sensors_sample(x, a, k * DT, HOME_ALT, IDEAL, ss, rng, m)
        np.testing.assert_allclose(m[ms.M_GYRO:ms.M_GYRO + 3], body_rates(x), rtol=0, atol=1e-12)
        r = rot(x)
        np.testing.assert_allclose(m[ms.M_ACCEL:ms.M_ACCEL + 3], r.T @ (a + (0, 0, G)), atol=1e-12)
        if ms.has(m[ms.M_UPDATED], ms.UPD_MAG):
            np.testing.assert_allclose(m[ms.M_MAG:ms.M_MAG + 3], r.T @ field, atol=1e-12)
        if ms.has(m[ms.M_UPDATED], ms.UPD_BARO):
            assert m[ms.M_BARO_ALT_M] == HOME_ALT + x[5]
        if ms.has(m[ms.M_UPDATED], ms.UPD_GPS):  # no latency: the position of this very sample
            assert m[ms.M_GPS_T_S] == k * DT
            assert np.array_equal(m[ms.M_GPS_POS:ms.M_GPS_POS + 3], x[3:6])
            assert np.array_equal(m[ms.M_GPS_VEL:ms.M_GPS_VEL + 3], x[9:12])
            assert m[ms.M_GPS_FIX] == 3


def test_ideal_accelerometer_reads_plus_g_at_rest_and_zero_in_free_fall() -> None:
    ss, rng = new_sensor_state(IDEAL, 0)
    m = ms.new_measurement()
    on_ground = initial_state((0.0, 0.0, 0.0), 1.0)
    sensors_sample(on_ground, accel_of(on_ground, np.zeros(4)), 0.0, HOME_ALT, IDEAL, ss, rng, m)
    assert list(m[ms.M_ACCEL:ms.M_ACCEL + 3]) == [0.0, 0.0, G]
    # Rotors idling below lift-off on the ground: still at rest.
    sensors_sample(on_ground, accel_of(on_ground, np.full(4, 150.0)), DT, HOME_ALT, IDEAL, ss,
                   rng, m)
    assert list(m[ms.M_ACCEL:ms.M_ACCEL + 3]) == [0.0, 0.0, G]
    falling = initial_state((0.0, 0.0, 30.0))
    sensors_sample(falling, accel_of(falling, np.zeros(4)), 2 * DT, HOME_ALT, IDEAL, ss, rng, m)
    np.testing.assert_allclose(m[ms.M_ACCEL:ms.M_ACCEL + 3], 0.0, atol=1e-12)
    hover = initial_state((0.0, 0.0, 10.0))
    sensors_sample(hover, accel_of(hover, np.full(4, P.hover_omega_radps)), 3 * DT, HOME_ALT,
                   IDEAL, ss, rng, m)
    np.testing.assert_allclose(m[ms.M_ACCEL:ms.M_ACCEL + 3], (0.0, 0.0, G), atol=1e-9)


def test_isa_barometer() -> None:
    ss, rng = new_sensor_state(IDEAL, 0)
    m = ms.new_measurement()
    sensors_sample(initial_state(), np.zeros(3), 0.0, 0.0, IDEAL, ss, rng, m)
    assert m[ms.M_BARO_PRESS_HPA] == pytest.approx(1013.25, abs=1e-9)
    assert m[ms.M_TEMP_C] == pytest.approx(15.0, abs=1e-9)
    ss, rng = new_sensor_state(IDEAL, 0)
    sensors_sample(initial_state((0, 0, 1000.0)), np.zeros(3), 0.0, 0.0, IDEAL, ss, rng, m)
    # ISA table, 1000 m: 89874.6 Pa
    assert m[ms.M_BARO_PRESS_HPA] == pytest.approx(898.746, abs=0.005)
    assert m[ms.M_TEMP_C] == pytest.approx(8.5, abs=1e-9)


def run_at_rest(prof: np.ndarray, seed: int, n: int, index: int = 0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n samples of a vehicle at rest, level, on the ground: (meas rows, gyro biases,
    accel biases) with the biases the state held at each sample."""
    ss, rng = new_sensor_state(prof, seed, index)
    m = ms.new_measurement()
    x = initial_state()
    a = accel_of(x, np.zeros(4))
    rows, gb, ab = np.zeros((n, m.size)), np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        sensors_sample(x, a, k * DT, HOME_ALT, prof, ss, rng, m)
        rows[k] = m
        gb[k] = ss[SS_GYRO_BIAS0:SS_GYRO_BIAS0 + 3] + ss[SS_GYRO_BIAS:SS_GYRO_BIAS + 3]
        ab[k] = ss[SS_ACC_BIAS0:SS_ACC_BIAS0 + 3] + ss[SS_ACC_BIAS:SS_ACC_BIAS + 3]
    return rows, gb, ab


def test_px4_gazebo_white_noise_is_density_over_sqrt_dt() -> None:
    prof = PROFILES["px4-gazebo"]
    rows, gb, ab = run_at_rest(PX4, 1, 20_000)
    gyro_noise = rows[:, ms.M_GYRO:ms.M_GYRO + 3] - gb
    acc_noise = rows[:, ms.M_ACCEL:ms.M_ACCEL + 3] - ab - (0, 0, G)
    want_g = prof.gyro_noise_density_radps_rthz / math.sqrt(DT)
    want_a = prof.accel_noise_density_mps2_rthz / math.sqrt(DT)
    np.testing.assert_allclose(gyro_noise.std(axis=0), want_g, rtol=0.1)
    np.testing.assert_allclose(acc_noise.std(axis=0), want_a, rtol=0.1)
    np.testing.assert_allclose(gyro_noise.mean(axis=0), 0.0, atol=4 * want_g / math.sqrt(20_000))
    # Successive samples are uncorrelated (white).
    assert abs(np.corrcoef(gyro_noise[1:, 0], gyro_noise[:-1, 0])[0, 1]) < 0.03


def test_px4_gazebo_bias_random_walk_grows_as_it_should() -> None:
    """Over 300 seeds, 2 s from zero: var(b) = RW^2 tau/2 (1 - exp(-2t/tau)) (~ RW^2 t)."""
    prof = PROFILES["px4-gazebo"]
    n, seeds = 1000, 300
    ends_g, ends_a = np.zeros((seeds, 3)), np.zeros((seeds, 3))
    for s in range(seeds):
        ss, rng = new_sensor_state(PX4, s)
        m = ms.new_measurement()
        x, a = initial_state(), np.array([0.0, 0.0, 0.0])
        for k in range(n):
            sensors_sample(x, a, k * DT, HOME_ALT, PX4, ss, rng, m)
        ends_g[s] = ss[SS_GYRO_BIAS:SS_GYRO_BIAS + 3]
        ends_a[s] = ss[SS_ACC_BIAS:SS_ACC_BIAS + 3]
    t = n * DT
    for ends, rw, tau in ((ends_g, prof.gyro_random_walk_radps2_rthz, prof.gyro_bias_tau_s),
                          (ends_a, prof.accel_random_walk_mps3_rthz, prof.accel_bias_tau_s)):
        want = rw * rw * tau / 2.0 * (1.0 - math.exp(-2.0 * t / tau))
        assert np.mean(ends * ends) == pytest.approx(want, rel=0.15)


def test_turn_on_bias_per_seed_and_streams_reproducible() -> None:
    sigma = PROFILES["px4-gazebo"].gyro_turn_on_bias_sigma_radps
    b = [new_sensor_state(PX4, s)[0][SS_GYRO_BIAS0:SS_GYRO_BIAS0 + 3] for s in range(200)]
    assert len({tuple(v) for v in b}) == 200
    assert np.std(b) == pytest.approx(sigma, rel=0.15)
    r1, _, _ = run_at_rest(PX4, 42, 300)
    r2, _, _ = run_at_rest(PX4, 42, 300)
    assert np.array_equal(r1, r2)
    assert not np.array_equal(r1, run_at_rest(PX4, 43, 300)[0])
    assert not np.array_equal(r1, run_at_rest(PX4, 42, 300, index=1)[0])
    ss_n, rng_n = new_sensor_states(PX4, 42, 3)
    ss1, rng1 = new_sensor_state(PX4, 42, 1)
    assert np.array_equal(ss_n[1], ss1) and np.array_equal(rng_n[1], rng1)


def test_rng_is_xoshiro256starstar() -> None:
    from numba import njit

    @njit(cache=False)
    def draw(s: np.ndarray, out: np.ndarray) -> None:
        for i in range(out.size):
            out[i] = next_u64(s)

    s = rng_state(5, 1)
    out = np.zeros(50, dtype=np.uint64)
    want = reference_outputs(s.copy(), 50)
    draw(s, out)
    assert [int(v) for v in out] == want
    with pytest.raises(ValueError, match="seed"):
        rng_state(-1, 1)


def test_seeded_states_sets_up_each_candidate_from_its_own_stream() -> None:
    from numba import njit

    @njit(cache=False)
    def init(params: np.ndarray, state: np.ndarray, rng: np.ndarray) -> None:
        for i in range(state.size):
            state[i] = params[i] * uniform(rng)

    params = np.array([1.0, 2.0, 3.0])
    states, rngs = seeded_states(init, params, 3, 11, 5, 4)
    assert states.shape == (4, 3) and rngs.shape == (4, N_RNG)
    for i in range(4):
        want, rng = np.zeros(3), rng_state(11, 5, i)
        init(params, want, rng)
        assert np.array_equal(states[i], want) and np.array_equal(rngs[i], rng)
        one, one_rng = seeded_state(init, params, 3, 11, 5, i)
        assert np.array_equal(one, want) and np.array_equal(one_rng, rng)
    assert len({tuple(r) for r in states}) == 4


def test_rates_are_exact_and_gps_arrives_one_latency_later() -> None:
    prof = PROFILES["px4-gazebo"]
    ss, rng = new_sensor_state(PX4, 9)
    m = ms.new_measurement()
    x = initial_state((0.0, 0.0, 10.0))
    x[9] = 2.0  # flying east at 2 m/s
    n = 2000
    got: dict[int, list[int]] = {ms.UPD_IMU: [], ms.UPD_MAG: [], ms.UPD_BARO: [], ms.UPD_GPS: []}
    for k in range(n):
        x[3] = 2.0 * k * DT
        sensors_sample(x, np.zeros(3), k * DT, HOME_ALT, PX4, ss, rng, m)
        for bit, ks in got.items():
            if ms.has(m[ms.M_UPDATED], bit):
                ks.append(k)
        if ms.has(m[ms.M_UPDATED], ms.UPD_GPS):
            t_valid = m[ms.M_GPS_T_S]
            assert t_valid == pytest.approx(k * DT - prof.gps_latency_s, abs=1e-12)
            assert m[ms.M_GPS_POS] == pytest.approx(2.0 * t_valid, abs=0.02)  # where it was then
    n_lat = round(prof.gps_latency_s / DT)
    assert got[ms.UPD_IMU] == list(range(n))
    assert got[ms.UPD_MAG] == list(range(0, n, 10))  # 50 Hz
    assert got[ms.UPD_BARO] == list(range(0, n, 10))  # 50 Hz
    assert got[ms.UPD_GPS] == list(range(n_lat, n, 50))  # 10 Hz, 120 ms later


def test_range_and_quantisation() -> None:
    cons = PROFILES["consumer"]
    prof = cons.as_array()
    ss, rng = new_sensor_state(prof, 0)
    m = ms.new_measurement()
    x = initial_state((0.0, 0.0, 10.0))
    x[6] = 100.0  # beyond +-2000 deg/s
    x[7] = 0.3
    sensors_sample(x, np.zeros(3), 0.0, HOME_ALT, prof, ss, rng, m)
    q = cons.gyro_quant_radps
    assert m[ms.M_GYRO] == pytest.approx(math.floor(cons.gyro_range_radps / q + 0.5) * q)
    for v in m[ms.M_GYRO:ms.M_GYRO + 3]:
        assert v / q == pytest.approx(round(v / q), abs=1e-6)
    for v in m[ms.M_ACCEL:ms.M_ACCEL + 3]:
        assert v / cons.accel_quant_mps2 == pytest.approx(round(v / cons.accel_quant_mps2),
                                                          abs=1e-6)


def write(tmp_path, name: str, text: str):  # type: ignore[no-untyped-def]
    p = tmp_path / name
    p.write_text(text)
    return p


def test_profile_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = write(tmp_path, "p.toml", 'base = "consumer"\ngps_latency_s = 0.1\nmag_rate_hz = 100\n')
    prof = load_profile(p)
    assert prof.gps_latency_s == 0.1 and prof.mag_rate_hz == 100.0
    assert prof.accel_quant_mps2 == PROFILES["consumer"].accel_quant_mps2
    j = write(tmp_path, "p.json", json.dumps({"baro_noise_sigma_pa": 2.5}))
    assert load_profile(j).baro_noise_sigma_pa == 2.5
    assert load_profile(j).gyro_noise_density_radps_rthz == \
        PROFILES["px4-gazebo"].gyro_noise_density_radps_rthz
    assert load_profile("ideal") is PROFILES["ideal"]


@pytest.mark.parametrize("content, match", [
    ({"gyro_noise": 1.0}, "unknown key 'gyro_noise'"),
    ({"baro_noise_sigma_pa": "loud"}, "baro_noise_sigma_pa = 'loud' is not a number"),
    ({"accel_noise_density_mps2_rthz": -0.1}, "accel_noise_density_mps2_rthz = -0.1"),
    ({"mag_rate_hz": 300.0}, "mag_rate_hz = 300.0: must divide"),
    ({"gps_latency_s": 0.1234}, "gps_latency_s = 0.1234"),
    ({"base": "perfect"}, "base 'perfect'"),
])
def test_bad_profile_files_are_refused_by_name(tmp_path, content, match) -> None:  # type: ignore[no-untyped-def]
    p = write(tmp_path, "bad.json", json.dumps(content))
    with pytest.raises(ValueError, match=match):
        load_profile(p)


def test_unknown_profile_name_and_bad_syntax(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="neither one of ideal, px4-gazebo, consumer"):
        load_profile("noisy")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_profile(write(tmp_path, "x.toml", "gps_rate_hz = = 3"))


@pytest.mark.parametrize("module", ["sim_plant.sensors", "sim_plant.sensor_profile",
                                    "sim_plant.rng", "sim_plant.wind"])
def test_sensor_and_wind_modules_are_pure(module: str) -> None:
    bad = sorted(m for m in closure(module)
                 if any(m == f or m.startswith(f + ".") for f in FORBIDDEN))
    assert not bad, f"{module} imports {bad}"


def test_the_shipped_example_profile_loads() -> None:
    from pathlib import Path

    import sim_plant

    prof = load_profile(Path(sim_plant.__file__).parent / "profiles" / "example.toml")
    assert prof.gps_rate_hz == 5.0 and prof.gps_latency_s == 0.2
    assert prof.gyro_noise_density_radps_rthz == \
        PROFILES["px4-gazebo"].gyro_noise_density_radps_rthz


def test_callable_from_a_compiled_loop_with_the_same_samples() -> None:
    """The rollouts call the kernel from compiled code: same stream, same samples."""
    from numba import njit

    @njit(cache=True)
    def loop(x, prof, ss, rng, meas, out):  # type: ignore[no-untyped-def]
        a = np.zeros(3)
        for k in range(out.shape[0]):
            x[3] = 0.1 * k
            sensors_sample(x, a, k * DT, HOME_ALT, prof, ss, rng, meas)
            out[k] = meas

    n = 400
    ss, rng = new_sensor_state(PX4, 11)
    compiled = np.zeros((n, ms.new_measurement().size))
    loop(initial_state((0.0, 0.0, 3.0)), PX4, ss, rng, ms.new_measurement(), compiled)
    ss, rng = new_sensor_state(PX4, 11)
    m, x = ms.new_measurement(), initial_state((0.0, 0.0, 3.0))
    for k in range(n):
        x[3] = 0.1 * k
        sensors_sample(x, np.zeros(3), k * DT, HOME_ALT, PX4, ss, rng, m)
        assert np.array_equal(m, compiled[k])
