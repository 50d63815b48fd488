"""The FC's state estimator: an error-state extended Kalman filter on the IMU, corrected by
GPS, barometer and magnetometer (issue 13). Pure and compiled: the FC process and the
offline rollouts call the same kernel, one call per IMU sample. One cohesive thing: the
filter's state layout, configuration and update logic, which share every offset; its
algebra (covariance prediction, scalar update, quaternions) is fc.core.ekf_math.

Sources. The filter is the error-state EKF of Sola, "Quaternion kinematics for the
error-state Kalman filter" (2017), with the global (world-frame) attitude error of its
section 7; the algebra is in fc.core.ekf_math. PX4's ECL/EKF2 (src/modules/ekf2) gives the
rest: the covariance predicted at a fixed period on the accumulated IMU interval
(EKF2_PREDICT_US), sequential scalar fusion, innovation gates in standard deviations with
its test ratio innov^2 / (gate^2 S), the heading-only magnetometer fusion, the parameter
names of ``EstimatorConfig`` and the reset of a sensor's state after it has been rejected
for too long.

State. Nominal: attitude quaternion q (body FLU -> world ENU, w first), position (ENU m from
home), velocity (ENU m/s), gyro bias (FLU rad/s), accel bias (FLU m/s^2), baro offset (m:
pressure altitude minus height above home). Error state: 16 (fc.core.ekf_math).

Prediction. Every IMU sample integrates the nominal state with the trapezoid of the last
two bias-corrected samples (rotation by the mean body rate, velocity and position by the
mean world acceleration); the covariance is predicted every ``predict_period_s`` on the
accumulated interval with the mean specific force.

GPS delay. Each fix carries the time it was valid (M_GPS_T_S), older than the IMU sample it
arrives with by the receiver's latency. A ring buffer keeps the nominal position and
velocity of every IMU sample of the last ``RING_N`` samples; the innovation is formed
against the buffered state at the fix's time (interpolated between the two samples around
it), and the correction is applied to the present state with the present covariance. The
assumption: the estimation error changes little over the latency, so the error at the
fix's time is the error now (the "innovation on the past state, correction on the present"
scheme, Larsen et al., "Incorporation of time delayed measurements in a discrete-time
Kalman filter", CDC 1998, its simplest form; PX4's EKF2 instead runs the filter on a
delayed horizon and predicts forward with an output observer). The buffer stores each
state minus the corrections made until then and adds the corrections made since on
reading, so a correction counts once for every later fix.

Measurements. GPS position and velocity: six scalars, gated as PX4 does in groups
(horizontal position, vertical position, velocity: a group is fused only if all its
components pass); the noise is max(configured, reported eph/epv) for position. Barometer:
pressure altitude = z + baro offset. Magnetometer: heading only, so a field disturbance
can move only the yaw: the measured field rotated into the world by the estimated attitude
gives the field's horizontal direction, and the innovation is the declination-corrected
magnetic north minus that direction (H = d psi / d theta_world of Euler ZYX yaw).

Bad input. A non-finite or out-of-range part of a sample (accel beyond ``accel_max_mps2``
per axis, gyro beyond ``gyro_max_radps``, a field outside [0.05, 5] gauss or with too
small a horizontal part, a pressure altitude outside [-500, 12000] m, a GPS fix without a
3D fix, non-finite or outside the buffer) is counted as invalid and rejected, and never
reaches the state; an invalid IMU sample is replaced by the last good one (the state
coasts). A gated-out measurement is counted as rejected per sensor; after
``reset_timeout_s`` of continuous rejection the GPS resets position and velocity, the
barometer its offset (PX4's reset after the fusion timeout). A non-finite covariance
resets it to the initial variances (counted); a non-finite nominal state re-initialises.
The covariance diagonal is clamped to [``P_FLOOR``, ``P_CEIL``]. A sample with
HIL_SENSOR's reset bit (UPD_RESET), or timed more than 0.5 s before the previous one, is a
new simulation: the filter starts again from the sensors (counted in ES_N_RESTARTS).

Initialisation (from the first sample with accelerometer and magnetometer): roll and
pitch from the specific force (the vehicle at rest), yaw from the tilt-compensated field,
baro offset from the first baro sample with the height taken as home's; until the first
GPS fix the horizontal position is held by a fake position fusion (PX4's EKF2_NOAID_NOISE)
and the height comes from the barometer only; the first fix sets position and velocity
(and re-aligns the baro offset to its height).

Flags. ``ES_DEAD_RECKONING``: initialised and no GPS fused for ``gps_timeout_s`` (the
filter predicts on; the FC decides the failsafe). ``ES_CONVERGED``: initialised, tilt
1-sigma < 2 deg and yaw 1-sigma < 10 deg, horizontal and vertical position 1-sigma < 2 m,
and a GPS fix fused within the last second. The attitude sigmas are those of the world
frame rotation error (x, y: tilt; z: yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

from common.jit import inline_kernel, noalloc_kernel
from common.measurements import (
    M_ACCEL,
    M_BARO_ALT_M,
    M_GPS_EPH_M,
    M_GPS_EPV_M,
    M_GPS_FIX,
    M_GPS_POS,
    M_GPS_T_S,
    M_GPS_VEL,
    M_GYRO,
    M_MAG,
    M_T_S,
    M_UPDATED,
    UPD_BARO,
    UPD_GPS,
    UPD_MAG,
    UPD_RESET,
)
from fc.core.ekf_math import (
    EBA,
    EBARO,
    EBG,
    EP,
    ETH,
    EV,
    N_ERR,
    cov_predict,
    innovation_variance,
    quat_rotate_body,
    quat_rotate_world,
    rot_from_quat,
    scalar_update,
)

FloatArray = npt.NDArray[np.float64]

# Sensors, for the per-sensor counters and times.
SENSOR_IMU, SENSOR_GPS, SENSOR_BARO, SENSOR_MAG = 0, 1, 2, 3
N_SENSORS = 4
# Test ratios (ESTIMATOR_STATUS's vel_ratio, pos_horiz_ratio, pos_vert_ratio, mag_ratio).
TR_VEL, TR_POS_H, TR_POS_V, TR_MAG = 0, 1, 2, 3

RING_N = 256  # IMU samples of past states kept for the GPS delay (0.51 s at 500 Hz)
P_FLOOR = 1e-12
P_CEIL = 1e6

# --- the estimator state array: what the FC reads ----------------------------------------
ES_INIT = 0  # 1 once initialised from the sensors
ES_CONVERGED = 1  # 1 when converged (module docstring)
ES_DEAD_RECKONING = 2  # 1 when no GPS has been fused for gps_timeout_s
ES_GPS_AIDED = 3  # 1 once a GPS fix has set the position
ES_FUSED = 4  # 4: per sensor, samples fused (IMU: good samples integrated)
ES_REJECTED = 8  # 4: per sensor, samples rejected (gate or invalid)
ES_INVALID = 12  # 4: per sensor, of those, non-finite or out of range
ES_LAST_FUSED_T = 16  # 4: per sensor, sim time of the last fusion (s); -1 never
ES_TEST_RATIO = 20  # 4: TR_* (the last fusion attempt's largest ratio)
ES_SIGMA_POS = 24  # 3: 1-sigma position (m, ENU)
ES_SIGMA_VEL = 27  # 3: 1-sigma velocity (m/s, ENU)
ES_SIGMA_ATT = 30  # 3: 1-sigma attitude error (rad, world x, y: tilt, z: yaw)
ES_N_COV_RESETS = 33  # covariance resets (non-finite P)
ES_N_GPS_RESETS = 34  # position/velocity resets to GPS after continuous rejection
ES_N_BARO_RESETS = 35  # baro offset resets after continuous rejection
ES_Q = 36  # 4: attitude quaternion, body FLU -> world ENU, w first
ES_POS = 40  # 3: position (m, ENU from home)
ES_VEL = 43  # 3: velocity (m/s, ENU)
ES_GYRO_BIAS = 46  # 3: gyro bias (rad/s, FLU)
ES_ACCEL_BIAS = 49  # 3: accel bias (m/s^2, FLU)
ES_BARO_OFFSET = 52  # baro offset (m)
ES_N_RESTARTS = 53  # restarts: the simulation was reset (UPD_RESET) or time went back
# --- internal ------------------------------------------------------------------------------
_R = 54  # 9: rotation matrix of ES_Q, row-major
_T_PREV = 63  # time of the previous IMU sample (s); NaN before the first
_DT_ACC = 64  # accumulated interval for the covariance prediction (s)
_F_ACC = 65  # 3: accumulated bias-corrected specific force * dt
_GYRO = 68  # 3: last good gyro sample (rad/s, FLU)
_ACCEL = 71  # 3: last good accel sample (m/s^2, FLU)
_AW_PREV = 74  # 3: previous world acceleration (m/s^2, ENU)
_W_PREV = 77  # 3: previous bias-corrected body rate (rad/s, FLU)
_HAVE_IMU = 80  # 1 once a good IMU sample came
_HAVE_MAG = 81  # 1 once a good mag sample came
_MAG = 82  # 3: last good mag sample (gauss, FLU)
_HAVE_BARO = 85  # 1 once a good baro sample came
_BARO_ALT = 86  # last good pressure altitude (m)
_BARO_SET = 87  # 1 once the baro offset has been set
_GPS_REJ_SINCE = 88  # time of the first of the current run of rejected fixes; -1 none
_BARO_REJ_SINCE = 89
_FAKE_T = 90  # time of the last fake position fusion
_CORR_POS = 91  # 3: sum of the position corrections so far (m)
_CORR_VEL = 94  # 3: sum of the velocity corrections so far (m/s)
_RING_HEAD = 97  # index of the newest entry
_RING_COUNT = 98  # entries filled
_PAST = 99  # 6: buffered position and velocity at a fix's time (minus corrections)
_WORK = 105  # 16: P H^T scratch
_DX = 121  # 16: error estimate of the last scalar update
_P = 137  # 256: covariance, row-major 16x16
_RING = _P + N_ERR * N_ERR  # RING_N x 7: t, pos (minus corrections), vel (minus corrections)
_RING_W = 7
N_EST = _RING + RING_N * _RING_W

# --- the configuration array -------------------------------------------------------------
(E_GYRO_NOISE, E_ACCEL_NOISE, E_GYRO_BIAS_NOISE, E_ACCEL_BIAS_NOISE, E_BARO_DRIFT,
 E_GPS_POS_NOISE, E_GPS_VEL_NOISE, E_BARO_NOISE, E_HEAD_NOISE, E_GPS_POS_GATE,
 E_GPS_VEL_GATE, E_BARO_GATE, E_HEAD_GATE, E_PREDICT_PERIOD, E_MAG_DECL, E_GPS_DELAY_COMP,
 E_INIT_TILT_SD, E_INIT_YAW_SD, E_INIT_VEL_SD, E_INIT_GYRO_BIAS_SD, E_INIT_ACCEL_BIAS_SD,
 E_INIT_BARO_SD, E_NOAID_NOISE, E_GPS_TIMEOUT, E_RESET_TIMEOUT, E_ACCEL_MAX, E_GYRO_MAX,
 E_GYRO_BIAS_LIM, E_ACCEL_BIAS_LIM, E_GRAVITY) = range(30)
N_ECONFIG = 30


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Noises, gates, timing and initial variances of the estimator (SI units).

    Process noises are spectral densities (per sqrt(Hz)); PX4's EKF2 gives the same
    quantities per sample of the prediction period, so EKF2_GYR_NOISE = gyro_noise *
    sqrt(1 / predict_period) in spirit. Defaults fit the px4-gazebo sensor profile with a
    margin for model error.

    gyro_noise_radps_rthz: gyro white noise (EKF2_GYR_NOISE). accel_noise_mps2_rthz: accel
    white noise (EKF2_ACC_NOISE). gyro_bias_noise_radps2_rthz: gyro bias random walk
    (EKF2_GYR_B_NOISE). accel_bias_noise_mps3_rthz: accel bias random walk
    (EKF2_ACC_B_NOISE). baro_drift_mps_rthz: baro offset random walk.
    gps_pos_noise_m, gps_vel_noise_mps: GPS 1-sigma floors (EKF2_GPS_P_NOISE,
    EKF2_GPS_V_NOISE); baro_noise_m (EKF2_BARO_NOISE); heading_noise_rad (EKF2_HEAD_NOISE).
    Gates in standard deviations: gps_pos_gate_sd (EKF2_GPS_P_GATE), gps_vel_gate_sd
    (EKF2_GPS_V_GATE), baro_gate_sd (EKF2_BARO_GATE), heading_gate_sd (EKF2_HDG_GATE).
    predict_period_s: covariance prediction period (EKF2_PREDICT_US). mag_declination_rad:
    magnetic declination, east positive (EKF2_MAG_DECL, in rad here); it must match the
    field of the sensor profile. gps_delay_comp: form GPS innovations against the buffered
    state at the fix's time (off: against the present state, for comparison only).
    init_*_sd: initial 1-sigmas (EKF2_GBIAS_INIT, EKF2_ABIAS_INIT for the biases).
    noaid_noise_m: fake position noise before the first fix (EKF2_NOAID_NOISE).
    gps_timeout_s: no GPS fused for this long sets the dead-reckoning flag.
    reset_timeout_s: continuous rejection for this long resets to the sensor.
    accel_max_mps2, gyro_max_radps: per-axis range beyond which an IMU sample is invalid.
    gyro_bias_lim_radps, accel_bias_lim_mps2: bias estimate limits (EKF2_ABL_LIM for accel).
    gravity_mps2: the gravity the specific force is measured against (the model's g).
    """

    gyro_noise_radps_rthz: float = 1.5e-3
    accel_noise_mps2_rthz: float = 3.5e-2
    gyro_bias_noise_radps2_rthz: float = 1e-4
    accel_bias_noise_mps3_rthz: float = 3e-3
    baro_drift_mps_rthz: float = 5e-3
    gps_pos_noise_m: float = 0.5
    gps_vel_noise_mps: float = 0.3
    baro_noise_m: float = 3.5
    heading_noise_rad: float = 0.3
    gps_pos_gate_sd: float = 5.0
    gps_vel_gate_sd: float = 5.0
    baro_gate_sd: float = 5.0
    heading_gate_sd: float = 2.6
    predict_period_s: float = 0.01
    mag_declination_rad: float = 0.05235987755982989  # 3 deg: px4-gazebo's Zurich field
    gps_delay_comp: bool = True
    init_tilt_sd_rad: float = 0.05
    init_yaw_sd_rad: float = 0.2
    init_vel_sd_mps: float = 0.5
    init_gyro_bias_sd_radps: float = 0.1
    init_accel_bias_sd_mps2: float = 0.2
    init_baro_sd_m: float = 1.0
    noaid_noise_m: float = 10.0
    gps_timeout_s: float = 1.0
    reset_timeout_s: float = 5.0
    accel_max_mps2: float = 16.0 * 9.80665
    gyro_max_radps: float = 35.0
    gyro_bias_lim_radps: float = 0.4
    accel_bias_lim_mps2: float = 0.4
    gravity_mps2: float = 9.806

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "gps_delay_comp":
                continue
            if f.name == "mag_declination_rad":
                if not (math.isfinite(v) and abs(v) <= math.pi):
                    raise ValueError(f"mag_declination_rad {v!r}: expected within [-pi, pi]")
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator {f.name} {v!r}: expected a finite number > 0")

    def as_array(self) -> FloatArray:
        c = np.zeros(N_ECONFIG, dtype=np.float64)
        c[E_GYRO_NOISE], c[E_ACCEL_NOISE] = self.gyro_noise_radps_rthz, self.accel_noise_mps2_rthz
        c[E_GYRO_BIAS_NOISE] = self.gyro_bias_noise_radps2_rthz
        c[E_ACCEL_BIAS_NOISE] = self.accel_bias_noise_mps3_rthz
        c[E_BARO_DRIFT] = self.baro_drift_mps_rthz
        c[E_GPS_POS_NOISE], c[E_GPS_VEL_NOISE] = self.gps_pos_noise_m, self.gps_vel_noise_mps
        c[E_BARO_NOISE], c[E_HEAD_NOISE] = self.baro_noise_m, self.heading_noise_rad
        c[E_GPS_POS_GATE], c[E_GPS_VEL_GATE] = self.gps_pos_gate_sd, self.gps_vel_gate_sd
        c[E_BARO_GATE], c[E_HEAD_GATE] = self.baro_gate_sd, self.heading_gate_sd
        c[E_PREDICT_PERIOD], c[E_MAG_DECL] = self.predict_period_s, self.mag_declination_rad
        c[E_GPS_DELAY_COMP] = 1.0 if self.gps_delay_comp else 0.0
        c[E_INIT_TILT_SD], c[E_INIT_YAW_SD] = self.init_tilt_sd_rad, self.init_yaw_sd_rad
        c[E_INIT_VEL_SD] = self.init_vel_sd_mps
        c[E_INIT_GYRO_BIAS_SD] = self.init_gyro_bias_sd_radps
        c[E_INIT_ACCEL_BIAS_SD] = self.init_accel_bias_sd_mps2
        c[E_INIT_BARO_SD], c[E_NOAID_NOISE] = self.init_baro_sd_m, self.noaid_noise_m
        c[E_GPS_TIMEOUT], c[E_RESET_TIMEOUT] = self.gps_timeout_s, self.reset_timeout_s
        c[E_ACCEL_MAX], c[E_GYRO_MAX] = self.accel_max_mps2, self.gyro_max_radps
        c[E_GYRO_BIAS_LIM], c[E_ACCEL_BIAS_LIM] = self.gyro_bias_lim_radps, self.accel_bias_lim_mps2
        c[E_GRAVITY] = self.gravity_mps2
        return c


