"""The FC's `Flight` flown in process on our plant: the vehicle's own decisions (modes, the
planner, take-off, land detection, the disarm) and its controller tick, on the plant its
parameters declare (the rigid body by default), stepped with the plant's crash checks; no
sockets, no clock. What SITL flies, without the processes. :class:`OnPlant` hands the
Flight the true state; :class:`OnSensors` the FC's EKF on the plant's sensor models.

The one module of the ground station that imports the FC's vehicle layer
(tests/unit/test_layering.py exempts it): `quad-tune envelope` and the envelope campaign
(tests/unit/test_envelope_campaign.py) fly their missions on it."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from common import measurements as ms
from common.airframe import airframe_from_params
from common.frames import Home, LocalTangentPlane
from common.state_layout import N_RIGID
from fc.core.config import estimator_config_from_params
from fc.core.control import O_OMEGA
from fc.core.estimator import estimator_update, new_estimator_state
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from groundstation.tuning.rollout_sensors import GEO_ALT0, wire_geo, wire_round
from sim_plant.crash import CRASH_NONE, advance_checked, crash_reason
from sim_plant.dynamics import new_work
from sim_plant.params import Disturbance, initial_state
from sim_plant.sensor_profile import load_profile
from sim_plant.sensors import new_accel_scratch, new_sensor_state, sensors_sample, true_acceleration

FloatArray = npt.NDArray[np.float64]

TICK_S = 0.002
"""One control tick (the FC's 500 Hz), the plant stepped twice at 1 ms in it."""
ALIGN_S = 5.0
"""How long :class:`OnSensors` stands on the ground, rotors off, for the EKF to align (as
the offline rollouts' Sensing waits before the scenario)."""


class Crashed(Exception):
    """The plant's crash check ended the flight (the reason, as the plant reports it)."""


class OnPlant:
    """The FC's Flight with ``params`` (a gain set's, on the declared defaults), on the
    ground at rest at home, disarmed, on the plant those parameters declare; the Flight
    flies the true state. ``t_s``: the sim time the flight may start at."""

    t_s = 0.0

    def __init__(self, params: Mapping[str, float]) -> None:
        reg = ParamRegistry()
        for k, v in params.items():
            ok, why = reg.set(k, v)
            if not ok:
                raise ValueError(f"{k} {v:g}: {why}")
        self.values = reg.values()
        self.flight = Flight(reg, Home())
        plant = airframe_from_params(self.values)
        self.p, self.dist, self.work = plant.as_array(), Disturbance().as_array(), new_work()
        self.x = initial_state()
        self.x_prev = self.x.copy()
        self.flight.set_state(self.x[:N_RIGID].copy(), 0.0)

    def flown(self) -> FloatArray:
        """The state the Flight flies on."""
        return self.x[:N_RIGID].copy()

    def sense(self, t: float, omega: FloatArray) -> None:
        """What the vehicle measures of the plant at sim time ``t`` (here nothing: the truth)."""

    def advance(self, t: float, omega: FloatArray) -> None:
        """The plant's 2 ms from ``t`` with rotor commands ``omega``; Crashed if the plant's
        crash check ends the flight."""
        code = advance_checked(self.x, self.x_prev, omega, t, 2, 1e-3, self.p, self.dist,
                               self.work)
        if code != CRASH_NONE:
            raise Crashed(crash_reason(code, self.x_prev, self.x))
        self.sense(t + TICK_S, omega)

    def step(self, t: float) -> None:
        """One control tick at sim time ``t`` and the plant's 2 ms after it."""
        f = self.flight
        f.set_state(self.flown(), t)
        f.tick()
        self.advance(t, f.out[O_OMEGA:O_OMEGA + 4].copy())


class OnSensors(OnPlant):
    """OnPlant, the Flight flying the FC's EKF on the ``profile`` sensor models (seeded
    ``seed``), each sample rounded as HIL_SENSOR and HIL_GPS carry it: the SITL vehicle's
    estimation, in process. It stands ALIGN_S on the ground, rotors off, before ``t_s``."""

    def __init__(self, params: Mapping[str, float], seed: int,
                 profile: str = "px4-gazebo") -> None:
        super().__init__(params)
        rate_hz = 1.0 / TICK_S
        self.prof = load_profile(profile, rate_hz).as_array(
            rate_hz, airframe_from_params(self.values).g_mps2)
        self.ss, self.srng = new_sensor_state(self.prof, seed)
        self.geo = wire_geo(LocalTangentPlane(Home()))
        self.est, self.x12 = new_estimator_state(), np.zeros(N_RIGID)
        self.ecfg = estimator_config_from_params(self.values).as_array()
        self.meas, self.accel = ms.new_measurement(), np.zeros(3)
        self.scratch = new_accel_scratch()
        self.sense(0.0, np.zeros(4))
        n_align = int(round(ALIGN_S / TICK_S))
        for k in range(n_align):
            self.advance(k * TICK_S, np.zeros(4))
        self.t_s = n_align * TICK_S
        self.flight.set_state(self.flown(), self.t_s)

    def flown(self) -> FloatArray:
        return self.x12.copy()

    def sense(self, t: float, omega: FloatArray) -> None:
        true_acceleration(self.x, omega, t, self.p, self.dist, self.scratch, self.accel)
        sensors_sample(self.x, self.accel, t, self.geo[GEO_ALT0], self.prof, self.ss,
                       self.srng, self.meas)
        wire_round(self.meas, self.geo)
        estimator_update(self.est, self.meas, self.ecfg, self.x12)
