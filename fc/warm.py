"""Compile and cache the flight controller's kernels (run by ``python -m groundstation.warm``
at install): the controller, the attitude loop, the guidance, the estimator and its
bookkeeping (fc.core.sample_book), the compiled step (common.hil) and the log record
(fc.vehicle.record)."""

from __future__ import annotations

import sys

from common.frames import DEFAULT_HOME, LocalTangentPlane
from common.hil import warm_fc_kernels
from fc.vehicle.estimation import Estimation
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer


def main() -> int:
    Flight(ParamRegistry(), DEFAULT_HOME).warm_up()
    Estimation(ParamRegistry(), LocalTangentPlane(DEFAULT_HOME)).warm_up()
    warm_fc_kernels()
    RecordFramer().warm_up()
    return 0


if __name__ == "__main__":
    sys.exit(main())