def new_estimator_state() -> FloatArray:
    """A fresh, uninitialised estimator state (it initialises itself from the sensors)."""
    est = np.zeros(N_EST, dtype=np.float64)
    est[ES_Q] = 1.0
    est[_T_PREV] = math.nan
    est[ES_LAST_FUSED_T:ES_LAST_FUSED_T + N_SENSORS] = -1.0
    est[_GPS_REJ_SINCE] = -1.0
    est[_BARO_REJ_SINCE] = -1.0
    est[_R] = est[_R + 4] = est[_R + 8] = 1.0
    return est


# --- the kernel ----------------------------------------------------------------------------

@inline_kernel
def _pidx(i, j):  # type: ignore[no-untyped-def]
    return _P + i * N_ERR + j


@inline_kernel
def _clamp(v, lim):  # type: ignore[no-untyped-def]
    return -lim if v < -lim else (lim if v > lim else v)


@inline_kernel
def _set_quat_euler(est, phi, theta, psi):  # type: ignore[no-untyped-def]
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    est[ES_Q] = cr * cp * cy + sr * sp * sy
    est[ES_Q + 1] = sr * cp * cy - cr * sp * sy
    est[ES_Q + 2] = cr * sp * cy + sr * cp * sy
    est[ES_Q + 3] = cr * cp * sy - sr * sp * cy
    rot_from_quat(est, ES_Q, _R)


