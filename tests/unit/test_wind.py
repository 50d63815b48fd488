"""Wind (issue 13): Dryden turbulence (MIL-F-8785C) of the intensity and spectrum asked for,
seeded; the wind acts through the drag; zero wind leaves the dynamics bit for bit as before."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from common.airframe import QuadParams
from sim_plant.dynamics import derivatives, derivatives_in_wind, new_work, rk4_step
from sim_plant.params import D_WIND, N_DIST, Disturbance, initial_state
from sim_plant.wind import (
    KT_MPS,
    WP_MEAN,
    WindProfile,
    new_wind_state,
    new_wind_states,
    wind_series,
)

DT = 0.002
P = QuadParams()

# The final state of the flight below, computed by the dynamics as they were before the
# wind slots existed (commit ecbd6f4): zero wind must reproduce it bit for bit.
GOLDEN = {
    0.0: [0.9039180064619191, -2.260477025676295, 2.3251400661417647, 5.897538252617848,
          -10.833226089729735, 2.572275113396092, -0.2625761923491047, -2.5597447052180984,
          1.0776590780147155, 9.30564774430068, -8.918957728214005, -7.306181829415461,
          232.89567179041995, 230.0780340879386, 232.0632005465149, 231.0780340879386],
    0.02: [0.9238987886094647, -2.2073016348951313, 2.2739720401325654, 5.643853109080231,
           -10.851965352175425, 2.107707250006945, -0.20243417822190532, -2.5479099762378463,
           0.9955381900783478, 9.024559892199537, -9.15621116309513, -7.357614394065019,
           232.67100286230223, 230.0780340879383, 232.27099191495947, 231.0780340879383],
}


def _fly(lag: float, dist: np.ndarray) -> np.ndarray:
    p = replace(P, tau_motor_s=lag).as_array()
    x = initial_state((0.0, 0.0, 5.0), 0.4)
    x[0:3] = (0.05, -0.04, 0.4)
    x[6:12] = (0.3, -0.2, 0.1, 1.0, -2.0, 0.5)
    w = new_work()
    h = P.hover_omega_radps
    for k in range(2000):
        om = np.array([h + 2.0 * np.sin(k * 0.01), h - 1.0, h + 1.5 * np.cos(k * 0.013), h])
        rk4_step(x, om, k * 0.001, 0.001, p, dist, w)
    return x


@pytest.mark.parametrize("lag", [0.0, 0.02])
def test_zero_wind_leaves_the_dynamics_bit_identical(lag: float) -> None:
    dist = Disturbance("paper", (0.3, -0.2, 0.1, 0.5, -0.4, 0.2)).as_array()
    assert dist.shape == (N_DIST,) and not dist[D_WIND:D_WIND + 3].any()
    x = _fly(lag, dist)
    assert np.array_equal(x, np.array(GOLDEN[lag])), "zero wind changed the dynamics"
    dist[D_WIND:D_WIND + 3] = (3.0, 0.0, 0.0)  # and the slots are read
    assert not np.array_equal(_fly(lag, dist), x)


def test_drag_acts_on_the_velocity_relative_to_the_air() -> None:
    pa = P.as_array()
    x = initial_state((0.0, 0.0, 10.0))
    x[9:12] = (2.0, -1.0, 0.5)
    om = np.full(4, P.hover_omega_radps)
    still, windy, along = np.zeros(16), np.zeros(16), np.zeros(16)
    derivatives(x, om, np.zeros(6), pa, still)
    derivatives_in_wind(x, om, np.zeros(6), 5.0, -3.0, 1.0, pa, windy)
    derivatives_in_wind(x, om, np.zeros(6), 2.0, -1.0, 0.5, pa, along)
    # -K (v - w) / m: the wind adds K w / m.
    k = np.array([P.kftx_nspm, P.kfty_nspm, P.kftz_nspm])
    np.testing.assert_allclose(windy[9:12] - still[9:12], k * (5.0, -3.0, 1.0) / P.mass_kg,
                               rtol=1e-9)
    # Moving with the air: no drag at all (the hover thrust balances gravity).
    np.testing.assert_allclose(along[9:12], 0.0, atol=1e-12)
    # A steady wind in the Disturbance pushes a vehicle downwind.
    x0 = initial_state((0.0, 0.0, 10.0))
    dist = Disturbance(wind_enu_mps=(10.0, 0.0, 0.0)).as_array()
    w = new_work()
    for j in range(1000):
        rk4_step(x0, om, j * 1e-3, 1e-3, pa, dist, w)
    assert x0[9] > 0 and x0[9] == pytest.approx(10.0 * P.kftx_nspm / P.mass_kg, rel=0.01)


def test_disturbance_wind_is_checked() -> None:
    with pytest.raises(ValueError, match="wind_enu_mps"):
        Disturbance(wind_enu_mps=(1.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="wind_enu_mps"):
        Disturbance(wind_enu_mps=(1.0, 2.0))  # type: ignore[arg-type]


def _series(prof: WindProfile, seed: int, n: int, index: int = 0) -> np.ndarray:
    wp = prof.as_array(DT)
    ws, rng = new_wind_state(wp, seed, index)
    out = np.zeros((n, 3))
    wind_series(wp, ws, rng, out)
    return out


def _components(prof: WindProfile, out: np.ndarray) -> tuple[np.ndarray, ...]:
    e, n = prof.mean_enu_mps[0], prof.mean_enu_mps[1]
    c, s = (e / math.hypot(e, n), n / math.hypot(e, n)) if math.hypot(e, n) else (1.0, 0.0)
    d = out - np.array(prof.mean_enu_mps)
    return d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c, d[:, 2]


def _autocorr(z: np.ndarray, lag: int) -> float:
    return float(np.dot(z[:-lag], z[lag:]) / np.dot(z, z))


def test_dryden_intensity_and_spectrum() -> None:
    """Over 4 x 4000 s: each component's sigma within 6 % of MIL-F-8785C's (the estimate's
    own spread is about 1.5 %), and the autocorrelation at one time constant T = L/V within
    0.04 of the Dryden forms exp(-1) (longitudinal) and (1 - 1/2) exp(-1) (lateral, vertical)."""
    prof = WindProfile((3.0, 4.0, 0.0), "moderate", altitude_m=5.0)
    (su, sv, sw), (lu, lv, lw) = prof.intensities_and_scales()
    assert sw == pytest.approx(0.1 * 30.0 * KT_MPS)
    assert su == pytest.approx(sw / (0.177 + 0.000823 * 5.0 / 0.3048) ** 0.4)
    v_air = prof.airspeed_mps()
    assert v_air == pytest.approx(5.0)
    comps: list[list[np.ndarray]] = [[], [], []]
    for seed in range(4):
        for i, z in enumerate(_components(prof, _series(prof, seed, 2_000_000))):
            comps[i].append(z)
    for z_list, sigma, scale, r_at_t in ((comps[0], su, lu, math.exp(-1.0)),
                                        (comps[1], sv, lv, 0.5 * math.exp(-1.0)),
                                        (comps[2], sw, lw, 0.5 * math.exp(-1.0))):
        std = math.sqrt(np.mean([np.mean(z * z) for z in z_list]))
        assert std == pytest.approx(sigma, rel=0.06)
        lag = int(round(scale / v_air / DT))
        r = np.mean([_autocorr(z, lag) for z in z_list])
        assert r == pytest.approx(r_at_t, abs=0.04)


def test_turbulence_is_seeded_and_off_is_the_mean() -> None:
    prof = WindProfile((1.0, 0.0, 0.0), "light")
    a, b = _series(prof, 7, 5000), _series(prof, 7, 5000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _series(prof, 8, 5000))
    assert not np.array_equal(a, _series(prof, 7, 5000, index=1))
    calm = _series(WindProfile((1.0, -2.0, 0.5)), 7, 100)
    assert np.array_equal(calm, np.tile([1.0, -2.0, 0.5], (100, 1)))
    assert WindProfile(turbulence=0.5).sigma_w_mps == 0.5
    assert WindProfile(turbulence="severe").sigma_w_mps == pytest.approx(0.1 * 45 * KT_MPS)
    assert prof.as_array(DT)[WP_MEAN] == 1.0


def test_a_batch_of_wind_states_is_candidate_i_of_the_seed_in_row_i() -> None:
    wp = WindProfile((1.0, 0.5, 0.0), "moderate").as_array(DT)
    ws_n, rng_n = new_wind_states(wp, 7, 3)
    for i in range(3):
        ws, rng = new_wind_state(wp, 7, i)
        assert np.array_equal(ws_n[i], ws) and np.array_equal(rng_n[i], rng)
    assert not np.array_equal(ws_n[0], ws_n[1])


@pytest.mark.parametrize("kwargs, match", [
    ({"turbulence": "gale"}, "turbulence"),
    ({"turbulence": -1.0}, "sigma_w"),
    ({"mean_enu_mps": (1.0, math.inf, 0.0)}, "mean_enu_mps"),
    ({"altitude_m": 0.0}, "altitude_m"),
    ({"airspeed_floor_mps": -1.0}, "airspeed_floor_mps"),
])
def test_bad_wind_profiles_are_refused(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        WindProfile(**kwargs)  # type: ignore[arg-type]
