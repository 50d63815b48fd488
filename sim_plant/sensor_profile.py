"""What a simulated sensor suite is like: the profile of noise, bias, rates and latency.

A frozen ``SensorProfile`` (fields in SI units, the unit in each name; angles of the Earth's
field in degrees), three named profiles and the reader of profile files. The sensor
kernels (sim_plant.sensors) take the profile as a flat float64 array, ``as_array``, laid
out by the ``SP_*`` indices; it holds the discrete-time figures for the caller's sample
rate (noise sigma per sample, Gauss-Markov factors, schedules in whole samples) so the
kernel computes no exponential or square root.

Noise models (sim_plant.sensors has the kernel):

- white noise of density N sampled every dt: sigma_d = N / sqrt(dt);
- bias = turn-on bias (drawn once per seed, sigma per profile) + a Gauss-Markov random walk
  of density RW and correlation time tau, discretised exactly: b <- phi b + sigma_bd n,
  phi = exp(-dt/tau), sigma_bd = sqrt(-RW^2 tau/2 (phi^2 - 1)) (Maybeck, Stochastic
  Models, Estimation and Control, eq 4-114, as PX4's Gazebo IMU plugin writes it:
  PX4-SITL_gazebo-classic src/gazebo_imu_plugin.cpp, ``addNoise``);
- GPS position: a slowly correlated error (first-order Gauss-Markov of stationary sigma
  and correlation time, as a receiver's multipath and atmosphere errors wander) plus white
  noise per fix; velocity: white per fix.

Profiles:

- ``ideal``: no noise, bias, drift, latency, range limit or quantisation (the measurement
  is the truth), at px4-gazebo's rates, reporting px4-gazebo's eph/epv and satellites.
- ``px4-gazebo``: PX4's Gazebo-classic iris model (models/iris/iris.sdf.jinja of
  PX4-SITL_gazebo-classic): the IMU plugin's densities, random walks, correlation times and
  turn-on sigmas; the magnetometer plugin at 100 Hz with noise density 0.0004 gauss/sqrt(Hz),
  random walk 6.4e-6 and correlation time 600 s (its ``addNoise``, src/
  gazebo_magnetometer_plugin.cpp at commit b8f14b9, is the IMU's discrete model, with dt
  the period between magnetometer samples); the barometer plugin's 1 Pa RMS noise at
  50 Hz, drift 0 (``baroDriftPaPerSec`` 0); the GPS plugin's 120 ms delay, eph = epv = 1 m
  and 10 satellites, at 10 Hz. The GPS plugin's position noise, as its code runs at
  Gazebo's 250 Hz step, is a bias b += 2 sqrt(dt) dt n - b/30 per step (4 for z; 30 is
  its correlation constant in src/gazebo_gps_plugin.cpp at commit 036bcee) plus
  2e-4 sqrt(dt) n: a correlated error of stationary sigma 2 mm (4 mm vertical) and
  correlation time 30 steps = 0.12 s, white noise of 1.3e-5 m (2.5e-5 m), velocity noise
  0.2 sqrt(dt) = 0.013 m/s (0.025 m/s vertical); those effective figures are the profile's.
  IMU ranges are PX4's usual ICM-20689 settings, +-2000 deg/s and +-16 g; no quantisation
  (the plugins have none).
- ``consumer``: noisier, our choice on the order of magnitude of an MPU-6000-class IMU
  (InvenSense MPU-6000/6050 product specification: accelerometer noise 400 ug/sqrt(Hz),
  gyro 0.005 deg/s/sqrt(Hz) at rest, zero-g offset +-50 mg, 16-bit outputs at +-2000 deg/s
  and +-16 g), the gyro's rest noise raised about sixfold for a small frame's vibration in
  flight, the turn-on biases what is left after a board calibration; an HMC5883L-class
  magnetometer at 50 Hz (about 7 mgauss per sample, 0.01 gauss residual hard iron); an
  MS5611-class barometer (3 Pa noise, drift 0.5 Pa/sqrt(s)); a u-blox M8-class GPS at 5 Hz
  (about 2.5 m CEP: a 1 m horizontal, 2 m vertical correlated error of 60 s, 0.05 m/s
  velocity noise), 200 ms latency. Chosen, not measured.

The Earth's field at home: PX4 SITL's default home, Zurich Irchel park (47.397742 N,
8.545594 E, 488 m; PX4-SITL_gazebo-classic gazebo_mavlink_interface.cpp), where PX4's
Gazebo magnetometer plugin looks the field up in its World Magnetic Model tables
(geo_mag_declination.h): declination about 3 deg east, inclination about 63.4 deg,
about 0.482 gauss, rounded values of NOAA's WMM2020 there, not computed here.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from common.airframe import QuadParams

FloatArray = npt.NDArray[np.float64]

DEFAULT_SAMPLE_RATE_HZ = 500.0
GPS_RING = 16  # fixes held for the GPS latency: latency <= (GPS_RING - 1) fix periods

# The profile array (discrete-time, for one sample rate).
SP_DT_S, SP_G_MPS2 = 0, 1
SP_GYRO_SIGMA_D, SP_GYRO_PHI, SP_GYRO_SIGMA_BD, SP_GYRO_RANGE, SP_GYRO_QUANT = 2, 3, 4, 5, 6
SP_ACC_SIGMA_D, SP_ACC_PHI, SP_ACC_SIGMA_BD, SP_ACC_RANGE, SP_ACC_QUANT = 7, 8, 9, 10, 11
SP_GYRO_BIAS0_SIGMA, SP_ACC_BIAS0_SIGMA = 12, 13
SP_MAG_EVERY, SP_MAG_SIGMA_D, SP_MAG_PHI, SP_MAG_SIGMA_BD, SP_MAG_BIAS0_SIGMA = 14, 15, 16, 17, 18
SP_MAG_FIELD = 19  # 3: the Earth's field at home (gauss, ENU)
SP_BARO_EVERY, SP_BARO_SIGMA_PA, SP_BARO_DRIFT_SD_PA = 22, 23, 24
SP_GPS_EVERY, SP_GPS_LATENCY_N = 25, 26
SP_GPS_WHITE_H, SP_GPS_WHITE_V = 27, 28
SP_GPS_GM_PHI, SP_GPS_GM_SD_H, SP_GPS_GM_SD_V, SP_GPS_GM_SIGMA_H, SP_GPS_GM_SIGMA_V = (
    29, 30, 31, 32, 33)
SP_GPS_VEL_H, SP_GPS_VEL_V = 34, 35
SP_GPS_EPH, SP_GPS_EPV, SP_GPS_SATS, SP_GPS_FIX = 36, 37, 38, 39
N_SP = 40


@dataclass(frozen=True, slots=True)
class SensorProfile:
    """Noise, bias, rate and latency of the simulated sensors (SI units, unit in the name)."""

    gyro_noise_density_radps_rthz: float = 0.00018665
    gyro_random_walk_radps2_rthz: float = 3.8785e-05
    gyro_bias_tau_s: float = 1000.0
    gyro_turn_on_bias_sigma_radps: float = 0.0087
    gyro_range_radps: float = math.radians(2000.0)
    gyro_quant_radps: float = 0.0
    accel_noise_density_mps2_rthz: float = 0.00186
    accel_random_walk_mps3_rthz: float = 0.006
    accel_bias_tau_s: float = 300.0
    accel_turn_on_bias_sigma_mps2: float = 0.196
    accel_range_mps2: float = 16.0 * 9.80665
    accel_quant_mps2: float = 0.0
    mag_rate_hz: float = 50.0  # divides every common control rate (250, 500, 1000 Hz)
    mag_noise_density_gauss_rthz: float = 0.0004
    mag_random_walk_gauss_rts: float = 6.4e-06
    mag_bias_tau_s: float = 600.0
    mag_turn_on_bias_sigma_gauss: float = 0.0
    mag_declination_deg: float = 3.0
    mag_inclination_deg: float = 63.4
    mag_strength_gauss: float = 0.482
    baro_rate_hz: float = 50.0
    baro_noise_sigma_pa: float = 1.0
    baro_drift_rw_pa_rts: float = 0.0
    gps_rate_hz: float = 10.0
    gps_latency_s: float = 0.12
    gps_pos_white_sigma_h_m: float = 1.3e-05
    gps_pos_white_sigma_v_m: float = 2.5e-05
    gps_pos_gm_sigma_h_m: float = 0.002
    gps_pos_gm_sigma_v_m: float = 0.004
    gps_pos_gm_tau_s: float = 0.12
    gps_vel_sigma_h_mps: float = 0.013
    gps_vel_sigma_v_mps: float = 0.025
    gps_eph_m: float = 1.0
    gps_epv_m: float = 1.0
    gps_satellites: float = 10.0
    gps_fix_type: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"sensor profile {f.name} = {v!r}: expected a number")
            if f.name in ("mag_declination_deg", "mag_inclination_deg"):
                if not math.isfinite(v):
                    raise ValueError(f"sensor profile {f.name} = {v!r}: must be finite")
            elif v < 0:
                raise ValueError(f"sensor profile {f.name} = {v!r}: must be >= 0")
            elif not math.isfinite(v) and not f.name.endswith("_range_radps") \
                    and not f.name.endswith("_range_mps2"):
                raise ValueError(f"sensor profile {f.name} = {v!r}: must be finite")
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s", "mag_bias_tau_s",
                     "gps_pos_gm_tau_s", "mag_rate_hz", "baro_rate_hz", "gps_rate_hz",
                     "gyro_range_radps", "accel_range_mps2"):
            if getattr(self, name) <= 0:
                raise ValueError(f"sensor profile {name} = {getattr(self, name)!r}: must be > 0")
        if abs(self.mag_inclination_deg) > 90.0:
            raise ValueError(f"sensor profile mag_inclination_deg = {self.mag_inclination_deg!r}"
                             ": must be within [-90, 90]")
        if self.gps_fix_type not in (0, 1, 2, 3, 4, 5, 6):
            raise ValueError(f"sensor profile gps_fix_type = {self.gps_fix_type!r}: expected a "
                             "GPS_FIX_TYPE, 0..6")
        if self.gps_satellites != int(self.gps_satellites) or self.gps_satellites > 255:
            raise ValueError(f"sensor profile gps_satellites = {self.gps_satellites!r}: "
                             "expected a whole number 0..255")

    def schedule(self, sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ) -> dict[str, int]:
        """Samples between mag, baro and GPS samples and of the GPS latency at
        ``sample_rate_hz``; ValueError naming the field if one is not a whole number."""
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sensor sample rate {sample_rate_hz!r} Hz: must be > 0")
        out = {}
        for name in ("mag_rate_hz", "baro_rate_hz", "gps_rate_hz"):
            rate = getattr(self, name)
            n = round(sample_rate_hz / rate)
            if n < 1 or abs(n * rate - sample_rate_hz) > 1e-9 * sample_rate_hz:
                raise ValueError(f"sensor profile {name} = {rate!r}: must divide the sample "
                                 f"rate {sample_rate_hz:g} Hz into a whole number of samples")
            out[name] = n
        n_lat = round(self.gps_latency_s * sample_rate_hz)
        if abs(n_lat - self.gps_latency_s * sample_rate_hz) > 1e-6:
            raise ValueError(f"sensor profile gps_latency_s = {self.gps_latency_s!r}: must be "
                             f"a whole number of samples at {sample_rate_hz:g} Hz")
        if n_lat > (GPS_RING - 1) * out["gps_rate_hz"]:
            raise ValueError(f"sensor profile gps_latency_s = {self.gps_latency_s!r}: at most "
                             f"{GPS_RING - 1} GPS periods")
        out["gps_latency_s"] = n_lat
        return out

    def as_array(self, sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                 g_mps2: float = QuadParams().g_mps2) -> FloatArray:
        """The kernels' profile array for samples every 1/``sample_rate_hz`` s (``SP_*``);
        ``g_mps2``: the plant's gravity, which the accelerometer does not sense."""
        sch = self.schedule(sample_rate_hz)
        dt = 1.0 / sample_rate_hz
        a = np.zeros(N_SP, dtype=np.float64)
        a[SP_DT_S], a[SP_G_MPS2] = dt, g_mps2
        a[SP_GYRO_SIGMA_D] = self.gyro_noise_density_radps_rthz / math.sqrt(dt)
        a[SP_GYRO_PHI], a[SP_GYRO_SIGMA_BD] = _gauss_markov(
            self.gyro_random_walk_radps2_rthz, self.gyro_bias_tau_s, dt)
        a[SP_GYRO_RANGE], a[SP_GYRO_QUANT] = self.gyro_range_radps, self.gyro_quant_radps
        a[SP_ACC_SIGMA_D] = self.accel_noise_density_mps2_rthz / math.sqrt(dt)
        a[SP_ACC_PHI], a[SP_ACC_SIGMA_BD] = _gauss_markov(
            self.accel_random_walk_mps3_rthz, self.accel_bias_tau_s, dt)
        a[SP_ACC_RANGE], a[SP_ACC_QUANT] = self.accel_range_mps2, self.accel_quant_mps2
        a[SP_GYRO_BIAS0_SIGMA] = self.gyro_turn_on_bias_sigma_radps
        a[SP_ACC_BIAS0_SIGMA] = self.accel_turn_on_bias_sigma_mps2
        dt_mag = sch["mag_rate_hz"] * dt
        a[SP_MAG_EVERY] = sch["mag_rate_hz"]
        a[SP_MAG_SIGMA_D] = self.mag_noise_density_gauss_rthz / math.sqrt(dt_mag)
        a[SP_MAG_PHI], a[SP_MAG_SIGMA_BD] = _gauss_markov(
            self.mag_random_walk_gauss_rts, self.mag_bias_tau_s, dt_mag)
        a[SP_MAG_BIAS0_SIGMA] = self.mag_turn_on_bias_sigma_gauss
        a[SP_MAG_FIELD:SP_MAG_FIELD + 3] = self.earth_field_enu_gauss()
        a[SP_BARO_EVERY] = sch["baro_rate_hz"]
        a[SP_BARO_SIGMA_PA] = self.baro_noise_sigma_pa
        a[SP_BARO_DRIFT_SD_PA] = self.baro_drift_rw_pa_rts * math.sqrt(sch["baro_rate_hz"] * dt)
        dt_gps = sch["gps_rate_hz"] * dt
        a[SP_GPS_EVERY], a[SP_GPS_LATENCY_N] = sch["gps_rate_hz"], sch["gps_latency_s"]
        a[SP_GPS_WHITE_H] = self.gps_pos_white_sigma_h_m
        a[SP_GPS_WHITE_V] = self.gps_pos_white_sigma_v_m
        phi = math.exp(-dt_gps / self.gps_pos_gm_tau_s)
        a[SP_GPS_GM_PHI] = phi
        a[SP_GPS_GM_SD_H] = self.gps_pos_gm_sigma_h_m * math.sqrt(1.0 - phi * phi)
        a[SP_GPS_GM_SD_V] = self.gps_pos_gm_sigma_v_m * math.sqrt(1.0 - phi * phi)
        a[SP_GPS_GM_SIGMA_H] = self.gps_pos_gm_sigma_h_m
        a[SP_GPS_GM_SIGMA_V] = self.gps_pos_gm_sigma_v_m
        a[SP_GPS_VEL_H], a[SP_GPS_VEL_V] = self.gps_vel_sigma_h_mps, self.gps_vel_sigma_v_mps
        a[SP_GPS_EPH], a[SP_GPS_EPV] = self.gps_eph_m, self.gps_epv_m
        a[SP_GPS_SATS], a[SP_GPS_FIX] = self.gps_satellites, self.gps_fix_type
        return a

    def earth_field_enu_gauss(self) -> tuple[float, float, float]:
        """The field at home (gauss, ENU) from declination D, inclination I and strength F:
        horizontal H = F cos I towards magnetic north, D east of true north, F sin I down."""
        d, i = math.radians(self.mag_declination_deg), math.radians(self.mag_inclination_deg)
        h = self.mag_strength_gauss * math.cos(i)
        return (h * math.sin(d), h * math.cos(d), -self.mag_strength_gauss * math.sin(i))


