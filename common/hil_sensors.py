"""The sensor half of the plant -> FC wire (docs/architecture.md section 8): HIL_SENSOR, HIL_GPS.

As PX4's simulator interface has them. Each state step the plant sends a HIL_SENSOR (the IMU
every step; magnetometer and barometer fields flagged in ``fields_updated`` only at their
own rates) and, when a fix is due, a HIL_GPS, ahead of the step's HIL_STATE_QUATERNION
(common.hil, which closes the step). The FC takes them with the step and rebuilds the
sample in the core's layout (common.measurements), which its estimator reads.

Units and frames on the wire: body FRD, world NED, m/s^2, rad/s, gauss, hPa, deg C;
HIL_GPS in 1e-7 deg, mm AMSL, cm/s, eph/epv in cm, course in cdeg. HIL_GPS ``time_usec``
is the sim time at which the fix was valid: a fix delivered with its receiver's latency
carries its own, earlier time, so the estimator can fuse it against the state of that
instant (PX4's EKF2 reaches the same end with the EKF2_GPS_DELAY parameter).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from common import measurements as ms
from common.frames import (
    GEO_ALT_M,
    GEO_DEG_PER_M_E,
    GEO_DEG_PER_M_N,
    GEO_LAT_DEG,
    GEO_LON_DEG,
    LocalTangentPlane,
)
from common.jit import exact_kernel, exact_twin
from common.mavlink import compiled

FloatArray = npt.NDArray[np.float64]

_SENSOR_BITS = 0x1FFF  # the HIL_SENSOR fields_updated bits we send (no reset bit)
_U16_MAX = 65535
_DEG_PER_RAD = 180.0 / math.pi  # CPython's math.degrees multiplies by it
N_SENSOR_VALUES = compiled.n_values("HIL_SENSOR")  # HIL_SENSOR's values in wire order
N_GPS_VALUES = compiled.n_values("HIL_GPS")
# Where HIL_GPS's fields sit among its values in wire order.
G_TIME_US, G_LAT, G_LON, G_ALT, G_EPH, G_EPV, G_VEL, G_VN, G_VE, G_VD, G_COG, G_FIX, \
    G_SATS = range(13)


@exact_twin
def sensor_values_into(meas: FloatArray, t_us: int, v: FloatArray, at: int) -> None:
    """HIL_SENSOR's values in wire order (common.mavlink.compiled) at ``v[at:]``, from
    sample ``meas`` at sim time ``t_us``: body FLU -> FRD."""
    g, a, b = ms.M_GYRO, ms.M_ACCEL, ms.M_MAG
    flags = np.int64(meas[ms.M_UPDATED]) & _SENSOR_BITS
    vals = (float(t_us), meas[a], -meas[a + 1], -meas[a + 2], meas[g], -meas[g + 1],
            -meas[g + 2], meas[b], -meas[b + 1], -meas[b + 2], meas[ms.M_BARO_PRESS_HPA], 0.0,
            meas[ms.M_BARO_ALT_M], meas[ms.M_TEMP_C], float(flags), 0.0)
    for k in range(16):
        v[at + k] = vals[k]


@exact_kernel
def _sensor_values(meas: FloatArray, t_us: int, v: FloatArray) -> None:
    sensor_values_into(meas, t_us, v, 0)


def sensor_fields(meas: FloatArray, t_us: int, plane: LocalTangentPlane
                  ) -> list[tuple[str, tuple[Any, ...]]]:
    """The sensor messages of one state step from sample ``meas`` (common.measurements) at
    sim time ``t_us``, as (name, field values in wire order): HIL_SENSOR, then HIL_GPS if
    a fix is delivered with this sample."""
    v = np.empty(N_SENSOR_VALUES)
    _sensor_values(np.ascontiguousarray(meas, dtype=np.float64), int(t_us), v)
    out: list[tuple[str, tuple[Any, ...]]] = [
        ("HIL_SENSOR", compiled.fields_from_values("HIL_SENSOR", v))]
    if gps_due(meas):
        out.append(("HIL_GPS", gps_wire(meas.tolist(), plane)))
    return out


def gps_due(meas: FloatArray) -> bool:
    """A fix is delivered with sample ``meas``."""
    return bool(int(meas[ms.M_UPDATED]) & ms.UPD_GPS)


def gps_wire(m: Sequence[float] | FloatArray, plane: LocalTangentPlane) -> tuple[Any, ...]:
    """HIL_GPS field values in wire order from a sample's GPS part: :func:`gps_values_into`
    (compiled, as the plant's step frames them) as integers. Raises as ``int`` does where a
    value cannot be one (a fix type or satellite count that is not finite)."""
    g = np.empty(N_GPS_VALUES)
    if not _gps_values(np.ascontiguousarray(m, dtype=np.float64), plane.geo, g):
        raise ValueError("a GPS fix type or satellite count that is not finite")
    return compiled.fields_from_values("HIL_GPS", g)


_T27 = 134217729.0  # 2^27 + 1: Veltkamp's split of a double into two halves


@exact_twin
def _split(x: float) -> tuple[float, float]:
    """(hi, lo), hi + lo == x exactly, each half the mantissa (Veltkamp)."""
    t = x * _T27
    hi = t - (t - x)
    return hi, x - hi


@exact_twin
def _fast_two_sum(csum: float, frac: float, x: float) -> tuple[float, float]:
    """csum + x, and its rounding error added to ``frac`` (|csum| >= |x|)."""
    old = csum
    csum += x
    return csum, frac + ((old - csum) + x)


@exact_twin
def _vector_norm2(x0: float, x1: float) -> float:
    """CPython 3.11's vector_norm (Modules/mathmodule.c) of two finite, non-negative values,
    not both zero and the larger not subnormal: the sum of squares in extended precision
    (each square split exactly), its root, and one differential correction."""
    _, max_e = math.frexp(x0 if x0 > x1 else x1)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    for x in (x0 * scale, x1 * scale):
        hi, lo = _split(x)
        csum, frac1 = _fast_two_sum(csum, frac1, hi * hi)
        csum, frac2 = _fast_two_sum(csum, frac2, 2.0 * hi * lo)
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    hi, lo = _split(h)
    csum, frac1 = _fast_two_sum(csum, frac1, -hi * hi)
    csum, frac2 = _fast_two_sum(csum, frac2, -2.0 * hi * lo)
    csum, frac3 = _fast_two_sum(csum, frac3, -lo * lo)
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return float((h + x / (2.0 * h)) / scale)


@exact_twin
def hypot_as_cpython(a: float, b: float) -> float:
    """CPython's ``math.hypot(a, b)`` to the bit, compiled (libm's hypot, which numba calls,
    differs from it in the last bit for about 1 pair in 170, and so would a rounded field
    on an edge: a speed of 5.715 m/s read as 5.714999999999999)."""
    x0, x1 = abs(a), abs(b)
    if math.isinf(x0) or math.isinf(x1):
        return math.inf
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    mx = x0 if x0 > x1 else x1
    if mx == 0.0:
        return mx
    if math.frexp(mx)[1] < -1023:  # 2^1024 would overflow: divided by the larger instead
        csum, frac1 = 1.0, 0.0
        for x in (x0 / mx, x1 / mx):
            csum, frac1 = _fast_two_sum(csum, frac1, x * x)
        return float(mx * math.sqrt(csum - 1.0 + frac1))
    return float(_vector_norm2(x0, x1))


@exact_twin
def _u16(v: float) -> float:
    """A uint16 field of ours: rounded half to even into [0, 65534], UINT16_MAX unknown."""
    if not math.isfinite(v):
        return float(_U16_MAX)
    return min(max(float(np.rint(v)), 0.0), float(_U16_MAX - 1))


@exact_twin
def _i16(v: float) -> float:
    """An int16 field of ours: rounded half to even into [-32767, 32767], 0 unknown."""
    if not math.isfinite(v):
        return 0.0
    return min(max(float(np.rint(v)), -32767.0), 32767.0)


@exact_twin
def gps_values_into(m: FloatArray, geo: FloatArray, g: FloatArray) -> bool:
    """HIL_GPS's values in wire order (G_*) into ``g`` from sample ``m``'s GPS part
    (common.measurements), WGS84 by ``geo`` (LocalTangentPlane.geo): 1e-7 deg, mm, cm/s,
    cm, cdeg, rounded half to even as Python's ``round``; the course unknown (UINT16_MAX)
    below 0.1 m/s, the ground speed CPython's hypot (:func:`hypot_as_cpython`). False where
    the fix type or satellite count is not finite (the caller packs field by field, which
    raises)."""
    p, v = ms.M_GPS_POS, ms.M_GPS_VEL
    e, n, u = m[p], m[p + 1], m[p + 2]
    ve, vn, vd = m[v], m[v + 1], -m[v + 2]
    ground = hypot_as_cpython(vn, ve)
    cog = float(_U16_MAX)
    if ground > 0.1:
        deg = math.atan2(ve, vn) * _DEG_PER_RAD  # math.degrees
        cog = float(np.rint(deg % 360.0 * 100.0)) % 36000.0
    g[G_TIME_US] = float(np.rint(m[ms.M_GPS_T_S] * 1e6))
    g[G_LAT] = float(np.rint((geo[GEO_LAT_DEG] + n * geo[GEO_DEG_PER_M_N]) * 1e7))
    g[G_LON] = float(np.rint((geo[GEO_LON_DEG] + e * geo[GEO_DEG_PER_M_E]) * 1e7))
    g[G_ALT] = float(np.rint((geo[GEO_ALT_M] + u) * 1000.0))
    g[G_EPH] = _u16(m[ms.M_GPS_EPH_M] * 100.0)
    g[G_EPV] = _u16(m[ms.M_GPS_EPV_M] * 100.0)
    g[G_VEL] = _u16(ground * 100.0)
    g[G_VN], g[G_VE], g[G_VD] = _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0)
    g[G_COG] = cog
    fix, sats = m[ms.M_GPS_FIX], m[ms.M_GPS_SATS]
    if not (math.isfinite(fix) and math.isfinite(sats)):
        return False
    g[G_FIX], g[G_SATS] = float(int(fix)), float(int(sats))
    for k in range(G_SATS + 1, N_GPS_VALUES):  # id, yaw: 0
        g[k] = 0.0
    return True


@exact_kernel
def _gps_values(m: FloatArray, geo: FloatArray, g: FloatArray) -> bool:
    return bool(gps_values_into(m, geo, g))


def sensor_packets(sock: Any, meas: FloatArray, t_us: int, plane: LocalTangentPlane) -> bytes:
    """:func:`sensor_fields` packed by ``sock`` (a UdpLink), for the plant's datagram."""
    pack = sock.pack_fields
    return b"".join([pack(name, flat) for name, flat in sensor_fields(meas, t_us, plane)])


