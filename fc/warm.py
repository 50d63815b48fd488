"""Compile and cache the flight controller's kernels (run by ``python -m groundstation.warm``
at install): the controller, the attitude loop, the guidance, the estimator and its
bookkeeping (fc.core.sample_book), the compiled step (common.hil), the log record
(fc.vehicle.record) and the compiled lockstep loop (fc.vehicle.burst)."""

from __future__ import annotations

import sys

from common import mavlink as ml
from common.frames import DEFAULT_HOME, LocalTangentPlane
from common.hil import warm_fc_kernels
from fc.vehicle.burst import FcBurst
from fc.vehicle.estimation import Estimation
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import build_vehicle


def main() -> int:
    Flight(ParamRegistry(), DEFAULT_HOME).warm_up()
    Estimation(ParamRegistry(), LocalTangentPlane(DEFAULT_HOME)).warm_up()
    warm_fc_kernels()
    RecordFramer().warm_up()
    FcBurst().warm_up(build_vehicle(ParamRegistry(), MissionStore(None), DEFAULT_HOME, 1,
                                    ml.MemoryLink(1, 1, name="warm")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
