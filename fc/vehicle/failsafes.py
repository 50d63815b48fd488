"""Every failsafe decision of the FC, in one place, as small state machines fed by the vehicle
(fc.vehicle.vehicle) with times and positions; they read no clock and do no I/O, and act on
the flight (fc.vehicle.flight) or return the (MAV_SEVERITY, text) lines to report.
What each action parameter's values mean is declared with the parameter
(common.parameters: ``NAV_DLL_ACT``, ``GF_ACTION``); :class:`FailsafeAction` is what they
are flown as, taken by name.

- GCS link loss (``NAV_DLL_ACT``, after ``COM_DL_LOSS_T`` s without a GCS heartbeat, wall
  time since the GCS lives in wall time). The default is none, as in PX4 and ArduPilot
  (FS_GCS_ENABLE 0): a failsafe is the operator's choice.
- Geofence (``GF_ACTION`` when the vehicle is farther than ``GF_MAX_HOR_DIST`` m from home
  horizontally or higher than ``GF_MAX_VER_DIST`` m; 0 = that limit off; or when it breaks
  a zone of the uploaded fence, mission_type FENCE; the geometry is fc.core.geofence).
  With GF_ACTION set, arming outside the fence is refused.
- Offboard loss (``COM_OF_LOSS_T`` s, wall time, without a setpoint while in OFFBOARD): hold.
- Plant state stale (real time, armed, state older than ``COM_STALE_T``): report, LAND,
  and a blind descent every tick without state (fc.vehicle.flight.Flight.blind_descent);
  fresh state again continues the landing closed-loop. In lockstep a silent plant is
  paused, never stale.
- Plant lost (armed): disarm, motors stopped. In real time after ``COM_PLNT_LOSS_T`` s
  without state (wall time: the plant's physics run on the wall clock, so its silence is
  the loss). In lockstep the plant waits for each of our answers and we for its state: a
  silent plant may only be slow (descheduled on a loaded host, stopped), and PX4 simply
  waits for a lockstep simulator. So in lockstep the plant is lost only when it has been
  silent for ``COM_PLNT_LOSS_T`` *and* the process has evidence it is gone (its port
  refuses datagrams: fc.process.PlantProbe); a live plant, however slow, is waited for
  (:class:`LockstepLoss`), and so is one hung with its port open: its sim time stands
  still, the vehicle with it.
- Flying the EKF (EKF2_EN 1, fc.vehicle.estimation): IMU lost for ``COM_IMU_LOSS_T``: LAND
  by a blind descent (the controller has no attitude to fly on), disarmed on the ground;
  GPS lost for ``COM_POS_FS_DELAY``: LAND on dead reckoning (``check_estimate``).
- On-board log health: a failing disk (logging stopped) is told once, a slow one (records
  dropped) at most every ``LOG_TEXT_EVERY_S``.
- Attitude failure, PX4's failure detector (commander/failure_detector): armed, |roll| past
  ``FD_FAIL_R`` or |pitch| past ``FD_FAIL_P`` (deg; 0 disables one) without a break for
  ``FD_FAIL_R_TTRI`` / ``FD_FAIL_P_TTRI`` s of sim time. What follows is PX4's
  (commander/failsafe checkStateAndMode): within the take-off window (``COM_SPOOLUP_TIME``
  + 3 s of sim time after the arm) disarm, the motors stopped (PX4's lockdown), and the
  vehicle is reported crashed; later in flight a warning, once per excursion, the vehicle
  armed and its mode unchanged, unless ``CBRK_FLIGHTTERM`` is set off its key (flight
  termination on): then the flight is terminated, motors off and disarmed, reported
  crashed. The angles are PX4's: the Euler roll and pitch (NED) of the attitude, roll in
  (-180, 180] deg and pitch in [-90, 90].
- A crash the plant reports (common.hil): report it; disarm once the vehicle is on the
  ground (at once if it is: our plant puts a crashed vehicle down), never in the air. A
  crashed vehicle's HEARTBEAT says MAV_STATE_EMERGENCY until it is armed again, and
  arming is refused (``crashed_since_boot``, fc.vehicle.arming's COM_ARM_CRASH) until a
  reboot or a force arm (the plant lets the vehicle fly again once the FC has disarmed
  and armed). Disarmed, the estimator is restarted once the crashed vehicle has been at
  rest for ``CRASH_REST_S`` (by the IMU; PX4's EKF2 resets on the ground): its estimate
  went through the impact. It aligns again as at boot, so the vehicle reports a true
  position and is ready (but for the crash flag) a few sim seconds later.
"""