def take_sensor(msg: Any, meas: FloatArray) -> bool:
    """Write a HIL_SENSOR's fields into the FC's running sample ``meas`` (FRD -> FLU): the
    IMU always, magnetometer and barometer only if flagged; ``M_UPDATED`` becomes the
    message's bits (take the step's HIL_GPS after it). False (``meas`` unchanged) for
    a message whose time stamp is not a number of microseconds a plant can send."""
    return take_sensor_values((msg.time_usec, msg.xacc, msg.yacc, msg.zacc, msg.xgyro,
                               msg.ygyro, msg.zgyro, msg.xmag, msg.ymag, msg.zmag,
                               msg.abs_pressure, msg.diff_pressure, msg.pressure_alt,
                               msg.temperature, msg.fields_updated), meas)


def take_sensor_values(v: Sequence[Any], meas: FloatArray) -> bool:
    """:func:`take_sensor` from HIL_SENSOR's field values in wire order (common.hil's
    compiled step decodes them so): :func:`sensor_values_taken` run by Python."""
    return bool(sensor_values_taken.py_func(v, 0, meas))


@exact_twin
def sensor_values_taken(v: Any, at: int, meas: FloatArray) -> bool:
    """HIL_SENSOR's field values in wire order at ``v[at:]`` into sample ``meas`` (FRD ->
    FLU): the IMU always, magnetometer and barometer only if flagged; ``M_UPDATED`` becomes
    the message's bits. False (``meas`` unchanged) for a time stamp that is not a number of
    microseconds a plant can send. Kernels call it compiled; Python, as its ``py_func``."""
    t_us = v[at]
    if not 0 <= t_us < 2 ** 62:
        return False
    flags = int(v[at + 14]) & _SENSOR_BITS
    meas[ms.M_T_S] = t_us * 1e-6
    if flags & 0x3F:
        a, g = ms.M_ACCEL, ms.M_GYRO
        meas[a], meas[a + 1], meas[a + 2] = v[at + 1], -v[at + 2], -v[at + 3]
        meas[g], meas[g + 1], meas[g + 2] = v[at + 4], -v[at + 5], -v[at + 6]
    if flags & 0x1C0:
        b = ms.M_MAG
        meas[b], meas[b + 1], meas[b + 2] = v[at + 7], -v[at + 8], -v[at + 9]
    if flags & 0x1E00:
        meas[ms.M_BARO_PRESS_HPA] = v[at + 10]
        meas[ms.M_BARO_ALT_M] = v[at + 12]
        meas[ms.M_TEMP_C] = v[at + 13]
    meas[ms.M_UPDATED] = float(flags)
    return True


