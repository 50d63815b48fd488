"""What the vehicle knows of its state: the sensors as they arrive, the EKF, their health.

Each plant state step brings a HIL_SENSOR (and, at the GPS rate, a HIL_GPS; common.hil_sensors)
beside the true state. :class:`Estimation` rebuilds the sample (common.measurements), runs
the estimator of the pure core on it (fc.core.estimator, the same kernel the offline rollouts
run) and keeps what a ground station and the failsafes ask:

- which sensors are present and healthy (SYS_STATUS bits): present once their data has been
  seen, healthy while it keeps coming at its rate and the estimator does not reject it;
- the estimate's state (ESTIMATOR_STATUS: solution flags, test ratios, accuracies);
- whether the estimate may be flown (converged: one of fc.vehicle.arming's checks),
  whether the GPS or the IMU has gone silent (the failsafes act on it, fc.vehicle.failsafes).

EKF2_EN says what the controller flies on: the estimate (1) or the plant's true state (0,
the paper's idealised loop). The estimator runs in both cases, so the health a ground
station sees is the same; a change of EKF2_EN takes effect at the next arm, never in flight.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from common import mavlink as ml
from common import measurements as ms
from common.frames import LocalTangentPlane
from common.hil_sensors import N_SENSOR_VALUES, take_gps, take_sensor
from fc.core import estimator as ekf
from fc.core import sample_book as sb
from fc.core.config import estimator_config_from_params
from fc.vehicle.params import ParamRegistry

FloatArray = npt.NDArray[np.float64]

# A sensor is healthy while its data came within this (sim s): several of its periods.
IMU_TIMEOUT_S = 0.05
MAG_TIMEOUT_S = 0.5
BARO_TIMEOUT_S = 0.5
GPS_TIMEOUT_S = 1.0
# ... and while the estimator fuses it: data that keeps coming but has been rejected for
# this long (sim s) is not healthy (a GPS glitch, a magnetic disturbance, a baro step).
REJECTED_UNHEALTHY_S = 1.0
# The arming checks' innovation tests read the test ratios low-passed with this time
# constant (sim s), as PX4's pre-flight checker filters them: one noisy fusion is no failure.
TEST_RATIO_TAU_S = 1.0
# At rest (a crashed vehicle lying still, fc.vehicle.failsafes): every IMU sample with the
# body rates under this norm and the specific force's norm within this of gravity. Well
# above the sensors' noise and turn-on biases (px4-gazebo: 0.004 rad/s, 0.04 m/s^2 a sample),
# well below what a vehicle that moves, tumbles or is carried shows.
REST_GYRO_RADPS = 0.2
REST_ACCEL_MPS2 = 1.0
GRAVITY_MPS2 = 9.80665
# What the sample book (fc.core.sample_book) is kept with.
BOOK_CONST = sb.book_constants(REST_GYRO_RADPS, REST_ACCEL_MPS2, GRAVITY_MPS2,
                                TEST_RATIO_TAU_S)
_LAST_AT = {bits: sb.B_LAST_S + j for j, bits in enumerate(sb.SENSOR_BITS)}
IMU_LAST_AT = _LAST_AT[ms.UPD_IMU]  # the book's slot of the last IMU sample's time

GYRO_BIT = int(ml.MAV_SYS_STATUS_SENSOR_3D_GYRO)
ACCEL_BIT = int(ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
MAG_BIT = int(ml.MAV_SYS_STATUS_SENSOR_3D_MAG)
BARO_BIT = int(ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
GPS_BIT = int(ml.MAV_SYS_STATUS_SENSOR_GPS)
AHRS_BIT = int(ml.MAV_SYS_STATUS_AHRS)
SENSOR_BITS = GYRO_BIT | ACCEL_BIT | MAG_BIT | BARO_BIT | GPS_BIT | AHRS_BIT
# The sample's update bits (common.measurements UPD_*) and the SYS_STATUS bits they stand for.
_UPD_SYS_BITS = ((ms.UPD_IMU, GYRO_BIT | ACCEL_BIT), (ms.UPD_MAG, MAG_BIT), (ms.UPD_BARO, BARO_BIT),
                 (ms.UPD_GPS, GPS_BIT))


class Estimation:
    """The sample being assembled, the estimator's state and the sensors' health."""

    def __init__(self, registry: ParamRegistry, plane: LocalTangentPlane) -> None:
        self.registry = registry
        self.plane = plane
        self.meas = ms.new_measurement()
        self.est = ekf.new_estimator_state()
        self.x12 = np.zeros(12)
        self.cfg = estimator_config_from_params(registry.values()).as_array()
        self.use_ekf = registry.get("EKF2_EN") > 0.5
        # The sensors' last times, the rest, the low-passed test ratios (TEST_RATIO_TAU_S)
        # and the convergence latch (converged): fc.core.sample_book.
        self.book = sb.new_book()
        self.samples = 0
        self.bad_messages = 0  # HIL_SENSOR/HIL_GPS the FC could not take (counted)
        self.restarts = 0

    def reload(self, armed: bool) -> None:
        """Parameters changed: the filter's noises and gates now; EKF2_EN only disarmed."""
        self.cfg = estimator_config_from_params(self.registry.values()).as_array()
        if not armed:
            self.use_ekf = self.registry.get("EKF2_EN") > 0.5

    def warm_up(self) -> None:
        """Load (or compile) the filter's and the sample book's kernels now, on copies: their
        first call in the loop would stall the first tick."""
        est = self.est.copy()
        ekf.estimator_update(est, self.meas.copy(), self.cfg.copy(), self.x12.copy())
        sb.book_sample(self.meas.copy(), est, self.book.copy(), BOOK_CONST)
        sb.latch_convergence(est, self.book.copy())
        sb.estimate_step(np.zeros(N_SENSOR_VALUES), 0, -1, self.plane.geo, self.meas.copy(),
                         est, self.cfg.copy(), self.x12.copy(), self.book.copy(), BOOK_CONST)

    # --- the step ------------------------------------------------------------------------
    def take(self, sensor: Any | None, gps: list[Any]) -> bool:
        """One state step's sensor messages; True if the estimator ran (an IMU sample)."""
        if sensor is None or not take_sensor(sensor, self.meas):
            if sensor is not None:
                self.bad_messages += 1
            return False
        for fix in gps:
            if not take_gps(fix, self.meas, self.plane):
                self.bad_messages += 1
        return self._step()

    def take_step(self, values: FloatArray, at: int, gps_at: int) -> bool:
        """:meth:`take` of a step with a HIL_SENSOR (its field values in wire order at
        ``values[at:]``: our plant's compiled step, common.hil.PlantStep) and a GPS fix if
        ``gps_at`` >= 0 (at ``values[gps_at:]``): the sample, the fix, the filter and the
        book in one call (fc.core.sample_book)."""
        taken = sb.estimate_step(values, at, gps_at, self.plane.geo, self.meas, self.est,
                                 self.cfg, self.x12, self.book, BOOK_CONST)
        if taken != sb.SAMPLE_TAKEN:
            self.bad_messages += 1
        if taken == sb.SAMPLE_REFUSED:
            return False
        self.samples += 1
        return True

    def _step(self) -> bool:
        ekf.estimator_update(self.est, self.meas, self.cfg, self.x12)
        # Every step: a convergence flag up for a few steps is not missed (converged).
        sb.book_sample(self.meas, self.est, self.book, BOOK_CONST)
        self.samples += 1
        return True

    @property
    def seen(self) -> int:
        """SYS_STATUS bits of the sensors whose data has come at least once."""
        upd, seen = int(self.book[sb.B_SEEN]), 0
        for bits, sys_bits in _UPD_SYS_BITS:
            if upd & bits == bits:
                seen |= sys_bits
        return seen

    def last_s(self, bits: int) -> float:
        """Sim s of the last data of sensor ``bits`` (UPD_*); -1 if none came."""
        return float(self.book[_LAST_AT[bits]])

    def at_rest_s(self, t_s: float) -> float:
        """Sim seconds the IMU has said at rest, without a break (0: not at rest)."""
        since = float(self.book[sb.B_REST_SINCE_S])
        return 0.0 if math.isnan(since) else max(0.0, t_s - since)

    def filtered_ratio(self, index: int) -> float:
        """The low-passed test ratio of ``index`` (fc.core.estimator TR_*): the arming checks'."""
        return float(self.book[sb.B_RATIO_LP + sb.RATIOS.index(index)])

    # --- what the vehicle asks ----------------------------------------------------------
    def flag(self, index: int) -> bool:
        return bool(self.est[index] > 0.5)

    def converged(self) -> bool:
        """The filter has converged (ES_CONVERGED) since it started, latched as PX4's EKF2
        latches its tilt and yaw alignment: near the threshold the sigmas grow between GPS
        fixes and shrink at each, and an arming check read between two would flicker (a
        vehicle reported ready, then refused). Cleared when the filter starts again; GPS
        and dead reckoning are checked on their own (fc.vehicle.arming). The latch follows
        every step (take), not only the moments something asks, which may all miss a short
        spell of the flag up."""
        sb.latch_convergence(self.est, self.book)
        return bool(self.book[sb.B_CONVERGED] > 0.5)

    def silent_s(self, bits: int, t_s: float) -> float:
        """Sim seconds since the last sample of ``bits`` (UPD_*); inf if none ever came."""
        last = self.last_s(bits)
        return float("inf") if last < 0 else t_s - last

    def health(self, t_s: float) -> tuple[int, int]:
        """(present, healthy) SYS_STATUS sensor bits at sim time ``t_s``."""
        present = self.seen | (AHRS_BIT if self.samples else 0)
        healthy = 0
        for bits, sys_bits, timeout in ((ms.UPD_IMU, GYRO_BIT | ACCEL_BIT, IMU_TIMEOUT_S),
                                        (ms.UPD_MAG, MAG_BIT, MAG_TIMEOUT_S),
                                        (ms.UPD_BARO, BARO_BIT, BARO_TIMEOUT_S),
                                        (ms.UPD_GPS, GPS_BIT, GPS_TIMEOUT_S)):
            if self.silent_s(bits, t_s) <= timeout:
                healthy |= sys_bits
        for bits, sys_bit, sensor in ((ms.UPD_MAG, MAG_BIT, ekf.SENSOR_MAG),
                                      (ms.UPD_BARO, BARO_BIT, ekf.SENSOR_BARO),
                                      (ms.UPD_GPS, GPS_BIT, ekf.SENSOR_GPS)):
            if self.flag(ekf.ES_INIT) and self.last_s(bits) - \
                    self.est[ekf.ES_LAST_FUSED_T + sensor] > REJECTED_UNHEALTHY_S:
                healthy &= ~sys_bit
        if self.converged():
            healthy |= AHRS_BIT
        return present, healthy

    def status_fields(self, t_us: int) -> dict[str, Any]:
        """ESTIMATOR_STATUS fields (solution flags, test ratios, accuracies)."""
        e = self.est
        flags = 0
        if self.flag(ekf.ES_INIT):
            flags |= int(ml.ESTIMATOR_ATTITUDE) | int(ml.ESTIMATOR_VELOCITY_VERT) | \
                int(ml.ESTIMATOR_POS_VERT_ABS)
            if self.flag(ekf.ES_GPS_AIDED) and not self.flag(ekf.ES_DEAD_RECKONING):
                flags |= int(ml.ESTIMATOR_VELOCITY_HORIZ) | int(ml.ESTIMATOR_POS_HORIZ_REL) | \
                    int(ml.ESTIMATOR_POS_HORIZ_ABS)
            flags |= int(ml.ESTIMATOR_PRED_POS_HORIZ_REL) | int(ml.ESTIMATOR_PRED_POS_HORIZ_ABS)
        if not self.flag(ekf.ES_GPS_AIDED):
            flags |= int(ml.ESTIMATOR_CONST_POS_MODE)
        tr = ekf.ES_TEST_RATIO
        sp = ekf.ES_SIGMA_POS
        return {"time_usec": t_us, "flags": flags, "vel_ratio": float(e[tr + ekf.TR_VEL]),
                "pos_horiz_ratio": float(e[tr + ekf.TR_POS_H]),
                "pos_vert_ratio": float(e[tr + ekf.TR_POS_V]),
                "mag_ratio": float(e[tr + ekf.TR_MAG]), "hagl_ratio": 0.0, "tas_ratio": 0.0,
                "pos_horiz_accuracy": math.hypot(float(e[sp]), float(e[sp + 1])),
                "pos_vert_accuracy": float(e[sp + 2])}

    def gps_fix(self) -> tuple[int, int, float, float]:
        """(fix type, satellites, eph m, epv m) of the receiver's last fix; no fix: zeros."""
        m = self.meas
        t_s = float(m[ms.M_T_S])
        if self.last_s(ms.UPD_GPS) < 0 or self.silent_s(ms.UPD_GPS, t_s) > GPS_TIMEOUT_S:
            return 0, 0, 99.99, 99.99
        return (int(m[ms.M_GPS_FIX]), int(m[ms.M_GPS_SATS]), float(m[ms.M_GPS_EPH_M]),
                float(m[ms.M_GPS_EPV_M]))

    def gps_lost(self, t_s: float, timeout_s: float) -> bool:
        """No GPS fused for ``timeout_s`` (sim s) since the filter had one: dead reckoning."""
        last = float(self.est[ekf.ES_LAST_FUSED_T + ekf.SENSOR_GPS])
        return self.flag(ekf.ES_GPS_AIDED) and last >= 0 and t_s - last > timeout_s

    def imu_lost(self, t_s: float, timeout_s: float) -> bool:
        """No IMU sample came, or none the estimator took, for ``timeout_s`` (sim s): the
        attitude only coasts."""
        fused = float(self.est[ekf.ES_LAST_FUSED_T + ekf.SENSOR_IMU])
        came = self.last_s(ms.UPD_IMU)
        if fused < 0 and came < 0:
            return False  # never had one: not a loss (arming is refused without it)
        return t_s - min(fused, came) > timeout_s

    def baro_height_m(self) -> float | None:
        """Height above home by the barometer alone (its last sample less the filter's baro
        offset); None before the filter has set the offset or without a recent sample."""
        if not self.flag(ekf.ES_INIT) or self.silent_s(ms.UPD_BARO, float(self.meas[ms.M_T_S])) > \
                BARO_TIMEOUT_S:
            return None
        return float(self.meas[ms.M_BARO_ALT_M] - self.est[ekf.ES_BARO_OFFSET])

    def restart(self) -> None:
        """A new filter, aligned from the next samples: after the IMU was lost the old
        estimate coasted on a vehicle that did not (PX4 resets its EKF after an IMU fault);
        after a crash, once at rest, the old one has been through the impact (and our
        plant's setting the vehicle down) and may never settle (fc.vehicle.failsafes)."""
        self.est = ekf.new_estimator_state()
        sb.restart_book(self.book)
        self.restarts += 1

    def gps_climb_rate_mps(self) -> float | None:
        """The vertical speed (m/s, up) of the receiver's last fix if it is recent and
        finite, else None: what a blind descent can still steer by."""
        v = float(self.meas[ms.M_GPS_VEL + 2])
        if self.silent_s(ms.UPD_GPS, float(self.meas[ms.M_T_S])) > GPS_TIMEOUT_S or \
                not math.isfinite(v):
            return None
        return v

    def rejected(self) -> dict[str, int]:
        """Samples the estimator refused so far, per sensor (gate or invalid)."""
        return {name: int(self.est[ekf.ES_REJECTED + i]) for name, i in (
            ("imu", ekf.SENSOR_IMU), ("gps", ekf.SENSOR_GPS), ("baro", ekf.SENSOR_BARO),
            ("mag", ekf.SENSOR_MAG))}
