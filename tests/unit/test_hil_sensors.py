"""The sensor half of the plant -> FC wire (common.hil_sensors): a sample survives the trip."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numba import njit

from common import measurements as ms
from common.frames import Home, LocalTangentPlane
from common.hil_sensors import (
    gps_wire,
    hypot_as_cpython,
    sensor_fields,
    take_gps,
    take_sensor,
)
from common.mavlink import codec

PLANE = LocalTangentPlane(Home(47.397742, 8.545594, 488.0))


def _sample(flags: int) -> np.ndarray:
    m = ms.new_measurement()
    m[ms.M_T_S] = 12.346
    m[ms.M_GYRO:ms.M_GYRO + 3] = 0.1, -0.2, 0.3
    m[ms.M_ACCEL:ms.M_ACCEL + 3] = 0.5, -0.25, 9.81
    m[ms.M_MAG:ms.M_MAG + 3] = 0.21, 0.01, -0.43
    m[ms.M_BARO_ALT_M] = 498.25
    m[ms.M_GPS_POS:ms.M_GPS_POS + 3] = 3.0, -4.0, 10.0
    m[ms.M_GPS_VEL:ms.M_GPS_VEL + 3] = 1.0, 2.0, -0.5
    m[ms.M_GPS_T_S] = 12.196
    m[ms.M_GPS_FIX] = 3
    m[ms.M_GPS_EPH_M] = 0.5
    m[ms.M_UPDATED] = flags
    return m


def _trip(meas: np.ndarray) -> np.ndarray:
    msgs = [codec.message_from_fields(n, f) for n, f in sensor_fields(meas, 12_346_000, PLANE)]
    got = ms.new_measurement()
    assert msgs[0].get_type() == "HIL_SENSOR" and take_sensor(msgs[0], got)
    for m in msgs[1:]:
        assert m.get_type() == "HIL_GPS" and take_gps(m, got, PLANE)
    return got


def test_a_full_sample_comes_back_in_the_cores_frames():
    sent = _sample(ms.UPD_IMU | ms.UPD_MAG | ms.UPD_BARO | ms.UPD_GPS)
    got = _trip(sent)
    assert int(got[ms.M_UPDATED]) == ms.UPD_IMU | ms.UPD_MAG | ms.UPD_BARO | ms.UPD_GPS
    np.testing.assert_allclose(got[ms.M_GYRO:ms.M_MAG + 3], sent[ms.M_GYRO:ms.M_MAG + 3], rtol=1e-6)
    assert got[ms.M_BARO_ALT_M] == pytest.approx(498.25, abs=1e-4)
    pos, vel = slice(ms.M_GPS_POS, ms.M_GPS_POS + 3), slice(ms.M_GPS_VEL, ms.M_GPS_VEL + 3)
    np.testing.assert_allclose(got[pos], sent[pos], atol=0.012)  # 1e-7 deg, mm
    np.testing.assert_allclose(got[vel], sent[vel], atol=0.005)  # cm/s
    assert got[ms.M_GPS_T_S] == pytest.approx(12.196) and got[ms.M_T_S] == pytest.approx(12.346)
    assert got[ms.M_GPS_EPH_M] == pytest.approx(0.5)


def test_parts_not_updated_travel_unflagged_and_are_kept():
    sent = _sample(ms.UPD_IMU)
    msgs = [codec.message_from_fields(n, f) for n, f in sensor_fields(sent, 1000, PLANE)]
    assert [m.get_type() for m in msgs] == ["HIL_SENSOR"]  # no fix due: no HIL_GPS
    held = ms.new_measurement()
    held[ms.M_MAG] = 0.77
    assert take_sensor(msgs[0], held)
    assert held[ms.M_MAG] == 0.77 and int(held[ms.M_UPDATED]) == ms.UPD_IMU


def test_a_fix_without_a_position_is_refused():
    sent = _sample(ms.UPD_IMU | ms.UPD_GPS)
    sent[ms.M_GPS_FIX] = 1  # no fix
    name, flat = sensor_fields(sent, 1000, PLANE)[1]
    held = ms.new_measurement()
    assert not take_gps(codec.message_from_fields(name, flat), held, PLANE)
    assert not held.any()


def _gps_wire_in_python(m: list[float], plane: LocalTangentPlane) -> tuple[int, ...]:
    """The Python gps_wire the compiled values replaced (session 21), as it was."""
    p, v = ms.M_GPS_POS, ms.M_GPS_VEL
    lat, lon, alt = plane.to_geodetic(m[p], m[p + 1], m[p + 2])
    ve, vn, vd = m[v], m[v + 1], -m[v + 2]
    ground = math.hypot(vn, ve)
    cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000 \
        if ground > 0.1 else 65535

    def u16(x: float) -> int:
        return min(max(round(x), 0), 65534) if math.isfinite(x) else 65535

    def i16(x: float) -> int:
        return min(max(round(x), -32767), 32767) if math.isfinite(x) else 0

    return (round(m[ms.M_GPS_T_S] * 1e6), round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000.0), u16(m[ms.M_GPS_EPH_M] * 100.0), u16(m[ms.M_GPS_EPV_M] * 100.0),
            u16(ground * 100.0), i16(vn * 100.0), i16(ve * 100.0), i16(vd * 100.0), cog,
            int(m[ms.M_GPS_FIX]), int(m[ms.M_GPS_SATS]), 0, 0)


def _outcome(wire: Any, m: Any, plane: LocalTangentPlane) -> object:
    """The wire values, or "refused": a value no integer field can take (NaN: ValueError,
    inf: OverflowError; which comes first is the order of the fields)."""
    try:
        return wire(m, plane)
    except (ValueError, OverflowError):
        return "refused"


_M = st.floats(-1e4, 1e4) | st.sampled_from((0.0, -0.0, 0.005, -0.005, 0.125, 1e-9, 0.1,
                                              math.nan, math.inf, -math.inf))


@settings(max_examples=500, deadline=None)  # the first example loads the kernel
@given(st.lists(_M, min_size=3, max_size=3), st.lists(_M, min_size=3, max_size=3),
       st.floats(0.0, 1e6), st.lists(st.floats(0.0, 1e3) | st.just(math.nan), min_size=2,
                                     max_size=2), st.integers(0, 6), st.integers(0, 255))
def test_the_compiled_fix_values_are_the_python_ones(pos: list[float], vel: list[float],
                                                     t_s: float, acc: list[float], fix: int,
                                                     sats: int) -> None:
    """gps_wire's values (gps_values_into, compiled: the plant's step frames them) are the
    Python ones it replaced, field for field, at the half-cent and the 0.1 m/s course
    boundaries, on NaN and inf too; a fix type that is not finite raises as int did."""
    m = ms.new_measurement()
    m[ms.M_GPS_POS:ms.M_GPS_POS + 3] = pos
    m[ms.M_GPS_VEL:ms.M_GPS_VEL + 3] = vel
    m[ms.M_GPS_T_S], m[ms.M_GPS_EPH_M], m[ms.M_GPS_EPV_M] = t_s, acc[0], acc[1]
    m[ms.M_GPS_FIX], m[ms.M_GPS_SATS] = fix, sats
    plane = LocalTangentPlane(Home())
    assert _outcome(gps_wire, m, plane) == _outcome(_gps_wire_in_python, m.tolist(), plane)
    m[ms.M_GPS_FIX] = math.nan
    with pytest.raises(ValueError):
        gps_wire(m, plane)


@njit(cache=False)
def _hypot_compiled(a: float, b: float) -> float:
    return hypot_as_cpython(a, b)


_EDGE_PAIRS = [(-2.0300264043709486, -5.342304539948724),  # 5.715 in CPython, libm 5.71499..
               (0.04719396088049729, 0.08816308783391207)]  # 0.1 + 1 ulp in CPython, libm 0.1


@settings(max_examples=2000, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e-300, 1e-300))
@example(*_EDGE_PAIRS[0])
@example(*_EDGE_PAIRS[1])
@example(4.107920129300955e-309, -8.7843588708e-314)  # subnormal: divided by the larger
def test_hypot_compiled_is_cpythons_to_the_bit(a: float, b: float) -> None:
    """hypot_as_cpython, compiled and as Python, is CPython's math.hypot (numba's calls
    libm's, which differs in the last bit for about 1 pair in 170)."""
    want = math.hypot(a, b)
    for got in (_hypot_compiled(a, b), hypot_as_cpython.py_func(a, b)):
        assert got == want or (math.isnan(got) and math.isnan(want)), (a, b, got, want)


@pytest.mark.parametrize("vn_ve", _EDGE_PAIRS)
def test_a_fix_on_a_rounding_edge_is_sent_as_before(vn_ve: tuple[float, float]) -> None:
    """Where libm's hypot would move a rounded field (the speed by 1 cm/s, the course to
    unknown), the fix's wire values are still the Python ones."""
    m = ms.new_measurement()
    m[ms.M_GPS_VEL], m[ms.M_GPS_VEL + 1] = vn_ve[1], vn_ve[0]  # ENU: east, north
    m[ms.M_GPS_FIX], m[ms.M_GPS_SATS] = 3, 10
    plane = LocalTangentPlane(Home())
    assert gps_wire(m, plane) == _gps_wire_in_python(m.tolist(), plane)
