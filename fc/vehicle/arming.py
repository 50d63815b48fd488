"""The arming checks, in one place, as PX4's HealthAndArmingChecks makes them.

One declared table (:data:`CHECKS`): each check has a name, the parameter that controls it
(PX4's COM_ARM_* name where PX4 has one; None: always on) and a function of the vehicle
that says why it fails now, or None. :func:`evaluate` runs the table once and its answer
feeds everything that tells whether the vehicle may arm, so they agree at every moment:

- SYS_STATUS (fc.vehicle.streams): the pre-arm bit (no blocking failure) and the health
  bits each failure clears (a sensor's, the AHRS, the geofence, the log);
- the ARM command (fc.vehicle.vehicle ``arm``): refused with DENIED and the first failure
  as STATUSTEXT ``Preflight Fail: <reason>`` (PX4's words).

A force arm (param2 21196, PX4's) skips the checks a pilot may override, not the ones the
controller cannot fly without (plant state, gains). A crash since the last reboot refuses
arming (COM_ARM_CRASH) until a reboot or a force arm clears it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from common.mavlink.modes import MISSION
from fc.core import estimator as ekf
from fc.core.mission_nav import nav_items
from fc.vehicle import estimation as es

PREFLIGHT_FAIL = "Preflight Fail: "
"""PX4's prefix of an arming refusal's STATUSTEXT."""
LOG_WARN, LOG_ENFORCE = 1, 2  # COM_ARM_SDCARD's values, PX4's: 1 warn, 2 refuse


class ArmSource(Protocol):
    """What the checks read of a vehicle (fc.vehicle.vehicle.Vehicle)."""

    flight: Any
    estimation: Any
    failsafes: Any
    registry: Any
    store: Any
    log: Any
    home: Any

    def plant_alive(self) -> bool: ...


@dataclass(frozen=True)
class ArmCheck:
    """One check: ``name``; ``param`` that switches it (off at 0; None: always on; for a
    level parameter the check refuses from ``refuses_at``, below it only warns); ``why``
    the reason it fails now or None; ``bits`` the SYS_STATUS health bits a failure clears;
    ``forceable``: a force arm skips it."""

    name: str
    param: str | None
    why: Callable[[ArmSource], str | None]
    bits: int = 0
    forceable: bool = True
    refuses_at: int = 1


@dataclass
class Failure:
    name: str
    reason: str
    bits: int
    refuses: bool  # False: a warning only (COM_ARM_SDCARD 1)
    forceable: bool


@dataclass
class Evaluation:
    """The checks' answer at one moment."""

    failures: list[Failure] = field(default_factory=list)

    def refusal(self, force: bool = False) -> str | None:
        """The first failure that refuses arming (``force``: of those a force arm keeps)."""
        return next((f.reason for f in self.failures if f.refuses and not (
            force and f.forceable)), None)

    @property
    def armable(self) -> bool:
        return self.refusal() is None

    @property
    def unhealthy_bits(self) -> int:
        bits = 0
        for f in self.failures:
            bits |= f.bits
        return bits

    def warnings(self) -> list[str]:
        return [f.reason for f in self.failures if not f.refuses]


# --- the checks --------------------------------------------------------------------------

def _plant(v: ArmSource) -> str | None:
    return None if v.plant_alive() and v.flight.have_state else "no state from the plant"


def _gains(v: ArmSource) -> str | None:
    why: str | None = v.flight.gains_problem()
    return None if why is None else f"gains not valid: {why}"


def _home(v: ArmSource) -> str | None:
    h = v.home
    ok = h is not None and math.isfinite(h.lat_deg) and math.isfinite(h.lon_deg)
    return None if ok else "home position not set"


_SENSORS = ((es.GYRO_BIT, "gyro"), (es.ACCEL_BIT, "accelerometer"),
            (es.MAG_BIT, "magnetometer"), (es.BARO_BIT, "barometer"), (es.GPS_BIT, "GPS"))


def _sensors(v: ArmSource) -> str | None:
    """Every sensor the estimator uses present and healthy (fc.vehicle.estimation)."""
    present, healthy = v.estimation.health(v.flight.t_s)
    for bit, name in _SENSORS:
        if not healthy & bit:
            return f"{name} {'not healthy' if present & bit else 'missing'}"
    return None


