"""fc.vehicle.estimation.Estimation.converged: latched once the filter has converged (as
PX4's EKF2 latches its tilt and yaw alignment), so the pre-arm answer does not flicker
with ES_CONVERGED at its threshold; cleared when the filter starts again. The flags are
set by hand here: what is asserted is the latch, not the filter."""

from __future__ import annotations

from common.frames import DEFAULT_HOME, LocalTangentPlane
from fc.core import estimator as ekf
from fc.vehicle.estimation import AHRS_BIT, Estimation
from fc.vehicle.params import ParamRegistry


def _estimation() -> Estimation:
    return Estimation(ParamRegistry(None), LocalTangentPlane(DEFAULT_HOME))


def test_once_converged_it_stays_so_while_the_flag_flickers() -> None:
    e = _estimation()
    assert not e.converged()
    e.est[ekf.ES_INIT] = 1.0
    assert not e.converged()  # initialised, not converged yet
    e.est[ekf.ES_CONVERGED] = 1.0
    assert e.converged()
    e.est[ekf.ES_CONVERGED] = 0.0  # a sigma just over its limit between two GPS fixes
    assert e.converged()
    assert e.health(0.0)[1] & AHRS_BIT  # SYS_STATUS says the same as the arming check


def test_a_filter_starting_again_clears_it() -> None:
    e = _estimation()
    e.est[ekf.ES_INIT] = e.est[ekf.ES_CONVERGED] = 1.0
    assert e.converged()
    e.restart()  # a new filter (after an IMU loss or a crash)
    assert not e.converged()
    e.est[ekf.ES_INIT] = e.est[ekf.ES_CONVERGED] = 1.0
    assert e.converged()
    e.est[ekf.ES_INIT] = e.est[ekf.ES_CONVERGED] = 0.0  # the kernel started it again
    assert not e.converged()
    e.est[ekf.ES_INIT] = 1.0
    assert not e.converged()


def test_a_step_converged_between_two_questions_is_not_missed(monkeypatch) -> None:
    """ES_CONVERGED up on one step only, down again before anything asks (the step just
    after a GPS fix, with SYS_STATUS and the arming check asking at other phases of the GPS
    period): the latch has it, from the step itself."""
    from fc.vehicle import estimation

    flags = iter([(1.0, 0.0), (1.0, 1.0), (1.0, 0.0), (1.0, 0.0)])

    def one_step(est, meas, cfg, x12) -> None:
        est[ekf.ES_INIT], est[ekf.ES_CONVERGED] = next(flags)

    monkeypatch.setattr(estimation, "take_sensor", lambda msg, meas: True)
    monkeypatch.setattr(estimation.ekf, "estimator_update", one_step)
    e = _estimation()
    for _ in range(4):
        assert e.take(object(), [])
    assert not e.flag(ekf.ES_CONVERGED)
    assert e.converged()