@inline_kernel
def _wrap(a):  # type: ignore[no-untyped-def]
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@noalloc_kernel
def _zero_cross(est, i0, n, var):  # type: ignore[no-untyped-def]
    """Rows and columns i0..i0+n-1 of P zeroed, their diagonal set to ``var``."""
    for i in range(i0, i0 + n):
        for j in range(N_ERR):
            est[_pidx(i, j)] = 0.0
            est[_pidx(j, i)] = 0.0
        est[_pidx(i, i)] = var


@noalloc_kernel
def _reset_covariance(est, cfg):  # type: ignore[no-untyped-def]
    for k in range(N_ERR * N_ERR):
        est[_P + k] = 0.0
    pos_h = cfg[E_GPS_POS_NOISE] if est[ES_GPS_AIDED] > 0.5 else cfg[E_NOAID_NOISE]
    diag = (pos_h, pos_h, cfg[E_BARO_NOISE], cfg[E_INIT_VEL_SD], cfg[E_INIT_VEL_SD],
            cfg[E_INIT_VEL_SD], cfg[E_INIT_TILT_SD], cfg[E_INIT_TILT_SD], cfg[E_INIT_YAW_SD],
            cfg[E_INIT_GYRO_BIAS_SD], cfg[E_INIT_GYRO_BIAS_SD], cfg[E_INIT_GYRO_BIAS_SD],
            cfg[E_INIT_ACCEL_BIAS_SD], cfg[E_INIT_ACCEL_BIAS_SD], cfg[E_INIT_ACCEL_BIAS_SD],
            cfg[E_INIT_BARO_SD])
    for k in range(N_ERR):
        est[_pidx(k, k)] = diag[k] * diag[k]