def take_gps(msg: Any, meas: FloatArray, plane: LocalTangentPlane) -> bool:
    """Write a HIL_GPS fix into ``meas`` (ENU m from home, m/s) and set its bit; False
    (``meas`` unchanged) for a fix the FC cannot place: no fix, or a position off the
    Earth. Non-finite values cannot travel (the fields are integers)."""
    values = (msg.time_usec, msg.lat, msg.lon, msg.alt, msg.eph, msg.epv, msg.vel, msg.vn,
              msg.ve, msg.vd, msg.cog, msg.fix_type, msg.satellites_visible)
    return bool(gps_values_taken.py_func(values, 0, meas, plane.geo))


@exact_twin
def gps_values_taken(v: Any, at: int, meas: FloatArray, geo: FloatArray) -> bool:
    """:func:`take_gps` from HIL_GPS's field values in wire order at ``v[at:]`` (G_*),
    placed by ``geo`` (LocalTangentPlane.geo, its ``to_enu``). Kernels call it compiled
    (our plant's compiled step, common.hil); Python, as its ``py_func``."""
    lat, lon = v[at + G_LAT], v[at + G_LON]
    if v[at + G_FIX] < 2 or not (-900_000_000 <= lat <= 900_000_000
                                 and -1_800_000_000 <= lon <= 1_800_000_000):
        return False
    e = (lon * 1e-7 - geo[GEO_LON_DEG]) / geo[GEO_DEG_PER_M_E]
    n = (lat * 1e-7 - geo[GEO_LAT_DEG]) / geo[GEO_DEG_PER_M_N]
    u = v[at + G_ALT] * 1e-3 - geo[GEO_ALT_M]
    if not (math.isfinite(e) and math.isfinite(n) and math.isfinite(u)):
        return False
    p, vel = ms.M_GPS_POS, ms.M_GPS_VEL
    meas[p], meas[p + 1], meas[p + 2] = e, n, u
    meas[vel] = v[at + G_VE] * 0.01
    meas[vel + 1] = v[at + G_VN] * 0.01
    meas[vel + 2] = 0.0 - v[at + G_VD] * 0.01  # the field is an integer: never -0.0
    meas[ms.M_GPS_T_S] = v[at + G_TIME_US] * 1e-6
    meas[ms.M_GPS_FIX] = v[at + G_FIX]
    meas[ms.M_GPS_SATS] = v[at + G_SATS]
    meas[ms.M_GPS_EPH_M] = v[at + G_EPH] * 0.01
    meas[ms.M_GPS_EPV_M] = v[at + G_EPV] * 0.01
    meas[ms.M_UPDATED] = float(int(meas[ms.M_UPDATED]) | ms.UPD_GPS)
    return True
