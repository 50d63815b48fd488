"""Compile and cache the flight controller's kernels (run by ``python -m groundstation.warm``
at install): the controller, the attitude loop, the guidance, the estimator and its
bookkeeping (fc.core.sample_book), the compiled step (common.hil) and the log record
(fc.vehicle.record)."""

from __future__ import annotations

import sys

import numpy as np

from common import measurements as ms
from common.frames import DEFAULT_HOME
from common.hil import warm_fc_kernels
from fc.core import sample_book
from fc.core.estimator import EstimatorConfig, estimator_update, new_estimator_state
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer


def main() -> int:
    Flight(ParamRegistry(), DEFAULT_HOME).warm_up()
    est, meas = new_estimator_state(), ms.new_measurement()
    estimator_update(est, meas, EstimatorConfig().as_array(), np.zeros(12))
    sample_book.book_sample(meas, est, sample_book.new_book(), np.zeros(sample_book.N_CONST))
    sample_book.latch_convergence(est, sample_book.new_book())
    warm_fc_kernels()
    RecordFramer().warm_up()
    return 0


if __name__ == "__main__":
    sys.exit(main())