@noalloc_kernel
def _initialise(est, cfg):  # type: ignore[no-untyped-def]
    """Tilt from the last specific force, yaw from the tilt-compensated field (at rest)."""
    fx, fy, fz = est[_ACCEL], est[_ACCEL + 1], est[_ACCEL + 2]
    phi = math.atan2(fy, fz)
    theta = math.atan2(-fx, math.sqrt(fy * fy + fz * fz))
    _set_quat_euler(est, phi, theta, 0.0)
    r = _R
    mx, my, mz = est[_MAG], est[_MAG + 1], est[_MAG + 2]
    wx = est[r] * mx + est[r + 1] * my + est[r + 2] * mz
    wy = est[r + 3] * mx + est[r + 4] * my + est[r + 5] * mz
    psi = _wrap(0.5 * math.pi - cfg[E_MAG_DECL] - math.atan2(wy, wx))
    _set_quat_euler(est, phi, theta, psi)
    for k in range(3):
        est[ES_POS + k] = 0.0
        est[ES_VEL + k] = 0.0
        est[ES_GYRO_BIAS + k] = 0.0
        est[ES_ACCEL_BIAS + k] = 0.0
        est[_CORR_POS + k] = 0.0
        est[_CORR_VEL + k] = 0.0
        est[_F_ACC + k] = 0.0
        est[_W_PREV + k] = est[_GYRO + k]
        est[_AW_PREV + k] = 0.0
    est[_DT_ACC] = 0.0
    est[ES_GPS_AIDED] = 0.0
    est[_BARO_SET] = 0.0
    if est[_HAVE_BARO] > 0.5:
        est[ES_BARO_OFFSET] = est[_BARO_ALT]
        est[_BARO_SET] = 1.0
    est[_RING_HEAD] = 0.0
    est[_RING_COUNT] = 0.0
    est[_GPS_REJ_SINCE] = -1.0
    est[_BARO_REJ_SINCE] = -1.0
    est[_FAKE_T] = est[_T_PREV]
    _reset_covariance(est, cfg)
    est[ES_INIT] = 1.0


