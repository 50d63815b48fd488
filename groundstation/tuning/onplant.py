"""The FC's `Flight` flown in process on our plant: the vehicle's own decisions (modes, the
planner, take-off, land detection, the disarm) and its controller tick, on the plant its
parameters declare (the rigid body by default), stepped with the plant's crash checks; the
true state in, no sockets, no clock. What SITL flies, without the processes.

The one module of the ground station that imports the FC's vehicle layer
(tests/unit/test_layering.py exempts it): `quad-tune envelope` and the envelope campaign
(tests/unit/test_envelope_campaign.py) fly their missions on it."""

from __future__ import annotations

from collections.abc import Mapping

from common.airframe import airframe_from_params
from common.frames import Home
from common.state_layout import N_RIGID
from fc.core.control import O_OMEGA
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from sim_plant.crash import CRASH_NONE, advance_checked, crash_reason
from sim_plant.dynamics import new_work
from sim_plant.params import Disturbance, initial_state

TICK_S = 0.002
"""One control tick (the FC's 500 Hz), the plant stepped twice at 1 ms in it."""


class Crashed(Exception):
    """The plant's crash check ended the flight (the reason, as the plant reports it)."""


class OnPlant:
    """The FC's Flight with ``params`` (a gain set's, on the declared defaults), on the
    ground at rest at home, disarmed, on the plant those parameters declare."""

    def __init__(self, params: Mapping[str, float]) -> None:
        reg = ParamRegistry()
        for k, v in params.items():
            ok, why = reg.set(k, v)
            if not ok:
                raise ValueError(f"{k} {v:g}: {why}")
        self.flight = Flight(reg, Home())
        plant = airframe_from_params(reg.values())
        self.p, self.dist, self.work = plant.as_array(), Disturbance().as_array(), new_work()
        self.x = initial_state()
        self.x_prev = self.x.copy()
        self.flight.set_state(self.x[:N_RIGID].copy(), 0.0)

    def step(self, t: float) -> None:
        """One control tick at sim time ``t`` and the plant's 2 ms after it; Crashed if the
        plant's crash check ends the flight."""
        f, x = self.flight, self.x
        f.set_state(x[:N_RIGID].copy(), t)
        f.tick()
        code = advance_checked(x, self.x_prev, f.out[O_OMEGA:O_OMEGA + 4].copy(), t, 2, 1e-3,
                               self.p, self.dist, self.work)
        if code != CRASH_NONE:
            raise Crashed(crash_reason(code, self.x_prev, x))