def estimate_not_aligned(v: ArmSource) -> str | None:
    """Why the estimate's attitude, velocity and position are not valid and converged yet;
    None once they are (the arming check, and when home is set: fc.vehicle.vehicle)."""
    est = v.estimation
    if not est.flag(ekf.ES_INIT):
        return "attitude estimate not aligned (EKF initialising)"
    if not est.flag(ekf.ES_GPS_AIDED) or est.flag(ekf.ES_DEAD_RECKONING):
        return "horizontal position and velocity not valid (no GPS fused)"
    if not est.converged():
        return "estimate not converged yet (EKF aligning)"
    return None


def _ratio_check(index: int, param: str, what: str) -> Callable[[ArmSource], str | None]:
    """An innovation test: the filtered test ratio (fc.vehicle.estimation) under ``param``."""
    def check(v: ArmSource) -> str | None:
        ratio = v.estimation.filtered_ratio(index)
        limit = float(v.registry.get(param))
        return None if ratio <= limit else \
            f"{what} estimate not stable (test ratio {ratio:.2f} > {param} {limit:g})"
    check.__name__ = f"_{param.lower()}"
    return check


def _fence(v: ArmSource) -> str | None:
    why: str | None = v.failsafes.arm_problem()
    return why


def _mission(v: ArmSource) -> str | None:
    """A valid mission, when required (COM_ARM_MIS_REQ) or arming in mission mode."""
    if not v.registry.get("COM_ARM_MIS_REQ") and v.flight.mode != MISSION:
        return None
    mission = v.store.get()
    if not mission:
        return "no valid mission (none uploaded)"
    try:
        nav_items(mission, v.home)
    except ValueError as exc:
        return f"mission not valid: {exc}"
    return None


def _log(v: ArmSource) -> str | None:
    return None if v.log.healthy() else "log not writable (disk full or failing)"


def _crash(v: ArmSource) -> str | None:
    return "crashed since the last reboot" \
        if v.failsafes.crashed_since_boot else None


_EKF = "EKF2_EN"  # flying on the true state (0) the estimator's checks do not apply
CHECKS: tuple[ArmCheck, ...] = (
    ArmCheck("plant state", None, _plant, forceable=False),
    ArmCheck("gains", None, _gains, forceable=False),
    ArmCheck("home", None, _home),
    ArmCheck("sensors", _EKF, _sensors),
    ArmCheck("estimate", _EKF, estimate_not_aligned, bits=es.AHRS_BIT),
    ArmCheck("velocity innovation", "COM_ARM_EKF_VEL",
             _ratio_check(ekf.TR_VEL, "COM_ARM_EKF_VEL", "velocity"), bits=es.AHRS_BIT),
    ArmCheck("position innovation", "COM_ARM_EKF_POS",
             _ratio_check(ekf.TR_POS_H, "COM_ARM_EKF_POS", "horizontal position"),
             bits=es.AHRS_BIT),
    ArmCheck("height innovation", "COM_ARM_EKF_HGT",
             _ratio_check(ekf.TR_POS_V, "COM_ARM_EKF_HGT", "height"), bits=es.AHRS_BIT),
    ArmCheck("yaw innovation", "COM_ARM_EKF_YAW",
             _ratio_check(ekf.TR_MAG, "COM_ARM_EKF_YAW", "heading"), bits=es.AHRS_BIT),
    ArmCheck("geofence", "GF_ACTION", _fence),
    ArmCheck("mission", None, _mission),
    ArmCheck("log", "COM_ARM_SDCARD", _log, refuses_at=LOG_ENFORCE),
    ArmCheck("crash", "COM_ARM_CRASH", _crash),
)
"""Every arming check, in the order their failures are told."""
_INNOVATION = frozenset({"velocity innovation", "position innovation", "height innovation",
                         "yaw innovation"})


def _level(v: ArmSource, check: ArmCheck) -> int:
    """How the check's parameter sets it: 0 off, else its level (1 for an on/off one); an
    innovation test is on while the EKF is flown and its limit positive."""
    if check.param is None:
        return check.refuses_at
    value = float(v.registry.get(check.param))
    if check.name in _INNOVATION:
        return check.refuses_at if value > 0 and v.estimation.use_ekf else 0
    if check.param == _EKF:
        return check.refuses_at if v.estimation.use_ekf else 0
    return int(value)


def evaluate(v: ArmSource) -> Evaluation:
    """Every check of :data:`CHECKS` on the vehicle now (the one evaluation)."""
    out = Evaluation()
    for check in CHECKS:
        level = _level(v, check)
        if level <= 0:
            continue
        why = check.why(v)
        if why is not None:
            out.failures.append(Failure(check.name, why, check.bits,
                                        level >= check.refuses_at, check.forceable))
    return out