@noalloc_kernel
def _inject(est, cfg):  # type: ignore[no-untyped-def]
    """The error estimate est[_DX] into the nominal state (the ESKF's reset)."""
    for k in range(3):
        est[ES_POS + k] += est[_DX + EP + k]
        est[_CORR_POS + k] += est[_DX + EP + k]
        est[ES_VEL + k] += est[_DX + EV + k]
        est[_CORR_VEL + k] += est[_DX + EV + k]
        est[ES_GYRO_BIAS + k] = _clamp(est[ES_GYRO_BIAS + k] + est[_DX + EBG + k],
                                       cfg[E_GYRO_BIAS_LIM])
        est[ES_ACCEL_BIAS + k] = _clamp(est[ES_ACCEL_BIAS + k] + est[_DX + EBA + k],
                                        cfg[E_ACCEL_BIAS_LIM])
    est[ES_BARO_OFFSET] += est[_DX + EBARO]
    quat_rotate_world(est, ES_Q, est[_DX + ETH], est[_DX + ETH + 1], est[_DX + ETH + 2])
    rot_from_quat(est, ES_Q, _R)


@inline_kernel
def _fuse(est, cfg, i0, h0, i1, h1, i2, h2, innov, r_var):  # type: ignore[no-untyped-def]
    if scalar_update(est, _P, _WORK, _DX, i0, h0, i1, h1, i2, h2, innov, r_var):
        _inject(est, cfg)
        return True
    return False


@noalloc_kernel
def _predict(est, cfg, dt):  # type: ignore[no-untyped-def]
    """Nominal integration over dt (trapezoid of the last two samples); covariance on time."""
    g0 = est[_GYRO] - est[ES_GYRO_BIAS]
    g1 = est[_GYRO + 1] - est[ES_GYRO_BIAS + 1]
    g2 = est[_GYRO + 2] - est[ES_GYRO_BIAS + 2]
    quat_rotate_body(est, ES_Q, 0.5 * (g0 + est[_W_PREV]) * dt,
                     0.5 * (g1 + est[_W_PREV + 1]) * dt, 0.5 * (g2 + est[_W_PREV + 2]) * dt)
    rot_from_quat(est, ES_Q, _R)
    est[_W_PREV], est[_W_PREV + 1], est[_W_PREV + 2] = g0, g1, g2
    f0 = est[_ACCEL] - est[ES_ACCEL_BIAS]
    f1 = est[_ACCEL + 1] - est[ES_ACCEL_BIAS + 1]
    f2 = est[_ACCEL + 2] - est[ES_ACCEL_BIAS + 2]
    r = _R
    a0 = est[r] * f0 + est[r + 1] * f1 + est[r + 2] * f2
    a1 = est[r + 3] * f0 + est[r + 4] * f1 + est[r + 5] * f2
    a2 = est[r + 6] * f0 + est[r + 7] * f1 + est[r + 8] * f2 - cfg[E_GRAVITY]
    for k in range(3):
        a = a0 if k == 0 else (a1 if k == 1 else a2)
        v_old = est[ES_VEL + k]
        v_new = v_old + 0.5 * (a + est[_AW_PREV + k]) * dt
        est[ES_POS + k] += 0.5 * (v_old + v_new) * dt
        est[ES_VEL + k] = v_new
        est[_AW_PREV + k] = a
    est[_F_ACC] += f0 * dt
    est[_F_ACC + 1] += f1 * dt
    est[_F_ACC + 2] += f2 * dt
    est[_DT_ACC] += dt
    if est[_DT_ACC] + 0.5 * dt < cfg[E_PREDICT_PERIOD]:
        return
    da = est[_DT_ACC]
    sg, sa = cfg[E_GYRO_NOISE], cfg[E_ACCEL_NOISE]
    sbg, sba, sb = cfg[E_GYRO_BIAS_NOISE], cfg[E_ACCEL_BIAS_NOISE], cfg[E_BARO_DRIFT]
    cov_predict(est, _P, _R, est[_F_ACC] / da, est[_F_ACC + 1] / da, est[_F_ACC + 2] / da, da,
                sa * sa, sg * sg, sbg * sbg, sba * sba, sb * sb)
    est[_DT_ACC] = 0.0
    est[_F_ACC] = est[_F_ACC + 1] = est[_F_ACC + 2] = 0.0
    total = 0.0
    for k in range(N_ERR):
        i = _pidx(k, k)
        d = est[i]
        total += d
        if d < P_FLOOR:
            est[i] = P_FLOOR
        elif d > P_CEIL:
            est[i] = P_CEIL
    for k in range(N_ERR * N_ERR):
        total += est[_P + k]
    nominal = 0.0
    for k in range(ES_Q, ES_BARO_OFFSET + 1):
        nominal += est[k]
    if not math.isfinite(nominal):
        est[ES_INIT] = 0.0
        est[ES_N_COV_RESETS] += 1.0
        return
    if not math.isfinite(total):
        _reset_covariance(est, cfg)
        est[ES_N_COV_RESETS] += 1.0
    for k in range(3):
        est[ES_SIGMA_POS + k] = math.sqrt(est[_pidx(EP + k, EP + k)])
        est[ES_SIGMA_VEL + k] = math.sqrt(est[_pidx(EV + k, EV + k)])
        est[ES_SIGMA_ATT + k] = math.sqrt(est[_pidx(ETH + k, ETH + k)])


