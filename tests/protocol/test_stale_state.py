"""The blind descent the FC flies while real-time plant state is stale (fc.vehicle.flight, issue 7);
the process behaviour is tested in tests/process/test_faults.py."""

from __future__ import annotations

import math

import numpy as np

from common.frames import Home
from fc.core.control import O_OMEGA
from fc.vehicle.flight import STALE_THRUST_FRAC, Flight
from fc.vehicle.params import ParamRegistry
from sim_plant.params import QuadParams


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
