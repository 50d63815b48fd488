"""The blind descent the FC flies while real-time plant state is stale (fc.vehicle.flight,
issue 7), and the stale-state and plant-loss failsafes through the vehicle, fed packets and
time (no sockets); the process behaviour is tested in tests/process/test_faults.py."""

from __future__ import annotations

import math

import numpy as np

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil import StateAssembler, state_messages, step_state
from common.mavlink.modes import HOLD, LAND
from fc.core.control import O_OMEGA
from fc.vehicle.flight import STALE_THRUST_FRAC, Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import PlantRecorder, Vehicle, build_vehicle


def flight_at(z_m: float, armed: bool) -> Flight:
    f = Flight(ParamRegistry(None), Home())
    x = np.zeros(12)
    x[5] = z_m
    f.set_state(x, 1.0)
    f.armed = armed
    f.tick()  # on_ground from the state
    return f


def test_blind_descent_carries_90_percent_of_the_weight_with_no_torque() -> None:
    f = flight_at(2.0, armed=True)
    cstate = f.cstate.copy()
    f.blind_descent()
    w = f.out[O_OMEGA:O_OMEGA + 4]
    assert np.all(w == w[0])  # equal rotors: no roll, pitch or yaw torque
    p = QuadParams()
    thrust_n = 4 * p.b_ns2 * float(w[0]) ** 2
    assert math.isclose(thrust_n, STALE_THRUST_FRAC * p.mass_kg * p.g_mps2, rel_tol=1e-9)
    assert np.array_equal(f.cstate, cstate)  # the controller state is not touched


def test_blind_descent_stops_the_rotors_on_the_ground_or_disarmed() -> None:
    for f in (flight_at(0.0, armed=True), flight_at(2.0, armed=False)):
        f.out[O_OMEGA:O_OMEGA + 4] = 200.0
        f.blind_descent()
        assert np.all(f.out[O_OMEGA:O_OMEGA + 4] == 0.0)


# --- the same failsafes through the vehicle (fc.vehicle.vehicle), fed packets and time -----

def _vehicle() -> tuple[Vehicle, ml.MemoryLink, PlantRecorder]:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    plant = PlantRecorder()
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc, plant=plant,
                      realtime=True)
    return v, gcs, plant


def _state(v: Vehicle, x: np.ndarray, t_us: int, now_s: float) -> None:
    due = [v.on_plant(m, now_s) for m in state_messages(x, t_us, LocalTangentPlane(v.home))]
    assert due == [False, False, True]  # STATE64, LOCAL_POSITION_NED, then the HIL state
    v.control_tick(now_s)


def _texts(gcs: ml.MemoryLink) -> list[str]:
    return [str(m.text) for m, _ in gcs.recv(0.0) if m.get_type() == "STATUSTEXT"]


def test_vehicle_stale_state_lands_blind_comes_back_and_plant_loss_disarms() -> None:
    v, gcs, plant = _vehicle()
    x = np.zeros(12)
    x[5] = 2.0
    _state(v, x, 1000, 10.0)
    assert v.flight.arm(v.plant_alive()) is None
    _state(v, x, 3000, 10.002)
    sent = len(plant.sent)
    v.stale_tick(10.05)  # younger than COM_STALE_T (0.1 s): nothing yet
    assert v.flight.mode == HOLD and len(plant.sent) == sent
    v.stale_tick(10.2)
    assert v.flight.mode == LAND and v.failsafes.plant.stale_spells == 1
    w = v.flight.out[O_OMEGA:O_OMEGA + 4]
    assert np.all(w == w[0]) and w[0] > 0 and len(plant.sent) == sent + 1  # blind descent
    assert any(t.startswith("State stale for 198 ms: landing") for t in _texts(gcs))
    _state(v, x, 5000, 10.25)
    assert any(t.startswith("State back after 248 ms: landing") for t in _texts(gcs))
    assert v.flight.mode == LAND and v.flight.armed
    v.check_plant(10.5)  # 0.25 s without state: not lost yet (COM_PLNT_LOSS_T 0.5 s)
    assert v.flight.armed
    v.check_plant(10.8)
    assert not v.flight.armed and np.all(v.flight.out[O_OMEGA:O_OMEGA + 4] == 0.0)
    assert any("Plant link lost" in t for t in _texts(gcs))
    v.check_plant(10.9)  # told once
    assert _texts(gcs) == []


def test_the_assembler_pairs_only_the_messages_of_one_step() -> None:
    a = StateAssembler()
    plane = LocalTangentPlane(Home())
    x = np.arange(12.0) * 0.01
    s64, lpos, hil = state_messages(x, 4000, plane)
    hil_later = state_messages(x, 6000, plane)[2]
    assert a.take(s64) is None and a.take(lpos) is None
    assert a.take(hil_later) is hil_later
    assert a.parts(hil_later) == (None, None)  # another step's messages are not used
    a.take(s64)
    a.take(lpos)
    exact, lp = a.parts(a.take(hil))
    assert exact is s64 and lp is lpos and a.parts(hil) == (None, None)  # used once
    assert np.allclose(step_state(hil, exact, lp, Home()), x, rtol=0, atol=1e-12)