@noalloc_kernel
def _ring_push(est, t):  # type: ignore[no-untyped-def]
    head = (int(est[_RING_HEAD]) + 1) % RING_N
    est[_RING_HEAD] = head
    if est[_RING_COUNT] < RING_N:
        est[_RING_COUNT] += 1.0
    b = _RING + head * _RING_W
    est[b] = t
    for k in range(3):
        est[b + 1 + k] = est[ES_POS + k] - est[_CORR_POS + k]
        est[b + 4 + k] = est[ES_VEL + k] - est[_CORR_VEL + k]


@noalloc_kernel
def _ring_lookup(est, t_fix):  # type: ignore[no-untyped-def]
    """est[_PAST:+6] <- the buffered state at t_fix, interpolated; False if not in the buffer."""
    count = int(est[_RING_COUNT])
    if count == 0:
        return False
    head = int(est[_RING_HEAD])
    newer = _RING + head * _RING_W
    if t_fix >= est[newer]:
        if t_fix > est[newer] + 0.05:
            return False
        for k in range(6):
            est[_PAST + k] = est[newer + 1 + k]
        return True
    for j in range(1, count):
        b = _RING + ((head - j) % RING_N) * _RING_W
        if est[b] <= t_fix:
            span = est[newer] - est[b]
            a = (t_fix - est[b]) / span if span > 0.0 else 0.0
            for k in range(6):
                est[_PAST + k] = est[b + 1 + k] + a * (est[newer + 1 + k] - est[b + 1 + k])
            return True
        newer = b
    return False


@noalloc_kernel
def _reset_to_gps(est, cfg, meas, t):  # type: ignore[no-untyped-def]
    lag = t - meas[M_GPS_T_S]
    for k in range(3):
        p_new = meas[M_GPS_POS + k] + meas[M_GPS_VEL + k] * lag
        v_new = meas[M_GPS_VEL + k]
        est[_CORR_POS + k] += p_new - est[ES_POS + k]
        est[_CORR_VEL + k] += v_new - est[ES_VEL + k]
        est[ES_POS + k] = p_new
        est[ES_VEL + k] = v_new
    sp, sv = cfg[E_GPS_POS_NOISE], cfg[E_GPS_VEL_NOISE]
    _zero_cross(est, EP, 3, sp * sp)
    _zero_cross(est, EV, 3, sv * sv)
    est[_GPS_REJ_SINCE] = -1.0


@noalloc_kernel
def _fuse_gps(est, cfg, meas, t):  # type: ignore[no-untyped-def]
    """GPS position and velocity, delayed (module docstring); returns False if rejected."""
    if est[ES_GPS_AIDED] < 0.5:
        _reset_to_gps(est, cfg, meas, t)
        est[ES_GPS_AIDED] = 1.0
        if est[_BARO_SET] > 0.5:
            est[ES_BARO_OFFSET] = est[_BARO_ALT] - est[ES_POS + 2]
        return True
    use_past = cfg[E_GPS_DELAY_COMP] > 0.5
    if use_past and not _ring_lookup(est, meas[M_GPS_T_S]):
        return False
    eph, epv = meas[M_GPS_EPH_M], meas[M_GPS_EPV_M]
    sh = eph if eph > cfg[E_GPS_POS_NOISE] and eph < 1e3 else cfg[E_GPS_POS_NOISE]
    sv = epv if epv > cfg[E_GPS_POS_NOISE] and epv < 1e3 else cfg[E_GPS_POS_NOISE]
    svel = cfg[E_GPS_VEL_NOISE]
    ok = True
    for group in range(3):  # velocity, horizontal position, vertical position
        k0 = 3 if group == 0 else (0 if group == 1 else 2)
        nk = 3 if group == 0 else (2 if group == 1 else 1)
        sd = svel if group == 0 else (sh if group == 1 else sv)
        gate = cfg[E_GPS_VEL_GATE] if group == 0 else cfg[E_GPS_POS_GATE]
        ratio = 0.0
        for k in range(k0, k0 + nk):
            z = meas[M_GPS_VEL + k - 3] if k >= 3 else meas[M_GPS_POS + k]
            if use_past:
                x = est[_PAST + k] + (est[_CORR_VEL + k - 3] if k >= 3 else est[_CORR_POS + k])
            else:
                x = est[ES_VEL + k - 3] if k >= 3 else est[ES_POS + k]
            innov = z - x
            s = est[_pidx(k, k)] + sd * sd
            ratio = max(ratio, innov * innov / (gate * gate * s))
        tr = TR_VEL if group == 0 else (TR_POS_H if group == 1 else TR_POS_V)
        est[ES_TEST_RATIO + tr] = ratio
        if ratio > 1.0:
            ok = False
            continue
        for k in range(k0, k0 + nk):
            z = meas[M_GPS_VEL + k - 3] if k >= 3 else meas[M_GPS_POS + k]
            if use_past:
                x = est[_PAST + k] + (est[_CORR_VEL + k - 3] if k >= 3 else est[_CORR_POS + k])
            else:
                x = est[ES_VEL + k - 3] if k >= 3 else est[ES_POS + k]
            _fuse(est, cfg, k, 1.0, k, 0.0, k, 0.0, z - x, sd * sd)
    return ok