def _gauss_markov(rw: float, tau_s: float, dt_s: float) -> tuple[float, float]:
    """(phi, sigma_bd) of a Gauss-Markov bias of density ``rw`` and correlation time ``tau_s``
    sampled every ``dt_s`` (Maybeck 4-114, as gazebo_imu_plugin.cpp computes it)."""
    phi = math.exp(-dt_s / tau_s)
    return phi, math.sqrt(-rw * rw * tau_s / 2.0 * (math.exp(-2.0 * dt_s / tau_s) - 1.0))


_NO_NOISE = {f.name: 0.0 for f in fields(SensorProfile)
             if any(w in f.name for w in ("noise", "random_walk", "turn_on", "quant", "sigma",
                                          "drift", "latency"))}

PROFILES: dict[str, SensorProfile] = {
    "ideal": replace(SensorProfile(), **_NO_NOISE, gyro_range_radps=math.inf,
                     accel_range_mps2=math.inf),
    "px4-gazebo": SensorProfile(),
    "consumer": SensorProfile(
        gyro_noise_density_radps_rthz=5e-4, gyro_random_walk_radps2_rthz=1e-4,
        gyro_bias_tau_s=500.0, gyro_turn_on_bias_sigma_radps=0.035,
        gyro_quant_radps=math.radians(2000.0) / 32768.0,
        accel_noise_density_mps2_rthz=4e-3, accel_random_walk_mps3_rthz=0.02,
        accel_turn_on_bias_sigma_mps2=0.3, accel_quant_mps2=16.0 * 9.80665 / 32768.0,
        mag_rate_hz=50.0, mag_noise_density_gauss_rthz=1e-3, mag_random_walk_gauss_rts=2e-5,
        mag_turn_on_bias_sigma_gauss=0.01,
        baro_noise_sigma_pa=3.0, baro_drift_rw_pa_rts=0.5,
        gps_rate_hz=5.0, gps_latency_s=0.2, gps_pos_white_sigma_h_m=0.1,
        gps_pos_white_sigma_v_m=0.2, gps_pos_gm_sigma_h_m=1.0, gps_pos_gm_sigma_v_m=2.0,
        gps_pos_gm_tau_s=60.0, gps_vel_sigma_h_mps=0.05, gps_vel_sigma_v_mps=0.1,
        gps_eph_m=1.5, gps_epv_m=3.0, gps_satellites=8.0),
}

