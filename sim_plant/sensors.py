"""The plant's sensor models: IMU, magnetometer, barometer and GPS sampled from the true state.

One compiled kernel, :func:`sensors_sample`, fills a sample of the common.measurements
layout from the true state (sim_plant.params ``X_*``: ENU world, Euler ZYX, Euler rates),
the true linear acceleration (:func:`true_acceleration`), the sim time and the home
altitude. The plant process calls it once per state step (500 Hz by default), the offline
rollouts once per step per candidate inside ``prange``: it allocates nothing and draws
from the caller's generator state (sim_plant.rng), so the same seed gives the same samples
in both. Profiles, their noise models and where their numbers come from: sim_plant.
sensor_profile (re-exported here).

- IMU, every sample: gyro = body rates (FLU) from the Euler rates by eq (6) with c(theta)
  restored, as the dynamics form them, + turn-on bias + Gauss-Markov bias + white noise;
  accelerometer = specific force R^T (a - g), R body-to-ENU (ZYX), g = (0, 0, -g), + biases
  + noise. Then clipped to the range and rounded to the quantisation step.
- Magnetometer at ``mag_rate_hz``: the Earth's field at home rotated into FLU, + biases +
  noise.
- Barometer at ``baro_rate_hz``: ISA (troposphere: T = 288.15 K - 0.0065 K/m h, p = 101325 Pa
  (T/288.15)^5.25588) at h = home altitude + z; + a random-walk drift + white noise (Pa);
  the pressure altitude is h minus the pressure error over rho g (rho = p / (R T)), the
  first-order inverse of the ISA law that PX4's Gazebo barometer plugin also uses, exact
  when there is no error; temperature ISA.
- GPS at ``gps_rate_hz``: position ENU + correlated error + white noise, velocity + noise,
  fix type, satellites, eph/epv; held in a ring buffer and delivered ``gps_latency_s`` later
  with the time it was valid (``M_GPS_T_S``).

Schedules count whole samples from the first (all sensors sample at sample 0; a GPS fix is
delivered at sample latency/dt), so they are deterministic. ``M_UPDATED`` has UPD_IMU at
every sample and UPD_MAG, UPD_BARO, UPD_GPS at the samples where those are new; the other
parts of ``meas`` keep their last values.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common import measurements as ms
from common.airframe import P_B, P_G, P_M, P_OMEGA_MAX, P_TAU_MOTOR
from common.jit import inline_kernel, noalloc_kernel
from common.state_layout import (
    N_STATE,
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_PHI,
    X_PSI,
    X_THETA,
    X_X,
    X_Y,
    X_Z,
)
from sim_plant.dynamics import derivatives_in_wind, disturbance
from sim_plant.params import D_WIND
from sim_plant.rng import STREAM_SENSORS, normal_pair, seeded_state, seeded_states
from sim_plant.sensor_profile import (
    DEFAULT_SAMPLE_RATE_HZ,
    GPS_RING,
    N_SP,
    PROFILES,
    SP_ACC_BIAS0_SIGMA,
    SP_ACC_PHI,
    SP_ACC_QUANT,
    SP_ACC_RANGE,
    SP_ACC_SIGMA_BD,
    SP_ACC_SIGMA_D,
    SP_BARO_DRIFT_SD_PA,
    SP_BARO_EVERY,
    SP_BARO_SIGMA_PA,
    SP_DT_S,
    SP_G_MPS2,
    SP_GPS_EPH,
    SP_GPS_EPV,
    SP_GPS_EVERY,
    SP_GPS_FIX,
    SP_GPS_GM_PHI,
    SP_GPS_GM_SD_H,
    SP_GPS_GM_SD_V,
    SP_GPS_GM_SIGMA_H,
    SP_GPS_GM_SIGMA_V,
    SP_GPS_LATENCY_N,
    SP_GPS_SATS,
    SP_GPS_VEL_H,
    SP_GPS_VEL_V,
    SP_GPS_WHITE_H,
    SP_GPS_WHITE_V,
    SP_GYRO_BIAS0_SIGMA,
    SP_GYRO_PHI,
    SP_GYRO_QUANT,
    SP_GYRO_RANGE,
    SP_GYRO_SIGMA_BD,
    SP_GYRO_SIGMA_D,
    SP_MAG_BIAS0_SIGMA,
    SP_MAG_EVERY,
    SP_MAG_FIELD,
    SP_MAG_PHI,
    SP_MAG_SIGMA_BD,
    SP_MAG_SIGMA_D,
    SensorProfile,
    load_profile,
)

__all__ = ["PROFILES", "SensorProfile", "load_profile", "new_sensor_state",
           "new_sensor_states", "sensors_sample", "true_acceleration", "new_accel_scratch",
           "N_SP", "N_SSTATE", "DEFAULT_SAMPLE_RATE_HZ"]

FloatArray = npt.NDArray[np.float64]
U64Array = npt.NDArray[np.uint64]

# The sensor state array.
SS_K = 0  # samples taken so far
SS_NEXT_MAG, SS_NEXT_BARO, SS_NEXT_GPS = 1, 2, 3  # sample index of the next mag/baro/GPS sample
SS_GYRO_BIAS0, SS_GYRO_BIAS = 4, 7  # 3 each: turn-on bias, Gauss-Markov bias (rad/s)
SS_ACC_BIAS0, SS_ACC_BIAS = 10, 13  # 3 each (m/s^2)
SS_MAG_BIAS0, SS_MAG_BIAS = 16, 19  # 3 each (gauss)
SS_BARO_DRIFT_PA = 22
SS_GPS_ERR = 23  # 3: correlated position error (m, ENU)
SS_GPS_HEAD, SS_GPS_COUNT = 26, 27  # ring buffer of fixes waiting for their latency
SS_GPS_RING = 28
GPS_ENTRY = 8  # due sample, valid time, position 3, velocity 3
N_SSTATE = SS_GPS_RING + GPS_RING * GPS_ENTRY

# ISA troposphere (ICAO Doc 7488).
ISA_T0_K, ISA_P0_PA, ISA_LAPSE_KPM, ISA_G0_MPS2, ISA_R_JPKGK = 288.15, 101325.0, 0.0065, \
    9.80665, 287.05287
ISA_EXP = ISA_G0_MPS2 / (ISA_R_JPKGK * ISA_LAPSE_KPM)


@inline_kernel
def _shape(v, rng_max, quant):  # type: ignore[no-untyped-def]
    """Clip to +-range, then round to the quantisation step (none when 0)."""
    if v > rng_max:
        v = rng_max
    elif v < -rng_max:
        v = -rng_max
    if quant > 0.0:
        v = math.floor(v / quant + 0.5) * quant
    return v


@inline_kernel
def _walk3(ss, at, phi, sd, rng):  # type: ignore[no-untyped-def]
    """Advance three Gauss-Markov biases ss[at:at+3] by one step (b <- phi b + sd n)."""
    if sd > 0.0:
        n0, n1 = normal_pair(rng)
        n2, _ = normal_pair(rng)
        ss[at] = phi * ss[at] + sd * n0
        ss[at + 1] = phi * ss[at + 1] + sd * n1
        ss[at + 2] = phi * ss[at + 2] + sd * n2


@noalloc_kernel
def sensors_sample(x, accel_enu_mps2, t_s, home_alt_m, prof, ss, rng, meas):  # type: ignore[no-untyped-def]
    """Take one sample at sim time ``t_s`` of the true state ``x`` (N_STATE) with true linear
    acceleration ``accel_enu_mps2`` (3, ENU), home at ``home_alt_m`` m AMSL, into ``meas``
    (common.measurements); ``prof`` from SensorProfile.as_array, ``ss``/``rng`` from
    new_sensor_state, both advanced."""
    k = ss[SS_K]
    ss[SS_K] = k + 1.0
    flags = ms.UPD_IMU
    sphi, cphi = math.sin(x[X_PHI]), math.cos(x[X_PHI])
    sth, cth = math.sin(x[X_THETA]), math.cos(x[X_THETA])
    spsi, cpsi = math.sin(x[X_PSI]), math.cos(x[X_PSI])
    # R (body FLU -> ENU) = Rz(psi) Ry(theta) Rx(phi); a body vector is R^T v.
    r00, r01, r02 = cpsi * cth, cpsi * sth * sphi - spsi * cphi, cpsi * sth * cphi + spsi * sphi
    r10, r11, r12 = spsi * cth, spsi * sth * sphi + cpsi * cphi, spsi * sth * cphi - cpsi * sphi
    r20, r21, r22 = -sth, cth * sphi, cth * cphi
    dphi, dtheta, dpsi = x[X_DPHI], x[X_DTHETA], x[X_DPSI]
    rate0 = dphi - dpsi * sth  # eq (6), c(theta) restored
    rate1 = dtheta * cphi + dpsi * sphi * cth
    rate2 = -dtheta * sphi + dpsi * cphi * cth
    fe = accel_enu_mps2[0]
    fn = accel_enu_mps2[1]
    fu = accel_enu_mps2[2] + prof[SP_G_MPS2]
    f0 = r00 * fe + r10 * fn + r20 * fu
    f1 = r01 * fe + r11 * fn + r21 * fu
    f2 = r02 * fe + r12 * fn + r22 * fu

    _walk3(ss, SS_GYRO_BIAS, prof[SP_GYRO_PHI], prof[SP_GYRO_SIGMA_BD], rng)
    _walk3(ss, SS_ACC_BIAS, prof[SP_ACC_PHI], prof[SP_ACC_SIGMA_BD], rng)
    sg, sa = prof[SP_GYRO_SIGMA_D], prof[SP_ACC_SIGMA_D]
    g0 = g1 = g2 = a0 = a1 = a2 = 0.0
    if sg > 0.0:
        g0, g1 = normal_pair(rng)
        g2, a0 = normal_pair(rng)
        g0, g1, g2 = sg * g0, sg * g1, sg * g2
        a0 = sa * a0
        if sa > 0.0:
            a1, a2 = normal_pair(rng)
            a1, a2 = sa * a1, sa * a2
    elif sa > 0.0:
        a0, a1 = normal_pair(rng)
        a2, _ = normal_pair(rng)
        a0, a1, a2 = sa * a0, sa * a1, sa * a2
    gr, gq = prof[SP_GYRO_RANGE], prof[SP_GYRO_QUANT]
    meas[ms.M_GYRO] = _shape(rate0 + ss[SS_GYRO_BIAS0] + ss[SS_GYRO_BIAS] + g0, gr, gq)
    meas[ms.M_GYRO + 1] = _shape(rate1 + ss[SS_GYRO_BIAS0 + 1] + ss[SS_GYRO_BIAS + 1] + g1, gr, gq)
    meas[ms.M_GYRO + 2] = _shape(rate2 + ss[SS_GYRO_BIAS0 + 2] + ss[SS_GYRO_BIAS + 2] + g2, gr, gq)
    ar, aq = prof[SP_ACC_RANGE], prof[SP_ACC_QUANT]
    meas[ms.M_ACCEL] = _shape(f0 + ss[SS_ACC_BIAS0] + ss[SS_ACC_BIAS] + a0, ar, aq)
    meas[ms.M_ACCEL + 1] = _shape(f1 + ss[SS_ACC_BIAS0 + 1] + ss[SS_ACC_BIAS + 1] + a1, ar, aq)
    meas[ms.M_ACCEL + 2] = _shape(f2 + ss[SS_ACC_BIAS0 + 2] + ss[SS_ACC_BIAS + 2] + a2, ar, aq)
    meas[ms.M_T_S] = t_s

    if k >= ss[SS_NEXT_MAG]:
        ss[SS_NEXT_MAG] += prof[SP_MAG_EVERY]
        flags |= ms.UPD_MAG
        _walk3(ss, SS_MAG_BIAS, prof[SP_MAG_PHI], prof[SP_MAG_SIGMA_BD], rng)
        be, bn, bu = prof[SP_MAG_FIELD], prof[SP_MAG_FIELD + 1], prof[SP_MAG_FIELD + 2]
        sm = prof[SP_MAG_SIGMA_D]
        m0 = m1 = m2 = 0.0
        if sm > 0.0:
            m0, m1 = normal_pair(rng)
            m2, _ = normal_pair(rng)
        meas[ms.M_MAG] = (r00 * be + r10 * bn + r20 * bu + ss[SS_MAG_BIAS0] + ss[SS_MAG_BIAS]
                          + sm * m0)
        meas[ms.M_MAG + 1] = (r01 * be + r11 * bn + r21 * bu + ss[SS_MAG_BIAS0 + 1]
                              + ss[SS_MAG_BIAS + 1] + sm * m1)
        meas[ms.M_MAG + 2] = (r02 * be + r12 * bn + r22 * bu + ss[SS_MAG_BIAS0 + 2]
                              + ss[SS_MAG_BIAS + 2] + sm * m2)

    if k >= ss[SS_NEXT_BARO]:
        ss[SS_NEXT_BARO] += prof[SP_BARO_EVERY]
        flags |= ms.UPD_BARO
        h = home_alt_m + x[X_Z]
        temp_k = ISA_T0_K - ISA_LAPSE_KPM * h
        p_pa = ISA_P0_PA * (temp_k / ISA_T0_K) ** ISA_EXP
        sd, sb = prof[SP_BARO_DRIFT_SD_PA], prof[SP_BARO_SIGMA_PA]
        if sd > 0.0 or sb > 0.0:
            n0, n1 = normal_pair(rng)
            ss[SS_BARO_DRIFT_PA] += sd * n0
            dp = ss[SS_BARO_DRIFT_PA] + sb * n1
        else:
            dp = ss[SS_BARO_DRIFT_PA]
        meas[ms.M_BARO_PRESS_HPA] = (p_pa + dp) * 0.01
        meas[ms.M_BARO_ALT_M] = h - dp * ISA_R_JPKGK * temp_k / (p_pa * ISA_G0_MPS2)
        meas[ms.M_TEMP_C] = temp_k - 273.15

    if k >= ss[SS_NEXT_GPS]:
        ss[SS_NEXT_GPS] += prof[SP_GPS_EVERY]
        _gps_fix(x, k, t_s, prof, ss, rng)
    count = ss[SS_GPS_COUNT]
    if count > 0.0:
        at = SS_GPS_RING + int(ss[SS_GPS_HEAD]) * GPS_ENTRY
        if ss[at] <= k:
            flags |= ms.UPD_GPS
            meas[ms.M_GPS_T_S] = ss[at + 1]
            for i in range(3):
                meas[ms.M_GPS_POS + i] = ss[at + 2 + i]
                meas[ms.M_GPS_VEL + i] = ss[at + 5 + i]
            meas[ms.M_GPS_FIX] = prof[SP_GPS_FIX]
            meas[ms.M_GPS_SATS] = prof[SP_GPS_SATS]
            meas[ms.M_GPS_EPH_M] = prof[SP_GPS_EPH]
            meas[ms.M_GPS_EPV_M] = prof[SP_GPS_EPV]
            ss[SS_GPS_HEAD] = (ss[SS_GPS_HEAD] + 1.0) % GPS_RING
            ss[SS_GPS_COUNT] = count - 1.0
    meas[ms.M_UPDATED] = flags


@inline_kernel
def _gps_fix(x, k, t_s, prof, ss, rng):  # type: ignore[no-untyped-def]
    """Form the fix valid now and queue it for delivery ``SP_GPS_LATENCY_N`` samples later."""
    phi = prof[SP_GPS_GM_PHI]
    sdh, sdv = prof[SP_GPS_GM_SD_H], prof[SP_GPS_GM_SD_V]
    wh, wv = prof[SP_GPS_WHITE_H], prof[SP_GPS_WHITE_V]
    vh, vv = prof[SP_GPS_VEL_H], prof[SP_GPS_VEL_V]
    if ss[SS_GPS_COUNT] >= GPS_RING:  # never with a checked profile: drop the oldest
        ss[SS_GPS_HEAD] = (ss[SS_GPS_HEAD] + 1.0) % GPS_RING
        ss[SS_GPS_COUNT] -= 1.0
    at = SS_GPS_RING + int((ss[SS_GPS_HEAD] + ss[SS_GPS_COUNT]) % GPS_RING) * GPS_ENTRY
    ss[at] = k + prof[SP_GPS_LATENCY_N]
    ss[at + 1] = t_s
    if sdh > 0.0 or sdv > 0.0:
        n0, n1 = normal_pair(rng)
        n2, _ = normal_pair(rng)
        ss[SS_GPS_ERR] = phi * ss[SS_GPS_ERR] + sdh * n0
        ss[SS_GPS_ERR + 1] = phi * ss[SS_GPS_ERR + 1] + sdh * n1
        ss[SS_GPS_ERR + 2] = phi * ss[SS_GPS_ERR + 2] + sdv * n2
    w0 = w1 = w2 = 0.0
    if wh > 0.0 or wv > 0.0:
        w0, w1 = normal_pair(rng)
        w2, _ = normal_pair(rng)
    ss[at + 2] = x[X_X] + ss[SS_GPS_ERR] + wh * w0
    ss[at + 3] = x[X_Y] + ss[SS_GPS_ERR + 1] + wh * w1
    ss[at + 4] = x[X_Z] + ss[SS_GPS_ERR + 2] + wv * w2
    v0 = v1 = v2 = 0.0
    if vh > 0.0 or vv > 0.0:
        v0, v1 = normal_pair(rng)
        v2, _ = normal_pair(rng)
    ss[at + 5] = x[X_DX] + vh * v0
    ss[at + 6] = x[X_DY] + vh * v1
    ss[at + 7] = x[X_DZ] + vv * v2
    ss[SS_GPS_COUNT] += 1.0


@noalloc_kernel
def _init_state(prof, ss, rng):  # type: ignore[no-untyped-def]
    """Turn-on biases and the GPS error from their distributions; schedules from sample 0."""
    for i in range(N_SSTATE):
        ss[i] = 0.0
    for i in range(3):
        n0, n1 = normal_pair(rng)
        n2, n3 = normal_pair(rng)
        ss[SS_GYRO_BIAS0 + i] = prof[SP_GYRO_BIAS0_SIGMA] * n0
        ss[SS_ACC_BIAS0 + i] = prof[SP_ACC_BIAS0_SIGMA] * n1
        ss[SS_MAG_BIAS0 + i] = prof[SP_MAG_BIAS0_SIGMA] * n2
        ss[SS_GPS_ERR + i] = (prof[SP_GPS_GM_SIGMA_V] if i == 2 else prof[SP_GPS_GM_SIGMA_H]) * n3


def new_sensor_state(prof: FloatArray, seed: int, index: int = 0) -> tuple[FloatArray, U64Array]:
    """(sstate, rng) for ``prof`` (SensorProfile.as_array): the sensors of candidate ``index``
    of seed ``seed`` (0: a single vehicle; sim_plant.rng)."""
    if prof.shape != (N_SP,):
        raise ValueError(f"sensor profile array: shape {prof.shape}, expected ({N_SP},)")
    return seeded_state(_init_state, prof, N_SSTATE, seed, STREAM_SENSORS, index)


def new_sensor_states(prof: FloatArray, seed: int, n: int) -> tuple[FloatArray, U64Array]:
    """(n, N_SSTATE) and (n, N_RNG): candidate i as ``new_sensor_state(prof, seed, i)``."""
    return seeded_states(_init_state, prof, N_SSTATE, seed, STREAM_SENSORS, n)


def sample_period_s(prof: FloatArray) -> float:
    return float(prof[SP_DT_S])


def new_accel_scratch() -> FloatArray:
    """Scratch space for :func:`true_acceleration`."""
    return np.zeros(N_STATE + 6, dtype=np.float64)


@noalloc_kernel
def true_acceleration(x, omega_cmd, t_s, p, dist, scratch, out):  # type: ignore[no-untyped-def]
    """The true linear acceleration (m/s^2, ENU) at state ``x`` and time ``t_s`` into ``out``:
    eqs (13)-(15) by sim_plant.dynamics with the disturbance and wind of ``dist``, and the
    ground's reaction as sim_plant.dynamics' ground contact has it (resting: no
    acceleration; on the ground pushed down: no downward acceleration). ``scratch``: from
    new_accel_scratch."""
    dx = scratch[0:N_STATE]
    d6 = scratch[N_STATE:N_STATE + 6]
    disturbance(t_s, dist, d6)
    derivatives_in_wind(x, omega_cmd, d6, dist[D_WIND], dist[D_WIND + 1], dist[D_WIND + 2], p,
                        dx)
    out[0], out[1], out[2] = dx[X_DX], dx[X_DY], dx[X_DZ]  # the velocity's derivative
    if x[X_Z] > 0.0:
        return
    lag = p[P_TAU_MOTOR] > 0.0
    wmax = p[P_OMEGA_MAX]
    thrust = 0.0
    for i in range(4):
        w = x[12 + i] if lag else omega_cmd[i]
        w = 0.0 if w < 0.0 else (wmax if w > wmax else w)
        thrust += p[P_B] * w * w
    if thrust * math.cos(x[X_PHI]) * math.cos(x[X_THETA]) <= p[P_M] * p[P_G]:
        out[0], out[1], out[2] = 0.0, 0.0, 0.0
    elif out[2] < 0.0:
        out[2] = 0.0