@noalloc_kernel
def _fuse_baro(est, cfg, alt):  # type: ignore[no-untyped-def]
    if est[_BARO_SET] < 0.5:
        est[ES_BARO_OFFSET] = alt - est[ES_POS + 2]
        est[_BARO_SET] = 1.0
        return True
    innov = alt - est[ES_POS + 2] - est[ES_BARO_OFFSET]
    r_var = cfg[E_BARO_NOISE] * cfg[E_BARO_NOISE]
    s = innovation_variance(est, _P, EP + 2, 1.0, EBARO, 1.0, EBARO, 0.0, r_var)
    gate = cfg[E_BARO_GATE]
    ratio = innov * innov / (gate * gate * s)
    est[ES_TEST_RATIO + TR_POS_V] = ratio
    if ratio > 1.0:
        return False
    return _fuse(est, cfg, EP + 2, 1.0, EBARO, 1.0, EBARO, 0.0, innov, r_var)


@noalloc_kernel
def _fuse_heading(est, cfg):  # type: ignore[no-untyped-def]
    """Heading from the field rotated into the world; -1 invalid, 0 rejected, 1 fused."""
    r = _R
    mx, my, mz = est[_MAG], est[_MAG + 1], est[_MAG + 2]
    wx = est[r] * mx + est[r + 1] * my + est[r + 2] * mz
    wy = est[r + 3] * mx + est[r + 4] * my + est[r + 5] * mz
    d = est[r] * est[r] + est[r + 3] * est[r + 3]
    if wx * wx + wy * wy < 1e-4 or d < 1e-6:
        return -1
    innov = _wrap(0.5 * math.pi - cfg[E_MAG_DECL] - math.atan2(wy, wx))
    h0 = -est[r + 6] * est[r] / d
    h1 = -est[r + 6] * est[r + 3] / d
    r_var = cfg[E_HEAD_NOISE] * cfg[E_HEAD_NOISE]
    s = innovation_variance(est, _P, ETH, h0, ETH + 1, h1, ETH + 2, 1.0, r_var)
    gate = cfg[E_HEAD_GATE]
    ratio = innov * innov / (gate * gate * s)
    est[ES_TEST_RATIO + TR_MAG] = ratio
    if ratio > 1.0:
        return 0
    return 1 if _fuse(est, cfg, ETH, h0, ETH + 1, h1, ETH + 2, 1.0, innov, r_var) else 0


@inline_kernel
def _count(est, sensor, t, fused, invalid):  # type: ignore[no-untyped-def]
    if fused:
        est[ES_FUSED + sensor] += 1.0
        est[ES_LAST_FUSED_T + sensor] = t
    else:
        est[ES_REJECTED + sensor] += 1.0
        if invalid:
            est[ES_INVALID + sensor] += 1.0


@noalloc_kernel
def _gps_valid(meas):  # type: ignore[no-untyped-def]
    if not meas[M_GPS_FIX] >= 3.0:
        return False
    if not math.isfinite(meas[M_GPS_T_S]):
        return False
    for k in range(3):
        if not abs(meas[M_GPS_POS + k]) < 1e7 or not abs(meas[M_GPS_VEL + k]) < 200.0:
            return False
    return True


@noalloc_kernel
def _write_output(est, x12_out):  # type: ignore[no-untyped-def]
    """The controller's 12-state: Euler ZYX, position, Euler rates (inverse of eq (6) with
    c(theta)), velocity; zeros before initialisation."""
    if est[ES_INIT] < 0.5:
        for k in range(12):
            x12_out[k] = 0.0
        return
    w, x, y, z = est[ES_Q], est[ES_Q + 1], est[ES_Q + 2], est[ES_Q + 3]
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    st = 2.0 * (w * y - z * x)
    st = -1.0 if st < -1.0 else (1.0 if st > 1.0 else st)
    theta = math.asin(st)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    p = est[_GYRO] - est[ES_GYRO_BIAS]
    q = est[_GYRO + 1] - est[ES_GYRO_BIAS + 1]
    r = est[_GYRO + 2] - est[ES_GYRO_BIAS + 2]
    sph, cph = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    if cth < 1e-6:
        cth = 1e-6
    dpsi = (q * sph + r * cph) / cth
    x12_out[0], x12_out[1], x12_out[2] = phi, theta, psi
    x12_out[6] = p + dpsi * st
    x12_out[7] = q * cph - r * sph
    x12_out[8] = dpsi
    for k in range(3):
        x12_out[3 + k] = est[ES_POS + k]
        x12_out[9 + k] = est[ES_VEL + k]