BASE_KEY = "base"  # a profile file's optional key: the named profile it starts from


def load_profile(name_or_path: str | Path,
                 sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ) -> SensorProfile:
    """A named profile (``PROFILES``) or a JSON/TOML file naming any subset of the fields over
    a base profile (key ``base``, default px4-gazebo). ValueError, naming the key or value,
    for an unknown key, a non-number, a negative noise, or a rate or latency that is not a
    whole number of samples at ``sample_rate_hz``."""
    key = str(name_or_path)
    if key in PROFILES:
        prof = PROFILES[key]
        prof.schedule(sample_rate_hz)
        return prof
    path = Path(name_or_path)
    if not path.is_file():
        raise ValueError(f"sensor profile {key!r}: neither one of {', '.join(PROFILES)} nor a "
                         "file")
    text = path.read_text()
    try:
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"sensor profile {path}: not valid "
                         f"{'TOML' if path.suffix.lower() == '.toml' else 'JSON'}: {e}") from e
    if not isinstance(data, dict):
        raise ValueError(f"sensor profile {path}: expected a table of field = number")
    base_name = data.pop(BASE_KEY, "px4-gazebo")
    if base_name not in PROFILES:
        raise ValueError(f"sensor profile {path}: base {base_name!r} is not one of "
                         f"{', '.join(PROFILES)}")
    known = {f.name for f in fields(SensorProfile)}
    for k, v in data.items():
        if k not in known:
            raise ValueError(f"sensor profile {path}: unknown key {k!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"sensor profile {path}: {k} = {v!r} is not a number")
    try:
        prof = replace(PROFILES[base_name], **{k: float(v) for k, v in data.items()})
        prof.schedule(sample_rate_hz)
    except ValueError as e:
        raise ValueError(f"sensor profile {path}: {e}") from e
    return prof


def profile_dict(prof: SensorProfile) -> dict[str, float]:
    """The profile's fields by name (what a profile file may set)."""
    return asdict(prof)