from __future__ import annotations

import enum
import errno
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from common import mavlink as ml
from common.mavlink.modes import LAND
from common.parameters import FLIGHTTERM_OFF_KEY, GfAction, NavDllAct
from common.state_layout import X_PHI, X_THETA
from fc.core.geofence import Zone, fence_violation, local_zones
from fc.vehicle.flight import STALE_THRUST_FRAC, Flight
from fc.vehicle.stores import FenceStore

LOG_TEXT_EVERY_S = 10.0
CRASH_REST_S = 1.0  # disarmed after a crash: at rest this long (sim s), a new estimator
TAKEOFF_WINDOW_AFTER_SPOOLUP_S = 3.0  # PX4: the take-off window is arm + spool-up + this

Text = tuple[int, str]
"""A line to report: (MAV_SEVERITY, text)."""


class FailsafeAction(enum.StrEnum):
    """What a failsafe does; the value is how texts name it. NAV_DLL_ACT and GF_ACTION
    values map here by their choice names (:func:`action_of`)."""

    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"
    DISARM = "disarm"
    TERMINATE = "terminate"  # flight termination: motors off, disarmed (no parameter names it)


def action_of(choice: enum.IntEnum) -> FailsafeAction:
    """The action a value of an action parameter (a ``NavDllAct`` or ``GfAction``) names:
    the action of its choice name (common.parameters)."""
    return FailsafeAction[choice.name]


@dataclass
class GcsLinkMonitor:
    """Fires once when no GCS heartbeat came for ``timeout_s``; re-arms when one comes back."""

    timeout_s: float
    action: FailsafeAction = FailsafeAction.NONE
    last_heartbeat_s: float = -math.inf
    lost: bool = False

    def heartbeat(self, now_s: float) -> bool:
        """Record a GCS heartbeat; True if this one ends a loss (the link is back)."""
        back = self.lost
        self.last_heartbeat_s = now_s
        self.lost = False
        return back

    def check(self, now_s: float, armed: bool) -> FailsafeAction | None:
        """The action to take now (once per loss), or None. A link never seen is not lost:
        a vehicle nobody attached to flies its mission."""
        if self.lost or not math.isfinite(self.last_heartbeat_s):
            return None
        if now_s - self.last_heartbeat_s > self.timeout_s:
            self.lost = True
            return self.action if armed and self.action != FailsafeAction.NONE else None
        return None