@noalloc_kernel
def estimator_update(est, meas, cfg, x12_out):  # type: ignore[no-untyped-def]
    """One IMU sample ``meas`` (common.measurements layout): check it, predict, fuse what
    M_UPDATED says is new, update the flags and write the controller's 12-state (ENU, Euler
    ZYX, Euler rates) into ``x12_out``. ``est`` from :func:`new_estimator_state`, ``cfg``
    from :meth:`EstimatorConfig.as_array`. Allocates nothing."""
    t = meas[M_T_S]
    upd = int(meas[M_UPDATED])
    if (upd & UPD_RESET) == UPD_RESET or t < est[_T_PREV] - 0.5:
        # A new simulation: start again from the sensors (the counters stay).
        est[ES_INIT] = 0.0
        est[_T_PREV] = math.nan
        est[_HAVE_IMU] = est[_HAVE_MAG] = est[_HAVE_BARO] = 0.0
        est[ES_N_RESTARTS] += 1.0
    imu_ok = True
    for k in range(3):
        if not (abs(meas[M_GYRO + k]) <= cfg[E_GYRO_MAX]
                and abs(meas[M_ACCEL + k]) <= cfg[E_ACCEL_MAX]):
            imu_ok = False
    if imu_ok and math.isfinite(t):
        for k in range(3):
            est[_GYRO + k] = meas[M_GYRO + k]
            est[_ACCEL + k] = meas[M_ACCEL + k]
        est[_HAVE_IMU] = 1.0
    _count(est, SENSOR_IMU, t, imu_ok, True)
    new_mag = False
    if (upd & UPD_MAG) == UPD_MAG:
        n2 = (meas[M_MAG] * meas[M_MAG] + meas[M_MAG + 1] * meas[M_MAG + 1]
              + meas[M_MAG + 2] * meas[M_MAG + 2])
        if 0.0025 <= n2 <= 25.0:
            for k in range(3):
                est[_MAG + k] = meas[M_MAG + k]
            est[_HAVE_MAG] = 1.0
            new_mag = True
        else:
            _count(est, SENSOR_MAG, t, False, True)
    new_baro = False
    if (upd & UPD_BARO) == UPD_BARO:
        alt = meas[M_BARO_ALT_M]
        if -500.0 <= alt <= 12000.0:
            est[_BARO_ALT] = alt
            est[_HAVE_BARO] = 1.0
            new_baro = True
        else:
            _count(est, SENSOR_BARO, t, False, True)
    new_gps = False
    if (upd & UPD_GPS) == UPD_GPS:
        if _gps_valid(meas):
            new_gps = True
        else:
            _count(est, SENSOR_GPS, t, False, True)

    if not math.isfinite(t) or not (t > est[_T_PREV] or not math.isfinite(est[_T_PREV])):
        _write_output(est, x12_out)  # no time: nothing can be integrated
        return
    dt = t - est[_T_PREV]
    est[_T_PREV] = t
    if est[ES_INIT] < 0.5:
        est[ES_CONVERGED] = 0.0
        est[ES_DEAD_RECKONING] = 0.0
        if est[_HAVE_IMU] > 0.5 and est[_HAVE_MAG] > 0.5:
            _initialise(est, cfg)
            _ring_push(est, t)
        _write_output(est, x12_out)
        return
    if math.isfinite(dt):
        _predict(est, cfg, min(dt, 0.1))
    if est[ES_INIT] < 0.5:  # the nominal state went non-finite: start again
        est[ES_CONVERGED] = 0.0
        _write_output(est, x12_out)
        return
    _ring_push(est, t)

    if new_gps:
        ok = _fuse_gps(est, cfg, meas, t)
        _count(est, SENSOR_GPS, t, ok, False)
        if ok:
            est[_GPS_REJ_SINCE] = -1.0
        elif est[_GPS_REJ_SINCE] < 0.0:
            est[_GPS_REJ_SINCE] = t
        elif t - est[_GPS_REJ_SINCE] > cfg[E_RESET_TIMEOUT]:
            _reset_to_gps(est, cfg, meas, t)
            est[ES_N_GPS_RESETS] += 1.0
    elif est[ES_GPS_AIDED] < 0.5 and t - est[_FAKE_T] >= 0.2:
        # Before the first fix: hold the horizontal position (PX4's fake position fusion).
        est[_FAKE_T] = t
        r_var = cfg[E_NOAID_NOISE] * cfg[E_NOAID_NOISE]
        for k in range(2):
            _fuse(est, cfg, EP + k, 1.0, EP + k, 0.0, EP + k, 0.0, -est[ES_POS + k], r_var)
    if new_baro:
        ok = _fuse_baro(est, cfg, est[_BARO_ALT])
        _count(est, SENSOR_BARO, t, ok, False)
        if ok:
            est[_BARO_REJ_SINCE] = -1.0
        elif est[_BARO_REJ_SINCE] < 0.0:
            est[_BARO_REJ_SINCE] = t
        elif t - est[_BARO_REJ_SINCE] > cfg[E_RESET_TIMEOUT]:
            est[ES_BARO_OFFSET] = est[_BARO_ALT] - est[ES_POS + 2]
            _zero_cross(est, EBARO, 1, cfg[E_INIT_BARO_SD] * cfg[E_INIT_BARO_SD])
            est[_BARO_REJ_SINCE] = -1.0
            est[ES_N_BARO_RESETS] += 1.0
    if new_mag:
        res = _fuse_heading(est, cfg)
        _count(est, SENSOR_MAG, t, res == 1, res < 0)

    gps_age = t - est[ES_LAST_FUSED_T + SENSOR_GPS]
    aided = est[ES_GPS_AIDED] > 0.5 and est[ES_LAST_FUSED_T + SENSOR_GPS] >= 0.0
    est[ES_DEAD_RECKONING] = 0.0 if aided and gps_age <= cfg[E_GPS_TIMEOUT] else 1.0
    tilt_lim, yaw_lim = math.radians(2.0), math.radians(10.0)
    conv = (aided and gps_age <= 1.0
            and est[ES_SIGMA_ATT] < tilt_lim and est[ES_SIGMA_ATT + 1] < tilt_lim
            and est[ES_SIGMA_ATT + 2] < yaw_lim
            and est[ES_SIGMA_POS] < 2.0 and est[ES_SIGMA_POS + 1] < 2.0
            and est[ES_SIGMA_POS + 2] < 2.0)
    est[ES_CONVERGED] = 1.0 if conv else 0.0
    _write_output(est, x12_out)
