"""The FC's tick in fewer compiled calls (issue 23 item 1) against the Python it replaced,
to the bit:

- fc.core.tick.plan_tick (the landed test, the reference, the controller and the battery
  of an armed tick on a plan) against those steps as fc.vehicle.flight ran them, kept here
  as the reference, over a take-off, a hold and states on and off the ground;
- common.hil_sensors.sensor_values_taken compiled against its Python (edge floats, NaN,
  times out of range, every flag set);
- fc.core.sample_book.estimate_step against the three calls it joins;
- a vehicle fed our plant's compiled steps (its filter run after the send when it flies
  the truth) against one fed the same datagrams as pymavlink messages: every rotor command
  packet, log packet and state the same, on the truth and on the EKF.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil import PLANT_COMPID, StepDecoder
from common.hil_sensors import (
    N_GPS_VALUES,
    N_SENSOR_VALUES,
    gps_values_taken,
    sensor_values_taken,
    take_gps,
    take_sensor_values,
)
from common.mavlink import codec as mlcodec
from common.measurements import new_measurement
from common.state_layout import X_DZ, X_Z
from fc.core import estimator as ekf
from fc.core import sample_book as sb
from fc.core.control import O_OMEGA, controller_update, new_controller_state
from fc.core.guidance import reference_at
from fc.core.tick import BAT_CONSUMED_MAH, BAT_CURRENT_A, new_battery_state, plan_tick
from fc.vehicle.estimation import BOOK_CONST
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import build_vehicle
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensors import load_profile

EDGES = (0.0, -0.0, 5e-324, -5e-324, 1e-300, 1.0, -1.0, 1e308, -1e308, math.inf, -math.inf,
         math.nan)


def _reference_tick(f: Flight, x: np.ndarray, ref: np.ndarray, cstate: np.ndarray,
                    out: np.ndarray, batt: list[float]) -> bool:
    """An armed tick on a plan as fc.vehicle.flight ran it before fc.core.tick."""
    on_ground = float(x[X_Z]) < 0.05 and abs(float(x[X_DZ])) < 0.15
    reference_at(f.table, f.t_s, ref)
    controller_update(f.gains, f.cfg, ref, x, cstate, out)
    a, b, c, d = out[O_OMEGA:O_OMEGA + 4].tolist()
    load = (a * a + b * b + c * c + d * d) / (f.omega_max * f.omega_max)
    batt[1] = f.battery.idle_a + f.battery.load_a * load
    batt[0] += batt[1] * f.dt_s / 3.6
    return on_ground


def test_plan_tick_is_the_python_it_replaced_to_the_bit() -> None:
    f = Flight(ParamRegistry(None), Home())
    f.armed = True
    f.takeoff(2.0)
    rng = np.random.default_rng(5)
    x = np.zeros_like(f.x)
    refs, outs = [np.zeros_like(f.ref) for _ in range(2)], [np.zeros_like(f.out) for _ in range(2)]
    cstates = [new_controller_state(), new_controller_state()]
    batt_k, batt_py = new_battery_state(f.battery.idle_a), [0.0, f.battery.idle_a]
    for k in range(4000):
        f.t_s, f.dt_s = 0.002 * k, 0.002
        # near the reference, sometimes on the ground, sometimes far off it
        x[:12] = rng.normal(0.0, 0.02 if k % 7 else 0.5, 12)
        x[X_Z] = abs(x[X_Z]) * (0.5 if k % 3 else 100.0)
        got = plan_tick(f.table, f.t_s, refs[0], f.gains, f.cfg, x, cstates[0], outs[0],
                        batt_k, f.battery.idle_a, f.battery.load_a, f.dt_s, f.omega_max)
        want = _reference_tick(f, x, refs[1], cstates[1], outs[1], batt_py)
        assert got is want, k
        for a, b in ((refs[0], refs[1]), (outs[0], outs[1]), (cstates[0], cstates[1])):
            assert a.tobytes() == b.tobytes(), k
        assert batt_k.tolist() == batt_py, k
    assert batt_k[BAT_CONSUMED_MAH] > 0.0 and batt_k[BAT_CURRENT_A] > f.battery.idle_a


_SENSOR_VALUE = st.one_of(st.sampled_from(EDGES), st.floats(-100.0, 100.0))


@settings(max_examples=300, deadline=None)  # the first example loads the kernel
@given(st.one_of(st.sampled_from((0.0, -1.0, 2.0 ** 62, 2.0 ** 62 - 1024.0, math.nan,
                                  math.inf)), st.floats(0.0, 1e12)),
       st.lists(_SENSOR_VALUE, min_size=13, max_size=13),
       st.sampled_from((0x1FFF, 0x3F, 0x1C0, 0x1E00, 0, 0xFFFFFFFF, 0x40)))
def test_sensor_values_compiled_are_pythons(t_us: float, fields: list[float],
                                            flags: int) -> None:
    v = np.array([t_us, *fields, float(flags), 0.0])
    assert v.size == N_SENSOR_VALUES
    meas_k, meas_py = new_measurement(), new_measurement()
    meas_k[:] = meas_py[:] = 7.0
    got = sensor_values_taken(np.concatenate([np.zeros(5), v]), 5, meas_k)
    want = take_sensor_values(tuple(v.tolist()), meas_py)
    assert bool(got) is want
    assert meas_k.tobytes() == meas_py.tobytes()


GEO = LocalTangentPlane(Home()).geo
_LAT = st.one_of(st.sampled_from((-900_000_001, -900_000_000, 900_000_000, 900_000_001, 0)),
                 st.integers(-2**31, 2**31 - 1))
_LON = st.one_of(st.sampled_from((-1_800_000_001, -1_800_000_000, 1_800_000_000,
                                  1_800_000_001)), st.integers(-2**31, 2**31 - 1))


@settings(max_examples=300, deadline=None)  # the first example loads the kernel
@given(st.integers(0, 2**53), _LAT, _LON, st.integers(-2**31, 2**31 - 1),
       st.lists(st.integers(0, 65535), min_size=3, max_size=3),
       st.lists(st.integers(-32768, 32767), min_size=3, max_size=3), st.integers(0, 6),
       st.integers(0, 255))
def test_a_fix_compiled_is_take_gps(t_us: int, lat: int, lon: int, alt: int,
                                    u16: list[int], vel: list[int], fix: int,
                                    sats: int) -> None:
    """gps_values_taken on a fix's values in wire order (as the compiled step decodes
    them) writes the sample take_gps writes from the pymavlink message, to the bit, and
    refuses what it refuses."""
    msg = ml.message_from_fields("HIL_GPS", (t_us, lat, lon, alt, u16[0], u16[1], u16[2],
                                             vel[0], vel[1], vel[2], 0, fix, sats, 0, 0))
    v = np.array([float(getattr(msg, f)) for f in msg.ordered_fieldnames])
    assert v.size == N_GPS_VALUES
    meas_k, meas_py = new_measurement(), new_measurement()
    meas_k[:] = meas_py[:] = 3.0
    got = gps_values_taken(np.concatenate([np.zeros(3), v]), 3, meas_k, GEO)
    want = take_gps(msg, meas_py, LocalTangentPlane(Home()))
    assert bool(got) is want
    assert meas_k.tobytes() == meas_py.tobytes()


def _sensor_stream(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """HIL_SENSOR value vectors of a vehicle at rest, IMU every step, the rest at rates."""
    out = []
    for k in range(n):
        flags = 0x3F | (0x1C0 if k % 10 == 0 else 0) | (0x1E00 if k % 5 == 0 else 0)
        v = np.zeros(N_SENSOR_VALUES)
        v[0] = 2000.0 * (k + 1)
        v[1:4] = rng.normal(0.0, 0.05, 3) + (0.0, 0.0, -9.81)
        v[4:7] = rng.normal(0.0, 0.004, 3)
        v[7:10] = (0.21, 0.0, 0.42)
        v[10], v[12], v[13] = 1013.25, rng.normal(0.0, 0.1), 20.0
        v[14] = float(flags)
        out.append(v)
    return out


def _fix(k: int, rng: np.random.Generator) -> Any:
    """A HIL_GPS near home; at every 25th step, no fix (the FC cannot place it)."""
    lat, lon = round(Home().lat_deg * 1e7), round(Home().lon_deg * 1e7)
    return ml.message_from_fields("HIL_GPS", (
        2000 * (k + 1) - 100_000, lat + int(rng.integers(-50, 50)),
        lon + int(rng.integers(-50, 50)), round(Home().alt_m * 1000) + int(rng.integers(-500, 500)),
        80, 120, 10, int(rng.integers(-20, 20)), int(rng.integers(-20, 20)),
        int(rng.integers(-20, 20)), 65535, 1 if k % 25 == 0 else 3, 12, 0, 0))


def test_estimate_step_is_the_calls_it_joins() -> None:
    """estimate_step, with a fix every tenth step, is take_sensor, take_gps, the filter and
    the book, to the bit, and says which fix it could not place."""
    cfg = ekf.EstimatorConfig().as_array()
    plane = LocalTangentPlane(Home())
    states = [(new_measurement(), ekf.new_estimator_state(), np.zeros(12), sb.new_book())
              for _ in range(2)]
    rng = np.random.default_rng(2)
    refused = 0
    for k, v in enumerate(_sensor_stream(1500, rng)):
        fix = _fix(k, rng) if k % 10 == 0 else None
        meas, est, x12, book = states[0]
        gps = [] if fix is None else [float(getattr(fix, f)) for f in fix.ordered_fieldnames]
        taken = sb.estimate_step(np.array([*v, *gps]), 0, -1 if fix is None else v.size,
                                 plane.geo, meas, est, cfg, x12, book, BOOK_CONST)
        meas, est, x12, book = states[1]
        assert take_sensor_values(tuple(v.tolist()), meas)
        placed = fix is None or take_gps(fix, meas, plane)
        assert taken == (sb.SAMPLE_TAKEN if placed else sb.FIX_REFUSED)
        refused += not placed
        ekf.estimator_update(est, meas, cfg, x12)
        sb.book_sample(meas, est, book, BOOK_CONST)
        for a, b in zip(states[0], states[1], strict=True):
            assert a.tobytes() == b.tobytes()
    assert states[0][1][ekf.ES_INIT] > 0.5 and states[0][1][ekf.ES_GPS_AIDED] > 0.5
    assert refused == 30  # k = 0, 50, ... 1450: of the 150 fixes, those without a fix
    meas, est, x12, book = states[0]
    assert sb.estimate_step(np.full(N_SENSOR_VALUES, math.nan), 0, -1, plane.geo, meas, est,
                            cfg, x12, book, BOOK_CONST) == sb.SAMPLE_REFUSED


class _Log:
    """A FlightLog that keeps each tick's records: (stamp, packets)."""

    epoch_us = 0

    def __init__(self) -> None:
        self.records: list[tuple[int, list[bytes]]] = []

    def write(self, msg: object, t_us: int | None = None) -> None:
        pass

    def write_packets(self, bufs: list[bytes], t_us: int) -> None:
        self.records.append((t_us, [bytes(b) for b in bufs]))

    def write_records(self, blob: bytes, n: int) -> None:
        """Records framed by fc.vehicle.burst: split as a .tlog reader splits them (an
        unsigned MAVLink 2 packet is its payload and 12 bytes), a tick's together (its
        stamp: every tick's is its own)."""
        got: list[tuple[int, bytes]] = []
        at = 0
        while at < len(blob):
            stamp = int.from_bytes(blob[at:at + 8], "big")
            end = at + 8 + 12 + blob[at + 9]
            got.append((stamp, blob[at + 8:end]))
            at = end
        assert len(got) == n
        for stamp, packet in got:
            if self.records and self.records[-1][0] == stamp:
                self.records[-1][1].append(packet)
            else:
                self.records.append((stamp, [packet]))

    def healthy(self) -> bool:
        return True

    @property
    def path(self) -> None:
        return None


