"""fc.core.sample_book against the Python it replaced (fc.vehicle.estimation before issue 23's
compiled bookkeeping, kept here as the reference): over long random runs of samples (every
subset of sensors, time steps of 0, back in time and past a second, rates and forces either
side of the rest thresholds, test ratios NaN and inf, the filter starting and converging,
restarts) every booked number is the same to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common import measurements as ms
from common.frames import Home, LocalTangentPlane
from fc.core import estimator as ekf
from fc.core import sample_book as sb
from fc.vehicle import estimation as est_mod
from fc.vehicle.params import ParamRegistry

_BITS = (ms.UPD_IMU, ms.UPD_MAG, ms.UPD_BARO, ms.UPD_GPS)


class _Reference:
    """The bookkeeping as fc.vehicle.estimation kept it in Python."""

    def __init__(self) -> None:
        self.last_s = {b: -1.0 for b in _BITS}
        self.seen = 0
        self.ratio_lp = [0.0] * len(sb.RATIOS)
        self.ratio_t_s = math.nan
        self.rest_since_s: float | None = None
        self.converged_once = False

    def step(self, meas: np.ndarray, est: np.ndarray) -> None:
        flags = int(meas[ms.M_UPDATED])
        if flags & (ms.UPD_IMU | ms.UPD_MAG | ms.UPD_BARO | ms.UPD_GPS):
            t_s = float(meas[ms.M_T_S])
            for bits in _BITS:
                if flags & bits == bits:
                    self.last_s[bits] = t_s
                    self.seen |= bits
            if flags & ms.UPD_IMU == ms.UPD_IMU:
                self._track_rest(meas, t_s)
        if not est[ekf.ES_INIT] > 0.5:
            self.converged_once = False
        elif est[ekf.ES_CONVERGED] > 0.5:
            self.converged_once = True
        self._filter_ratios(est, float(meas[ms.M_T_S]))

    def _track_rest(self, meas: np.ndarray, t_s: float) -> None:
        m = meas.tolist()
        gx, gy, gz = m[ms.M_GYRO:ms.M_GYRO + 3]
        ax, ay, az = m[ms.M_ACCEL:ms.M_ACCEL + 3]
        w = math.sqrt(gx ** 2 + gy ** 2 + gz ** 2)
        f = math.sqrt(ax ** 2 + ay ** 2 + az ** 2)
        still = w < est_mod.REST_GYRO_RADPS and \
            abs(f - est_mod.GRAVITY_MPS2) < est_mod.REST_ACCEL_MPS2
        if not still:
            self.rest_since_s = None
        elif self.rest_since_s is None:
            self.rest_since_s = t_s

    def _filter_ratios(self, est: np.ndarray, t_s: float) -> None:
        dt = t_s - self.ratio_t_s
        self.ratio_t_s = t_s
        if not 0.0 < dt < 1.0:
            return
        a = dt / (est_mod.TEST_RATIO_TAU_S + dt)
        ratios = est[ekf.ES_TEST_RATIO:ekf.ES_TEST_RATIO + max(sb.RATIOS) + 1].tolist()
        for i, index in enumerate(sb.RATIOS):
            r = ratios[index]
            self.ratio_lp[i] += a * ((r if math.isfinite(r) else 1e9) - self.ratio_lp[i])

    def restart(self) -> None:
        self.ratio_lp = [0.0] * len(sb.RATIOS)
        self.converged_once = False


def _same(ref: _Reference, book: np.ndarray) -> None:
    for j, bits in enumerate(_BITS):
        assert ref.last_s[bits] == book[sb.B_LAST_S + j]
    assert ref.seen == int(book[sb.B_SEEN])
    since = book[sb.B_REST_SINCE_S]
    assert (ref.rest_since_s is None and math.isnan(since)) or ref.rest_since_s == since
    assert ref.converged_once == (book[sb.B_CONVERGED] > 0.5)
    assert ref.ratio_lp == book[sb.B_RATIO_LP:sb.B_RATIO_LP + len(sb.RATIOS)].tolist()


def _sample(rng: np.random.Generator, t_s: float, meas: np.ndarray, est: np.ndarray) -> None:
    flags = 0
    for bits in _BITS:
        if rng.random() < 0.6:
            flags |= bits
    meas[ms.M_UPDATED] = float(flags)
    meas[ms.M_T_S] = t_s
    # Rates and forces either side of the thresholds (0.2 rad/s; gravity +- 1 m/s^2).
    gyro = rng.normal(size=3)
    meas[ms.M_GYRO:ms.M_GYRO + 3] = gyro / np.linalg.norm(gyro) * rng.uniform(0.0, 0.4)
    acc = rng.normal(size=3)
    meas[ms.M_ACCEL:ms.M_ACCEL + 3] = acc / np.linalg.norm(acc) * rng.uniform(7.5, 12.0)
    ratios = rng.exponential(0.5, size=len(sb.RATIOS))
    ratios[rng.random(len(sb.RATIOS)) < 0.05] = rng.choice([math.nan, math.inf, -math.inf])
    est[ekf.ES_TEST_RATIO + np.array(sb.RATIOS)] = ratios
    est[ekf.ES_INIT] = float(rng.random() < 0.9)
    est[ekf.ES_CONVERGED] = float(rng.random() < 0.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_book_keeps_what_the_python_kept_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    meas, est, book = ms.new_measurement(), ekf.new_estimator_state(), sb.new_book()
    const = sb.book_constants(est_mod.REST_GYRO_RADPS, est_mod.REST_ACCEL_MPS2,
                              est_mod.GRAVITY_MPS2, est_mod.TEST_RATIO_TAU_S)
    ref = _Reference()
    t_s = 0.0
    rest_spells = 0
    for _ in range(20_000):
        t_s += float(rng.choice([0.002, 0.004, 0.0, -0.5, 1.5, 0.02],
                                p=[0.6, 0.2, 0.05, 0.02, 0.03, 0.1]))
        _sample(rng, t_s, meas, est)
        ref.step(meas, est)
        sb.book_sample(meas, est, book, const)
        _same(ref, book)
        rest_spells += ref.rest_since_s is not None
        if rng.random() < 0.001:
            ref.restart()
            sb.restart_book(book)
            _same(ref, book)
    assert 1000 < rest_spells < 19_000  # both sides of the rest thresholds were flown


def test_the_estimation_reads_its_book_as_it_read_its_own_fields() -> None:
    e = est_mod.Estimation(ParamRegistry(None), LocalTangentPlane(Home()))
    assert e.seen == 0 and e.last_s(ms.UPD_GPS) == -1.0 and e.at_rest_s(5.0) == 0.0
    assert math.isinf(e.silent_s(ms.UPD_IMU, 1.0)) and not e.converged()
    for k in range(3):  # a vehicle lying still: IMU samples only
        e.meas[ms.M_T_S] = 1.0 + 0.002 * k
        e.meas[ms.M_UPDATED] = float(ms.UPD_IMU)
        e.meas[ms.M_ACCEL + 2] = est_mod.GRAVITY_MPS2
        e._step()
    assert e.seen == est_mod.GYRO_BIT | est_mod.ACCEL_BIT
    for bits, sys_bit in ((ms.UPD_MAG, est_mod.MAG_BIT), (ms.UPD_BARO, est_mod.BARO_BIT),
                          (ms.UPD_GPS, est_mod.GPS_BIT)):
        seen = e.seen
        e.meas[ms.M_UPDATED] = float(bits)
        e._step()
        assert e.seen == seen | sys_bit and e.last_s(bits) == 1.004
    assert e.last_s(ms.UPD_IMU) == 1.004 and e.silent_s(ms.UPD_IMU, 1.01) == pytest.approx(0.006)
    assert e.at_rest_s(1.5) == 0.5