@dataclass
class Geofence:
    """A cylinder about home: horizontal radius and ceiling (m, ENU), 0 disables a limit;
    and the zones of an uploaded fence (ENU m about home, fc.core.geofence)."""

    max_hor_m: float = 0.0
    max_ver_m: float = 0.0
    action: FailsafeAction = FailsafeAction.NONE
    breached: bool = False
    zones: tuple[Zone, ...] = ()

    def violation(self, pos_enu_m: tuple[float, float, float],
                  home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str | None:
        """Why the vehicle at ``pos_enu_m`` is outside the fence now, or None (no state)."""
        return fence_violation(pos_enu_m[0] - home_enu_m[0], pos_enu_m[1] - home_enu_m[1],
                               pos_enu_m[2] - home_enu_m[2], self.max_hor_m, self.max_ver_m,
                               self.zones)

    def breach(self, pos_enu_m: tuple[float, float, float],
               home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str | None:
        """Why the vehicle is outside the fence, or None. Fires once per excursion: again
        only after the vehicle has been back inside."""
        why = self.violation(pos_enu_m, home_enu_m)
        if why is None:
            self.breached = False
            return None
        if self.breached:
            return None
        self.breached = True
        return why


class WallClockLoss:
    """Real time (and a vehicle no process has told otherwise): the plant is lost after
    COM_PLNT_LOSS_T s without state, wall time."""

    def lost(self, silent_s: float, loss_s: float) -> bool:
        return silent_s >= loss_s


@dataclass
class LockstepLoss:
    """Lockstep: a plant silent for COM_PLNT_LOSS_T s is lost only if ``gone()`` says so
    (the process's evidence that it has exited); a live one, however slow, is waited for.
    ``gone`` is asked only then: armed, silent that long, not yet reported."""

    gone: Callable[[], bool]

    def lost(self, silent_s: float, loss_s: float) -> bool:
        return silent_s >= loss_s and self.gone()


@dataclass
class PlantMonitor:
    """When plant state last came (wall s), the stale / lost spells it caused, and how a
    silence is judged (``loss``: :class:`WallClockLoss` or :class:`LockstepLoss`)."""

    last_state_wall_s: float = -math.inf
    stale_since_wall_s: float | None = None  # real time: stale since (the last state)
    stale_spells: int = 0
    lost_reported: bool = False
    loss: WallClockLoss | LockstepLoss = field(default_factory=WallClockLoss)


@dataclass
class AttitudeFailure:
    """PX4's attitude failure detector: each of |roll| > ``max_roll_rad`` and |pitch| >
    ``max_pitch_rad`` (0 = that check off) must hold without a break for its trigger time
    (PX4's hysteresis from false to true; back to false at once). Fed sim seconds; the
    limits are set through :meth:`configure` (or the constructor)."""

    max_roll_rad: float = math.radians(60.0)
    max_pitch_rad: float = math.radians(60.0)
    roll_ttri_s: float = 0.3
    pitch_ttri_s: float = 0.3
    roll_since_s: float | None = None
    pitch_since_s: float | None = None
    cos_tilt_min: float = 2.0  # cos of the least tilt either check can fire at (2: off)
    reported: bool = False  # this excursion's failure has been told

    def __post_init__(self) -> None:
        self.configure(self.max_roll_rad, self.max_pitch_rad, self.roll_ttri_s,
                       self.pitch_ttri_s)

    def configure(self, max_roll_rad: float, max_pitch_rad: float, roll_ttri_s: float,
                  pitch_ttri_s: float) -> None:
        self.max_roll_rad, self.max_pitch_rad = max_roll_rad, max_pitch_rad
        self.roll_ttri_s, self.pitch_ttri_s = roll_ttri_s, pitch_ttri_s
        # cos(tilt) = cos(roll) cos(pitch), so tilt >= min(|roll|, 90 deg) and >= |pitch|:
        # below the least limit (90 deg at most) neither angle can be past its own.
        limits = [a for a in (max_roll_rad, max_pitch_rad) if a > 0.0]
        self.cos_tilt_min = math.cos(min(*limits, math.pi / 2)) if limits else 2.0

    def reset(self) -> None:
        """Not judged (disarmed): no excursion."""
        self.roll_since_s = self.pitch_since_s = None
        self.reported = False

    def update(self, t_s: float, phi: float, theta: float) -> str | None:
        """One attitude sample (core Euler ENU/FLU, rad) at sim time ``t_s``: the failure
        in words (angle, limit, how long) at the first sample it is due, else None. Told
        once an excursion: again only after both angles have been within their limits."""
        if math.cos(phi) * math.cos(theta) > self.cos_tilt_min:  # the common case
            self.reset()
            return None
        # PX4's Euler angles of the attitude (matrix::Eulerf from the rotation matrix):
        # NED roll = phi, pitch = -theta, brought into (-pi, pi] and [-pi/2, pi/2].
        c = math.cos(theta)
        roll = math.atan2(math.sin(phi) * c, math.cos(phi) * c)
        pitch = math.asin(max(-1.0, min(1.0, -math.sin(theta))))
        self.roll_since_s, roll_due = _held(self.roll_since_s, t_s, roll, self.max_roll_rad,
                                            self.roll_ttri_s)
        self.pitch_since_s, pitch_due = _held(self.pitch_since_s, t_s, pitch,
                                              self.max_pitch_rad, self.pitch_ttri_s)
        if self.roll_since_s is None and self.pitch_since_s is None:
            self.reported = False  # the excursion is over
        if self.reported:
            return None
        for due, name, angle, lim, since in (
                (roll_due, "roll", roll, self.max_roll_rad, self.roll_since_s),
                (pitch_due, "pitch", pitch, self.max_pitch_rad, self.pitch_since_s)):
            if due and since is not None:
                self.reported = True
                return (f"{name} {math.degrees(angle):.0f} deg past FD_FAIL_{name[0].upper()} "
                        f"{math.degrees(lim):.0f} deg for {t_s - since:.2f} s")
        return None


def _held(since_s: float | None, t_s: float, angle: float, lim: float,
          ttri_s: float) -> tuple[float | None, bool]:
    """(since when |angle| has been past ``lim`` (None: it is not), whether for ``ttri_s``)."""
    if not (lim > 0.0 and abs(angle) > lim):
        return None, False
    since_s = t_s if since_s is None else since_s
    return since_s, t_s - since_s >= ttri_s - 1e-9


@dataclass
class CrashState:
    """A crash since the last arm: ``active`` (from either source), ``plant_reported``
    (the plant's report taken: its repeats are not told again)."""

    active: bool = False
    plant_reported: bool = False
    disarm_on_ground: bool = False  # reported in the air: disarmed once on the ground
    estimator_restarted: bool = False  # at rest after it, the estimator started again


@dataclass
class LogHealth:
    """What the operator has been told about the on-board log."""

    error_reported: bool = False
    drops_reported: int = 0
    text_due_s: float = 0.0


BLIND_GROUND_M = 0.15  # IMU lost: on the ground below this baro height (m above home)
BLIND_DESCENT_MAX_S = 60.0  # ... or after this long descending blind (sim s)
BLIND_DESCENT_MPS = 0.7  # IMU lost: the descent speed held by the GPS's climb rate
BLIND_DESCENT_GAIN = 2.0  # 1/s: thrust change per m/s of speed error (as a share of g)


@dataclass
class EstimateLoss:
    """Flying the EKF: since when the IMU or the GPS has been lost (sim s; None: not)."""

    imu_lost_since_s: float | None = None
    gps_lost_since_s: float | None = None
    grounded_since_s: float | None = None
    realigning: bool = False  # the IMU came back: a new filter aligns, the descent goes on


class Failsafes:
    """The failsafes of one vehicle, configured from its parameters, acting on its flight.

    The vehicle calls ``gcs_heartbeat`` for every GCS heartbeat, ``check_link`` from its
    GCS poll (wall time), ``check_offboard`` and ``check_attitude`` before and
    ``check_fence`` after each control tick, the plant methods (``state_arrived``,
    ``plant_crashed``, ``stale_tick``, ``check_plant_lost``) as state comes or does not, and
    ``check_log`` with the log's health; each returns the (MAV_SEVERITY, text) lines to
    report. A lockstep process sets ``plant.loss`` to a :class:`LockstepLoss`.

    ``fences`` is the FC's fence store (fc.vehicle.stores.FenceStore, the mission store's
    ``fence``), handed in. Arming outside the fence is refused by fc.vehicle.arming
    (:meth:`arm_problem`)."""

    def __init__(self, registry: Any, flight: Flight, fences: FenceStore) -> None:
        self.registry = registry
        self.flight = flight
        self.link = GcsLinkMonitor(1.0)
        self.fence = Geofence()
        self.fences = fences
        self.plant = PlantMonitor()
        self.log = LogHealth()
        self.attitude = AttitudeFailure()
        self.crash = CrashState()
        self.estimate = EstimateLoss()
        self._fence_version = -1
        # A crash since this FC started: arming refused until a reboot or a force arm.
        self.crashed_since_boot = False
        self.reload()

    def _sync_zones(self) -> None:
        """Take up a newly uploaded fence (the store counts its changes)."""
        if self.fences.version != self._fence_version:
            self._fence_version = self.fences.version
            self.fence.zones = local_zones(self.fences.get(), self.flight.home)

    def _pos(self) -> tuple[float, float, float]:
        pos = self.flight.x
        return (float(pos[3]), float(pos[4]), float(pos[5]))

    def fence_status(self) -> tuple[bool, bool]:
        """(a fence acts: GF_ACTION set and a limit or zone, the vehicle is inside it) for
        SYS_STATUS. Outside means: the last check found a breach, or, disarmed (not
        checked then), the vehicle stands outside."""
        self._sync_zones()
        f = self.fence
        acts = f.action != FailsafeAction.NONE and bool(f.zones or f.max_hor_m > 0
                                                        or f.max_ver_m > 0)
        if not acts:
            return False, True
        inside = not f.breached if self.flight.armed else f.violation(self._pos()) is None
        return True, inside

    def arm_problem(self) -> str | None:
        """Why arming is refused by the fence (GF_ACTION set, vehicle outside it), or None."""
        if self.fence.action == FailsafeAction.NONE:
            return None
        self._sync_zones()
        why = self.fence.violation(self._pos())
        return None if why is None else f"outside the geofence: {why}"

    def reload(self) -> None:
        r = self.registry
        self.link.timeout_s = r.get("COM_DL_LOSS_T")
        self.link.action = action_of(NavDllAct(int(r.get("NAV_DLL_ACT"))))
        self.fence.max_hor_m = r.get("GF_MAX_HOR_DIST")
        self.fence.max_ver_m = r.get("GF_MAX_VER_DIST")
        self.fence.action = action_of(GfAction(int(r.get("GF_ACTION"))))
        self.attitude.configure(math.radians(r.get("FD_FAIL_R")),
                                math.radians(r.get("FD_FAIL_P")), r.get("FD_FAIL_R_TTRI"),
                                r.get("FD_FAIL_P_TTRI"))

    def _apply(self, action: FailsafeAction) -> str:
        f = self.flight
        actions: dict[FailsafeAction, Callable[[], str | None]] = {
            FailsafeAction.HOLD: f.hold, FailsafeAction.LAND: f.land, FailsafeAction.RTL: f.rtl,
            FailsafeAction.DISARM: lambda: f.disarm(force=True)}
        outcome = actions.get(action)
        if outcome is None:
            return "no action"
        why = outcome()
        return str(action) if why is None else f"{action} refused: {why}"

    def gcs_heartbeat(self, now_s: float) -> list[Text]:
        if self.link.heartbeat(now_s):
            return [(ml.MAV_SEVERITY_INFO, "GCS link regained")]
        return []

    def check_link(self, now_s: float) -> list[Text]:
        action = self.link.check(now_s, self.flight.armed)
        if action is None:
            return []
        done = self._apply(action)
        return [(ml.MAV_SEVERITY_CRITICAL, f"GCS link lost {self.link.timeout_s:g} s: {done}")]

    def check_offboard(self, now_wall_s: float) -> list[Text]:
        """Before a control tick: OFFBOARD without a setpoint for COM_OF_LOSS_T: hold."""
        f = self.flight
        if not f.armed or not f.offboard_lost(now_wall_s):
            return []
        f.hold()
        return [(ml.MAV_SEVERITY_WARNING, "Offboard setpoints lost: holding")]

    # --- attitude failure and crashes ---------------------------------------------------
    def check_attitude(self) -> list[Text]:
        """Before a control tick, on the state just taken: the attitude failure detector
        (armed only), answered by :meth:`attitude_action`. Armed again after a crash: the
        crash is over."""
        f = self.flight
        if not f.armed:
            self.attitude.reset()
            return []
        if self.crash.disarm_on_ground:
            if f.grounded():
                f.disarm(force=True)
                self.crash.disarm_on_ground = False
                return [(ml.MAV_SEVERITY_EMERGENCY, "Vehicle crashed: on the ground: disarmed")]
        elif self.crash.active:
            self.crash = CrashState()
        phi, theta = float(f.x[X_PHI]), float(f.x[X_THETA])
        why = self.attitude.update(f.t_s, phi, theta)
        if why is None:
            return []
        action = self.attitude_action()
        if action == FailsafeAction.WARN:
            return [(ml.MAV_SEVERITY_CRITICAL,
                     f"Attitude failure: {why} (flight termination off: flying on)")]
        f.disarm(force=True)
        self.crash.active = self.crashed_since_boot = True
        if action == FailsafeAction.TERMINATE:
            return [(ml.MAV_SEVERITY_EMERGENCY,
                     f"Attitude failure: {why}: flight terminated, motors off")]
        return [(ml.MAV_SEVERITY_EMERGENCY, f"Attitude failure: {why}: disarmed")]

    def attitude_action(self) -> FailsafeAction:
        """What an attitude failure does now, as PX4's checkStateAndMode decides: DISARM
        within the take-off window (sim s since the arm), else TERMINATE if CBRK_FLIGHTTERM
        is off its key, else WARN."""
        f = self.flight
        window_s = float(self.registry.get("COM_SPOOLUP_TIME")) + TAKEOFF_WINDOW_AFTER_SPOOLUP_S
        if f.t_s - f.armed_at_s < window_s:
            return FailsafeAction.DISARM
        if int(self.registry.get("CBRK_FLIGHTTERM")) != FLIGHTTERM_OFF_KEY:
            return FailsafeAction.TERMINATE
        return FailsafeAction.WARN

    def plant_crashed(self, reason: str, truth: Any = None) -> list[Text]:
        """The plant's crash report (common.hil) with the state just taken, told once a
        crash: a vehicle on the ground is disarmed; one still in the air flies on and is
        disarmed when it is on the ground (as PX4, which never disarms a multicopter in the
        air for a crash: its land detector ends the flight). On the ground by the plant's
        own state that came with its report (``truth``) or by the state flown: flying the
        EKF, the estimate went through the impact and may read the vehicle metres up while
        the plant has put it down."""
        c = self.crash
        if c.plant_reported:
            return []
        c.active = c.plant_reported = self.crashed_since_boot = True
        f = self.flight
        if not f.armed:
            return [(ml.MAV_SEVERITY_EMERGENCY, f"Vehicle crashed: {reason}")]
        if f.grounded() or (truth is not None and f.grounded(truth)):
            f.disarm(force=True)
            return [(ml.MAV_SEVERITY_EMERGENCY, f"Vehicle crashed: {reason}: disarmed")]
        c.disarm_on_ground = True
        return [(ml.MAV_SEVERITY_EMERGENCY,
                 f"Vehicle crashed: {reason}: in the air, disarming on the ground")]

    def check_crash_rest(self, est: Any, t_s: float) -> list[Text]:
        """Each control tick: crashed, disarmed and at rest for CRASH_REST_S (the IMU says
        so, fc.vehicle.estimation): the estimator starts again, once a crash (PX4's EKF2
        is reset on the ground): the old estimate went through the impact. It aligns as at
        boot; arming stays refused for the crash (COM_ARM_CRASH) until a reboot or a force
        arm."""
        c = self.crash
        if not c.active or c.estimator_restarted or self.flight.armed or \
                est.at_rest_s(t_s) < CRASH_REST_S:
            return []
        c.estimator_restarted = True
        est.restart()
        return [(ml.MAV_SEVERITY_INFO, "At rest after the crash: estimator restarted")]

    def crashed(self) -> bool:
        """Crashed and not armed since (HEARTBEAT system_status MAV_STATE_EMERGENCY)."""
        return self.crash.active and not self.flight.armed

    # --- the plant's state ---------------------------------------------------------------
    def plant_alive(self, now_wall_s: float) -> bool:
        """State came within COM_PLNT_LOSS_T (wall s): the plant is talking to us."""
        loss_s = float(self.registry.get("COM_PLNT_LOSS_T"))
        return now_wall_s - self.plant.last_state_wall_s < loss_s

    def state_arrived(self, now_wall_s: float) -> list[Text]:
        """A fresh state sample. After a stale spell the landing goes on closed-loop,
        re-planned from where the vehicle is now (it sank during the blind descent)."""
        pm = self.plant
        out: list[Text] = []
        if pm.stale_since_wall_s is not None:
            gap_ms = (now_wall_s - pm.stale_since_wall_s) * 1e3
            pm.stale_since_wall_s = None
            f = self.flight
            landing = f.armed and f.mode == LAND
            if landing:
                f.land()
            out.append((ml.MAV_SEVERITY_WARNING, f"State back after {gap_ms:.0f} ms"
                        + (": landing" if landing else "")))
        pm.last_state_wall_s = now_wall_s
        pm.lost_reported = False
        return out

    def stale_tick(self, now_wall_s: float) -> tuple[bool, list[Text]]:
        """Real time, armed, a clock tick without new state: past COM_STALE_T the state is
        stale. The first such tick reports it and switches to LAND (PX4's answer to an
        estimator failure: descend, do not wait for it); every stale tick commands the
        blind descent. (True: send the rotor commands now, the plant holds the last ones.)"""
        pm = self.plant
        age_s = now_wall_s - pm.last_state_wall_s
        if age_s < self.registry.get("COM_STALE_T"):
            return False, []
        out: list[Text] = []
        if pm.stale_since_wall_s is None:
            pm.stale_since_wall_s = pm.last_state_wall_s
            pm.stale_spells += 1
            why = self.flight.land()
            out.append((ml.MAV_SEVERITY_CRITICAL, f"State stale for {age_s * 1e3:.0f} ms: "
                        + ("landing" if why is None else why)))
        self.flight.blind_descent()
        return True, out

    def check_plant_lost(self, now_wall_s: float) -> list[Text]:
        """Armed, the plant lost (``plant.loss``: in real time no state for
        COM_PLNT_LOSS_T; in lockstep that and gone): disarmed (forced), told once. The
        caller stops the motors (real time: the plant holds the last command)."""
        pm = self.plant
        if not self.flight.armed or pm.lost_reported:
            return []
        loss_s = float(self.registry.get("COM_PLNT_LOSS_T"))
        if not pm.loss.lost(now_wall_s - pm.last_state_wall_s, loss_s):
            return []
        pm.lost_reported = True
        self.flight.disarm(force=True)
        return [(ml.MAV_SEVERITY_CRITICAL,
                 f"Plant link lost: no state for {loss_s:g} s; motors stopped")]

    # --- the estimate (EKF2_EN 1) ----------------------------------------------------------
    def check_estimate(self, est: Any, t_s: float) -> tuple[bool, list[Text]]:
        """Flying the EKF (fc.vehicle.estimation), armed, each control tick at sim ``t_s``:
        its IMU part, then (the IMU fine) its GPS part. True: fly the blind descent, the
        controller is not run.

        - IMU lost (no good sample for COM_IMU_LOSS_T): no attitude estimate, so the
          controller is not run: report, LAND, and the blind descent (True) while it lasts;
          on the ground by the barometer's height (or after the descent has had time to
          reach it) the vehicle is disarmed. The IMU back: the landing goes on closed-loop.
        - GPS lost (none fused for COM_POS_FS_DELAY): the filter dead-reckons on the IMU
          and the barometer; report and LAND (PX4's answer to a lost position in a mode
          that needs one). The GPS back is reported; the landing goes on."""
        em = self.estimate
        if not (self.flight.armed and est.use_ekf):
            em.imu_lost_since_s = em.gps_lost_since_s = None
            em.grounded_since_s = None
            em.realigning = False
            return False, []
        imu = self._check_imu(est, t_s)
        if imu is not None:
            return imu
        return False, self._check_gps(est, t_s)

    def _check_imu(self, est: Any, t_s: float) -> tuple[bool, list[Text]] | None:
        """The IMU part of :meth:`check_estimate`: (blind, texts) while the IMU is lost or
        a new filter aligns after it, and on the tick that filter is ready; None while the
        IMU is fine (the GPS part is then checked)."""
        em = self.estimate
        lost = est.imu_lost(t_s, self.registry.get("COM_IMU_LOSS_T"))
        if em.realigning and (lost or est.converged()):
            em.realigning = False  # lost again (a new loss), or the new filter is ready
            if not lost:
                em.imu_lost_since_s = em.grounded_since_s = None
                self.flight.land()
                return False, [(ml.MAV_SEVERITY_WARNING,
                                "estimator aligned again: landing closed-loop")]
        if lost or em.realigning:
            return True, self._descend_blind(est, t_s)
        if em.imu_lost_since_s is not None:
            text = (ml.MAV_SEVERITY_WARNING, f"IMU back after {t_s - em.imu_lost_since_s:.2f} "
                    "s: estimator restarted, descending blind until it has aligned")
            est.restart()
            em.realigning = True
            return True, [text]
        return None

    def _descend_blind(self, est: Any, t_s: float) -> list[Text]:
        """No attitude estimate: LAND on the first tick, the blind descent every tick, and
        disarmed once on the ground (or after BLIND_DESCENT_MAX_S)."""
        f = self.flight
        em = self.estimate
        out: list[Text] = []
        if em.imu_lost_since_s is None:
            em.imu_lost_since_s = t_s
            why = f.land()
            out.append((ml.MAV_SEVERITY_CRITICAL, "IMU lost: no attitude estimate, blind "
                        "descent: " + ("landing" if why is None else why)))
        # The descent steers its thrust by the GPS's climb rate where it has one
        # (BLIND_DESCENT_MPS), else it is the stale-state descent's 0.1 g.
        vz = est.gps_climb_rate_mps()
        frac = STALE_THRUST_FRAC if vz is None else min(1.1, max(
            0.8, 1.0 + BLIND_DESCENT_GAIN * (-BLIND_DESCENT_MPS - vz) / 9.81))
        f.blind_descent(frac)
        h = est.baro_height_m()
        grounded = h is not None and h < BLIND_GROUND_M
        em.grounded_since_s = (em.grounded_since_s or t_s) if grounded else None
        lasted = t_s - em.imu_lost_since_s
        if (em.grounded_since_s is not None and t_s - em.grounded_since_s > 1.0) or \
                lasted > BLIND_DESCENT_MAX_S:
            f.disarm(force=True)
            out.append((ml.MAV_SEVERITY_CRITICAL,
                        f"IMU lost {lasted:.1f} s: on the ground, disarmed"))
        return out

    def _check_gps(self, est: Any, t_s: float) -> list[Text]:
        """The GPS part of :meth:`check_estimate`: lost (LAND on dead reckoning) or back,
        each told once."""
        em = self.estimate
        if est.gps_lost(t_s, self.registry.get("COM_POS_FS_DELAY")):
            if em.gps_lost_since_s is None:
                em.gps_lost_since_s = t_s
                why = None if self.flight.mode == LAND else self.flight.land()
                return [(ml.MAV_SEVERITY_CRITICAL, "GPS lost: dead reckoning, "
                         + ("landing" if why is None else why))]
        elif em.gps_lost_since_s is not None:
            text = (ml.MAV_SEVERITY_WARNING, f"GPS back after {t_s - em.gps_lost_since_s:.1f} s")
            em.gps_lost_since_s = None
            return [text]
        return []

    # --- the on-board log and the fence --------------------------------------------------
    def check_log(self, error: OSError | None, dropped: int,
                  now_wall_s: float) -> list[Text]:
        """Tell the operator once when the on-board log stops (disk full or failing), and
        at most every LOG_TEXT_EVERY_S when a slow disk made it drop records."""
        lh = self.log
        if error is not None:
            if lh.error_reported:
                return []
            lh.error_reported = True
            what = "disk full" if error.errno == errno.ENOSPC else \
                f"disk error ({error.strerror or error})"
            return [(ml.MAV_SEVERITY_CRITICAL,
                     f"Log: {what}, logging stopped ({dropped} records lost)")]
        if dropped > lh.drops_reported and now_wall_s >= lh.text_due_s:
            out = [(ml.MAV_SEVERITY_WARNING, f"Log: disk too slow, {dropped - lh.drops_reported} "
                    f"records dropped ({dropped} in all)")]
            lh.drops_reported = dropped
            lh.text_due_s = now_wall_s + LOG_TEXT_EVERY_S
            return out
        return []

    def check_fence(self) -> list[Text]:
        if not self.flight.armed or self.fence.action == FailsafeAction.NONE:
            return []
        self._sync_zones()
        why = self.fence.breach(self._pos())
        if why is None:
            return []
        if self.fence.action == FailsafeAction.WARN:
            return [(ml.MAV_SEVERITY_WARNING, f"Geofence: {why}")]
        return [(ml.MAV_SEVERITY_CRITICAL, f"Geofence: {why}: {self._apply(self.fence.action)}")]