def _vehicle(ekf_on: bool) -> tuple[object, _Log]:
    reg = ParamRegistry(None)
    reg.set("EKF2_EN", 1.0 if ekf_on else 0.0)
    log = _Log()
    v = build_vehicle(reg, MissionStore(None), Home(), 1, ml.MemoryLink(1, 1, name="gcs"),
                      log=log)
    v.warm_up()
    return v, log


@pytest.mark.parametrize("ekf_on", [False, True], ids=["truth", "ekf"])
def test_compiled_steps_fly_as_the_messages_do(ekf_on: bool) -> None:
    plant = Plant(QuadParams(), Disturbance("paper"), 1000.0, 500.0, Home(),
                  sensors=load_profile("px4-gazebo", 500.0), seed=4)
    plant.warm_up()
    sender = mlcodec.Codec(1, PLANT_COMPID, ml.LinkStats())
    fast, fast_log = _vehicle(ekf_on)
    slow, slow_log = _vehicle(ekf_on)
    decoder, parse = StepDecoder(), mlcodec.Codec(1, 1, ml.LinkStats())
    steps = 0
    for k in range(2500):
        if k == 400:
            for v in (fast, slow):
                assert v.arm(force=True) is None and v.flight.takeoff(2.0) is None
        data = plant.packets(_Port(sender))
        step = decoder(data)
        steps += step is not None
        for v, msgs in ((fast, [step] if step is not None else parse.parse_datagram(data)),
                        (slow, parse.parse_datagram(data))):
            due = False
            for m in msgs:
                due = v.on_plant(m, 1.0 + 0.002 * k) or due
            if due:
                v.control_tick(1.0 + 0.002 * k)
        assert fast.last_actuator == slow.last_actuator, k
        for a, b in ((fast.flight.x, slow.flight.x), (fast.flight.out, slow.flight.out),
                     (fast.flight.cstate, slow.flight.cstate),
                     (fast.flight.battery.state, slow.flight.battery.state),
                     (fast.estimation.est, slow.estimation.est),
                     (fast.estimation.book, slow.estimation.book)):
            assert a.tobytes() == b.tobytes(), k
        plant.command(mlcodec.Codec(1, 1, ml.LinkStats()).parse_datagram(fast.last_actuator)[0])
        plant.advance()
    assert fast_log.records == slow_log.records
    assert steps > 2000 and fast.flight.x[X_Z] > 1.5  # compiled steps, and it flew


class _Port:
    """What Plant.packets needs of a UdpLink: its codec's packing."""

    def __init__(self, codec: mlcodec.Codec) -> None:
        self.codec = codec

    def pack_fields(self, name: str, flat: tuple[object, ...]) -> bytes:
        return self.codec.pack_fields(name, flat)

    def pack_compiled(self, frame):  # type: ignore[no-untyped-def]
        return self.codec.pack_compiled(frame)
