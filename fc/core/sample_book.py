"""What the FC keeps of each sample around its filter (fc.vehicle.estimation): when each
sensor's data last came and which have ever come, since when the IMU has said the vehicle is
at rest, the filter's test ratios low-passed and its convergence latched. One compiled call
per sample (issue 23) after the filter's (fc.core.estimator.estimator_update, which reads
the sample and leaves it as it was), in place of the Python that did it (no fastmath: the
same numbers to the bit, tests/unit/test_sample_book.py). One difference: the rest test
squares by products, where the Python's ``** 2`` called libm's pow, which is a last bit off
the product for about one value in 1200; only the norms' comparison with the thresholds
is kept, and it is the same but within a bit of a threshold.

The book is a float64 array of N_BOOK (B_* below). Units: sim s, the test ratios' own.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common import measurements as ms
from common.hil_sensors import gps_values_taken, sensor_values_taken
from common.jit import exact_kernel
from fc.core import ekf_math as em
from fc.core.estimator import estimator_update

FloatArray = npt.NDArray[np.float64]

# The sensors by their sample bits (common.measurements UPD_*), in the order of B_LAST_S.
SENSOR_BITS = (ms.UPD_IMU, ms.UPD_MAG, ms.UPD_BARO, ms.UPD_GPS)
B_LAST_S = 0  # 4 (SENSOR_BITS' order): sim s of each sensor's last data; -1: none came yet
B_SEEN = B_LAST_S + len(SENSOR_BITS)  # the UPD_* bits of the sensors whose data has come
B_REST_SINCE_S = B_SEEN + 1  # sim s since the IMU has said at rest; NaN: not at rest
B_CONVERGED = B_REST_SINCE_S + 1  # 1 once ES_CONVERGED was seen since the filter started
B_RATIO_T_S = B_CONVERGED + 1  # sim s of the last sample low-passed into the ratios; NaN: none
B_RATIO_LP = B_RATIO_T_S + 1  # RATIOS' test ratios, low-passed
RATIOS = (em.TR_VEL, em.TR_POS_H, em.TR_POS_V, em.TR_MAG)
N_BOOK = B_RATIO_LP + len(RATIOS)
# A test ratio that is not finite is low-passed as this: a failed fusion, far past any gate.
NOT_FINITE_RATIO = 1e9

# The constants the book is kept with (fc.vehicle.estimation's), by slot: book_constants.
C_REST_GYRO_RADPS, C_REST_ACCEL_MPS2, C_GRAVITY_MPS2, C_RATIO_TAU_S = 0, 1, 2, 3
N_CONST = 4


def book_constants(rest_gyro_radps: float, rest_accel_mps2: float, gravity_mps2: float,
                   ratio_tau_s: float) -> FloatArray:
    """:func:`book_sample`'s constants: at rest below ``rest_gyro_radps`` of body rate and
    within ``rest_accel_mps2`` of ``gravity_mps2``; the ratios low-passed over
    ``ratio_tau_s``."""
    c = np.empty(N_CONST)
    c[C_REST_GYRO_RADPS], c[C_REST_ACCEL_MPS2] = rest_gyro_radps, rest_accel_mps2
    c[C_GRAVITY_MPS2], c[C_RATIO_TAU_S] = gravity_mps2, ratio_tau_s
    return c


def new_book() -> FloatArray:
    book = np.zeros(N_BOOK)
    book[B_LAST_S:B_LAST_S + len(SENSOR_BITS)] = -1.0
    book[B_REST_SINCE_S] = math.nan
    book[B_RATIO_T_S] = math.nan
    return book


def restart_book(book: FloatArray) -> None:
    """A new filter: its ratios and convergence start again (the sensors' times stay)."""
    book[B_RATIO_LP:B_RATIO_LP + len(RATIOS)] = 0.0
    book[B_CONVERGED] = 0.0


@exact_kernel
def book_sample(meas: FloatArray, est: FloatArray, book: FloatArray,
                const: FloatArray) -> None:
    """Keep sample ``meas`` (common.measurements) and the filter's state ``est`` after it in
    ``book``."""
    flags = int(meas[ms.M_UPDATED])
    t_s = meas[ms.M_T_S]
    for j in range(len(SENSOR_BITS)):
        bits = SENSOR_BITS[j]
        if flags & bits == bits:
            book[B_LAST_S + j] = t_s
            book[B_SEEN] = float(int(book[B_SEEN]) | bits)
    if flags & ms.UPD_IMU == ms.UPD_IMU:
        _track_rest(meas, t_s, book, const)
    latch_convergence(est, book)
    _filter_ratios(est, t_s, book, const[C_RATIO_TAU_S])


# What :func:`estimate_step` did with a step.
SAMPLE_REFUSED = -1  # a time stamp no plant sends: nothing changed
SAMPLE_TAKEN = 0
FIX_REFUSED = 1  # the sample was taken and the filter ran; the step's fix could not be placed


@exact_kernel
def estimate_step(v: FloatArray, at: int, gps_at: int, geo: FloatArray, meas: FloatArray,
                  est: FloatArray, cfg: FloatArray, x12: FloatArray, book: FloatArray,
                  const: FloatArray) -> int:
    """One step's HIL_SENSOR field values (``v[at:]``, wire order) taken into sample
    ``meas``, then its HIL_GPS fix if ``gps_at`` >= 0 (``v[gps_at:]``, placed by ``geo``:
    common.hil_sensors.gps_values_taken), the filter run on it
    (fc.core.estimator.estimator_update, into ``x12``) and the sample kept in ``book``:
    what fc.vehicle.estimation does with a step of our plant, in one call. SAMPLE_*,
    FIX_REFUSED."""
    if not sensor_values_taken(v, at, meas):
        return SAMPLE_REFUSED
    fix_refused = gps_at >= 0 and not gps_values_taken(v, gps_at, meas, geo)
    estimator_update(est, meas, cfg, x12)
    book_sample(meas, est, book, const)
    return FIX_REFUSED if fix_refused else SAMPLE_TAKEN


@exact_kernel
def _track_rest(meas: FloatArray, t_s: float, book: FloatArray, const: FloatArray) -> None:
    gx, gy, gz = meas[ms.M_GYRO], meas[ms.M_GYRO + 1], meas[ms.M_GYRO + 2]
    ax, ay, az = meas[ms.M_ACCEL], meas[ms.M_ACCEL + 1], meas[ms.M_ACCEL + 2]
    w = math.sqrt(gx * gx + gy * gy + gz * gz)
    f = math.sqrt(ax * ax + ay * ay + az * az)
    still = w < const[C_REST_GYRO_RADPS] and \
        abs(f - const[C_GRAVITY_MPS2]) < const[C_REST_ACCEL_MPS2]
    if not still:
        book[B_REST_SINCE_S] = math.nan
    elif math.isnan(book[B_REST_SINCE_S]):
        book[B_REST_SINCE_S] = t_s


@exact_kernel
def latch_convergence(est: FloatArray, book: FloatArray) -> None:
    """ES_CONVERGED latched until the filter starts again (fc.vehicle.estimation.converged)."""
    if not est[em.ES_INIT] > 0.5:
        book[B_CONVERGED] = 0.0
    elif est[em.ES_CONVERGED] > 0.5:
        book[B_CONVERGED] = 1.0


@exact_kernel
def _filter_ratios(est: FloatArray, t_s: float, book: FloatArray, tau_s: float) -> None:
    dt = t_s - book[B_RATIO_T_S]
    book[B_RATIO_T_S] = t_s
    if not 0.0 < dt < 1.0:
        return
    a = dt / (tau_s + dt)
    for i in range(len(RATIOS)):
        r = est[em.ES_TEST_RATIO + RATIOS[i]]
        lp = book[B_RATIO_LP + i]
        book[B_RATIO_LP + i] = lp + a * ((r if math.isfinite(r) else NOT_FINITE_RATIO) - lp)
