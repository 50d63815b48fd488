"""Flight logic of the FC: arming, modes, the reference each mode flies, landing detection.

No sockets and no clock: times are sim seconds passed in by the process shell (fc.process).
Modes are PX4's (common.mavlink.modes, docs/architecture.md section 9) so MAVSDK and QGC read them.
The modes and the reference each flies (external targets shaped by
fc.core.shaping, missions by fc.core.guidance).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import HOLD, LAND, MISSION, OFFBOARD, RTL, TAKEOFF, Mode, mode_name
from common.parameters import AXES
from common.state_layout import N_STATE, X_DX, X_DZ, X_OMEGA0, X_PSI, X_X, X_Z
from fc.core.attitude import AttitudeTarget, attitude_update
from fc.core.config import configs_from_params
from fc.core.control import (
    C_DT,
    N_OUT,
    N_REF,
    O_OMEGA,
    R_ACC,
    R_POS,
    R_VEL,
    R_YAW,
    R_YAW_RATE,
    controller_update,
    new_controller_state,
)
from fc.core.guidance import (
    NAV_LAND,
    NAV_RTL,
    NAV_TAKEOFF,
    SET_SPEED,
    SET_YAW,
    T_T0,
    NavItem,
    Plan,
    hold_table,
    plan_mission,
    reference_at,
)
from fc.core.mission_nav import nav_items
from fc.core.shaping import Shaper
from fc.core.tick import (
    BAT_CONSUMED_MAH,
    BAT_CURRENT_A,
    battery_update,
    grounded,
    new_battery_state,
    plan_tick,
)
from fc.vehicle.params import ParamRegistry
from missions.model import Mission

FloatArray = npt.NDArray[np.float64]

STALE_THRUST_FRAC = 0.9
"""Blind descent (plant state stale): the share of the model's hover thrust it commands."""


@dataclass
class Battery:
    """A simple pack model (4S LiPo, 5 Ah): the current follows the rotor load, the voltage
    falls linearly with the charge used. Not a plant output: the FC's own estimate, so
    ground stations get an honest "simulated" battery rather than none.

    current_a = idle_a + load_a * sum((omega_i / omega_max)^2); charge in mAh. Its state
    (charge used, current) is an array the tick's kernel keeps (fc.core.tick BAT_*).
    """

    capacity_mah: float = 5000.0
    full_v: float = 16.8
    empty_v: float = 13.6
    idle_a: float = 0.4
    load_a: float = 12.0
    state: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.state = new_battery_state(self.idle_a)

    def update(self, dt_s: float, out: FloatArray, omega_max_radps: float) -> None:
        """One tick on the rotor speeds of the controller's outputs ``out`` (O_OMEGA)."""
        battery_update(self.state, self.idle_a, self.load_a, dt_s, out, O_OMEGA,
                       omega_max_radps)

    @property
    def consumed_mah(self) -> float:
        return float(self.state[BAT_CONSUMED_MAH])

    @property
    def current_a(self) -> float:
        return float(self.state[BAT_CURRENT_A])

    @property
    def remaining_frac(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def remaining_pct(self) -> int:
        return int(round(100 * self.remaining_frac))

    @property
    def voltage_v(self) -> float:
        return self.empty_v + (self.full_v - self.empty_v) * self.remaining_frac


@dataclass
class Events:
    """What happened in a tick that the shell reports over MAVLink."""

    texts: list[tuple[int, str]] = field(default_factory=list)  # (MAV_SEVERITY, text)
    reached: list[int] = field(default_factory=list)  # mission seqs done
    current: int | None = None  # new current mission item


class PlanPrefix(NamedTuple):
    """What a replan keeps of the plan in force (a speed change in a turn): its table until
    ``at_s`` (sim s), and the items it flies until then with their done times."""

    at_s: float
    items: list[NavItem]
    done: list[tuple[int, float]]


class Source(Enum):
    """Where :meth:`Flight.tick` takes the reference from: one at a time, each with the
    object it flies (as PX4's navigator runs one active flight task)."""

    PLAN = "plan"
    """The reference table (``Flight.table``): a mission, take-off, landing, RTL, hold,
    orbit, or a raw offboard position step (OFB_SHAPE 0)."""
    GOTO = "goto"
    """The setpoint shaper towards ``Flight.goto`` (a reposition, a braking hold)."""
    OFFBOARD_SHAPED = "offboard shaped"
    """The setpoint shaper towards the offboard setpoint (OFB_SHAPE 1)."""
    OFFBOARD_VELOCITY = "offboard velocity"
    """The held point moving with the offboard velocity (OFB_SHAPE 0)."""
    ATTITUDE = "attitude"
    """The offboard attitude setpoint (``Flight.att_target``, fc.core.attitude)."""


SHAPED_SOURCES = frozenset({Source.GOTO, Source.OFFBOARD_SHAPED})
"""The sources the shaper flies: the MPC_* envelope, and continuity when changing target."""


class SetpointKind(Enum):
    """What the last offboard setpoint asked for."""

    POSITION = "position"  # hold a point (a velocity with it: the shaper's feed-forward)
    VELOCITY = "velocity"  # the held point moves with a velocity
    ACCELERATION = "acceleration"  # an acceleration alone, flown within the limits
    ATTITUDE = "attitude"  # SET_ATTITUDE_TARGET


class GotoTarget(NamedTuple):
    """A shaped goto: where (ENU m), the yaw there (ENU rad) and the horizontal speed cap."""

    pos_enu_m: FloatArray
    yaw_rad: float
    speed_mps: float


class Flight:
    """The vehicle's flight state; :meth:`tick` runs the controller for one state sample.

    ``source`` says where the reference comes from (:class:`Source`); ``mode`` is what a
    ground station sees. The offboard setpoint (``offboard_*``) is kept whatever the mode,
    so that OFFBOARD can start from it."""

    def __init__(self, registry: ParamRegistry, home: Home) -> None:
        self.registry = registry
        self.home = home
        self.armed = False
        self.armed_at_s = -math.inf  # sim time of the last arm (the take-off window's start)
        self.mode: Mode = HOLD
        self.x = np.zeros(N_STATE)
        self.t_s = 0.0
        self.have_state = False
        self.source = Source.PLAN
        self.table: FloatArray = hold_table((0.0, 0.0, 0.0), 0.0)
        self.plan: Plan | None = None  # the plan flown, while its items are being reached
        self.plan_items_left: list[tuple[int, float]] = []
        self.on_ground = True
        # Landing detection runs from this sim time (inf: the flight does not end landing).
        self.landing_after_s = math.inf
        self.landed_since: float | None = None
        self.cstate = new_controller_state()
        self.out = np.zeros(N_OUT)
        self.ref = np.zeros(N_REF)
        # The offboard setpoint: what it asks for (None: none yet), the point held (ENU m,
        # rad) and, flying a velocity, that velocity (ENU m/s; None: the point stands) and
        # the yaw rate, rad/s.
        self.offboard_kind: SetpointKind | None = None
        self.offboard_target: tuple[FloatArray, float] | None = None
        self.offboard_vel: FloatArray | None = None
        self.offboard_yaw_rate = 0.0
        # Shaped external targets (fc.core.shaping): the offboard velocity feed-forward given
        # with a position, the yaw asked for (NaN: turn at the yaw rate).
        self.offboard_ff: FloatArray | None = None
        self.offboard_yaw_t = math.nan
        self.offboard_acc: FloatArray | None = None  # acceleration feed-forward, ENU m/s^2
        # The last goto asked (Source.GOTO flies it; kept after an attitude setpoint stops
        # the shaper outside OFFBOARD, so a speed change takes it up again).
        self.goto: GotoTarget | None = None
        self.shaper = Shaper()
        self.att_target = AttitudeTarget()  # SET_ATTITUDE_TARGET (fc.core.attitude)
        self.dt_s = 0.0
        self.battery = Battery()
        self.offboard_last_s = -math.inf
        self.mission: Mission = ()
        # The mission flown last has ended (landed, or holding at its end): PX4's
        # "Mission finished", MISSION_CURRENT's MISSION_STATE_COMPLETE.
        self.mission_finished = False
        # RTL's other destinations: the rally points, ENU east/north m (fc.vehicle.navigation).
        self.rally_enu_m: tuple[tuple[float, float], ...] = ()
        self.nav: list[NavItem] = []  # the items the plan flies (fc.vehicle.navigation)
        self.leg_limits: tuple[float, float] | None = None  # fly_nav's (m/s^2, m/s^3)
        self.reload_params()

    # --- parameters ---------------------------------------------------------------------
    def reload_params(self) -> None:
        vc = configs_from_params(self.registry.values())
        self.gains = vc.gains
        self.ctrl = vc.ctrl
        self.cfg = self.ctrl.as_array()
        self.omega_max = vc.ctrl.model.omega_max_radps
        self.guidance = vc.guidance
        self.shaper.lim = vc.shaping
        self.shape_offboard = vc.shape_offboard
        self.thr_hover = vc.values["MPC_THR_HOVER"]
        self.tilt_max = vc.ctrl.tilt_max_rad

    def gains_problem(self) -> str | None:
        for i, a in enumerate(AXES):
            if not self.gains[i] > 0.0:
                return f"SMC_LAM_{a} = {self.gains[i]:g}: every lambda must be > 0 to arm"
        return None

    # --- references -----------------------------------------------------------------------
    @property
    def pos(self) -> FloatArray:
        return self.x[X_X:X_Z + 1]

    @property
    def yaw(self) -> float:
        return float(self.x[X_PSI])

    @property
    def landing(self) -> bool:
        """The flight ends with a landing: touch-down is detected (and disarms)."""
        return self.landing_after_s < math.inf

    @property
    def shaping(self) -> bool:
        """The shaper flies the reference (a shaped target takes over from it)."""
        return self.source in SHAPED_SOURCES

    def hold_here(self) -> None:
        pos, vel, acc, yaw = self._plan_start()
        self._hold_table(pos, yaw)
        if np.any(vel != 0.0) or np.any(acc != 0.0):  # NAV_TRAJ 1, moving: brake, then hold
            self.table = plan_mission([], pos, yaw, self.t_s, self.guidance,
                                      start_vel_enu_mps=vel, start_acc_enu_mps2=acc).table
        self.landing_after_s = math.inf
        self.source = Source.PLAN
        self.goto = None

    def _plan_start(self, at_s: float | None = None
                    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """Where a new plan starts: (ENU m, ENU m/s, ENU m/s^2, rad). NAV_TRAJ 0: the vehicle's
        position at rest. NAV_TRAJ 1, in the air: the reference in force, its velocity and
        acceleration included, so a mode switch continues it (PX4's FlightTaskAuto::activate
        resets its smoothing from the last setpoint's position, velocity and acceleration);
        ``at_s``: the table's reference at that later time (a replan from the end of a turn)."""
        # Just armed (or on the ground), no reference is in force yet: the vehicle at rest.
        if self.guidance.traj == 0 or self.on_ground or not self.armed or \
                self.t_s <= self.armed_at_s:
            return self.pos.copy(), np.zeros(3), np.zeros(3), self.yaw
        ref = self.ref.copy()
        if self.source is Source.PLAN:  # the table at this tick's time, not the last tick's
            reference_at(self.table, self.t_s if at_s is None else at_s, ref)
        return (ref[R_POS:R_POS + 3].copy(), ref[R_VEL:R_VEL + 3].copy(),
                ref[R_ACC:R_ACC + 3].copy(), float(ref[R_YAW]))

    def _hold_table(self, pos_enu_m: FloatArray, yaw_rad: float) -> None:
        """The table holds one point from now; no plan is being flown."""
        self.table = hold_table(pos_enu_m, yaw_rad, self.t_s)
        self.plan = None
        self.plan_items_left = []

    def _raw_offboard_source(self) -> Source:
        """The source an unshaped offboard setpoint flies (OFB_SHAPE 0)."""
        if self.offboard_kind is SetpointKind.ATTITUDE:
            return Source.ATTITUDE
        return Source.PLAN if self.offboard_vel is None else Source.OFFBOARD_VELOCITY

    def _fly(self, items: list[NavItem], keep: PlanPrefix | None = None) -> None:
        # From the source flown until now (or from where the table is at keep.at_s).
        pos, vel, acc, yaw = self._plan_start(None if keep is None else keep.at_s)
        # In OFFBOARD (a speed change replanning a leftover plan) the setpoint still flies.
        self.source = self._raw_offboard_source() if self.mode == OFFBOARD else Source.PLAN
        self.goto = None
        old = self.table
        self.plan = plan_mission(items, pos, yaw, self.t_s if keep is None else keep.at_s,
                                 self.guidance, rally_enu_m=self.rally_enu_m,
                                 leg_limits=self.leg_limits, start_vel_enu_mps=vel,
                                 start_acc_enu_mps2=acc)
        if keep is not None:  # the old rows until keep.at_s, then the new plan
            self.plan = Plan(np.vstack([old[old[:, T_T0] < keep.at_s], self.plan.table]),
                             [*keep.done, *self.plan.item_done_s], self.plan.home_enu_m)
            items = [*keep.items, *items]
        self.nav = list(items)
        self.table = self.plan.table
        self.plan_items_left = list(self.plan.item_done_s)
        # A plan that ends with a landing: detect touch-down once its final descent begins.
        ends_landing = bool(items) and items[-1].kind in (NAV_LAND, NAV_RTL)
        self.landing_after_s = float(self.table[-1, T_T0]) if ends_landing else math.inf

    def fly_nav(self, mode: Mode, items: list[NavItem],
                leg_limits: tuple[float, float] | None = None,
                keep: PlanPrefix | None = None) -> None:
        """Fly planner items in ``mode``: goto, orbit, a speed change (fc.vehicle.navigation),
        each leg within ``leg_limits`` (acceleration m/s^2, jerk m/s^3); ``keep``: the plan
        in force is flown until ``keep.at_s`` and the items start from there."""
        self.mode = mode
        self.leg_limits = leg_limits
        try:
            self._fly(items, keep)
        finally:
            self.leg_limits = None

    # --- commands (return None if accepted, else the reason) ---------------------------------
    def arm(self, plant_alive: bool) -> str | None:
        """Arm now. The vehicle's arming checks (fc.vehicle.arming) come first; these are
        the flight's own: nothing to fly on, or gains it cannot fly."""
        if self.armed:
            return None
        if not plant_alive or not self.have_state:
            return "Arming denied: no state from the plant"
        why = self.gains_problem()
        if why:
            return "Arming denied: " + why
        self.armed = True
        self.armed_at_s = self.t_s
        self.cstate = new_controller_state()
        self.mode = HOLD
        self.hold_here()
        self.landed_since = None
        return None

    def disarm(self, force: bool = False) -> str | None:
        if self.armed and not self.on_ground and not force:
            return "Disarm denied: in the air (use force)"
        self.armed = False
        self.landing_after_s = math.inf
        self.mode = HOLD
        return None

    def takeoff(self, alt_m: float | None = None) -> str | None:
        if not self.armed:
            return "Takeoff denied: not armed"
        alt = alt_m if alt_m is not None and math.isfinite(alt_m) and alt_m > 0 \
            else self.registry.get("MIS_TAKEOFF_ALT")
        self.mode = TAKEOFF
        self._fly([NavItem(NAV_TAKEOFF, (math.nan, math.nan, alt))])
        return None

    def land(self) -> str | None:
        if not self.armed:
            return "Land denied: not armed"
        self.mode = LAND
        self._fly([NavItem(NAV_LAND)])
        return None

    def rtl(self) -> str | None:
        if not self.armed:
            return "RTL denied: not armed"
        self.mode = RTL
        self._fly([NavItem(NAV_RTL)])
        return None

    def start_mission(self, mission: Mission, first: int = 0) -> str | None:
        """Fly ``mission`` from item ``first`` (MISSION_START's first_item, or the current
        item a MISSION_SET_CURRENT chose). Items before it are skipped, except the speed and
        yaw settings among them, which still apply; started on the ground at a later item
        that is not a take-off, the vehicle takes off to MIS_TAKEOFF_ALT first (as PX4)."""
        if not mission:
            return "Mission denied: no mission uploaded"
        if not self.armed:
            return "Mission denied: not armed"
        if not 0 <= first < len(mission):
            return f"Mission denied: no item {first} (the mission has {len(mission)})"
        try:
            items = nav_items(mission, self.home)
        except ValueError as exc:
            return f"Mission denied: {exc}"
        if first > 0:
            # Settings carried over are not reported as reached (seq -1).
            items = [it if it.seq >= first else dataclasses.replace(it, seq=-1)
                     for it in items if it.seq >= first or it.kind in (SET_SPEED, SET_YAW)]
            starts = next((it for it in items if it.seq >= first), None)
            if self.on_ground and (starts is None or starts.kind != NAV_TAKEOFF):
                items.insert(0, NavItem(NAV_TAKEOFF, (math.nan, math.nan,
                                                      self.registry.get("MIS_TAKEOFF_ALT"))))
        self.mode = MISSION
        self.mission = mission
        self.mission_finished = False
        self._fly(items)
        return None

    def hold(self) -> str | None:
        self.mode = HOLD
        if self.armed:
            self.hold_here()
        return None

    def offboard(self, now_s: float) -> str | None:
        if self.offboard_target is None or now_s - self.offboard_last_s > \
                self.registry.get("COM_OF_LOSS_T"):
            return "Offboard denied: no recent setpoint"
        self.mode = OFFBOARD
        self.goto = None
        if self.source is Source.GOTO:  # the shaper goes on, towards the setpoint
            self.source = Source.OFFBOARD_SHAPED
        self._apply_offboard()
        return None

    def set_offboard_target(self, pos_enu_m: FloatArray | None, yaw_rad: float, now_s: float,
                            vel_enu_mps: FloatArray | None = None,
                            yaw_rate_radps: float = 0.0,
                            acc_enu_mps2: FloatArray | None = None) -> None:
        """An offboard setpoint: a position to hold, or (``pos_enu_m`` None) a velocity the
        held point moves with. ``yaw_rad`` absolute, or NaN: keep the yaw, turning at
        ``yaw_rate_radps``. A velocity given with a position is its feed-forward when the
        targets are shaped (OFB_SHAPE), and not used otherwise (the point holds), as is an
        acceleration ``acc_enu_mps2`` (alone: the acceleration flown, within the limits)."""
        was_attitude = self.offboard_kind is SetpointKind.ATTITUDE
        self.offboard_yaw_t = yaw_rad
        self.offboard_acc = None if acc_enu_mps2 is None else \
            np.asarray(acc_enu_mps2, dtype=np.float64)
        self.offboard_ff = None if pos_enu_m is None or vel_enu_mps is None else \
            np.asarray(vel_enu_mps, dtype=np.float64)
        if pos_enu_m is None:
            self.offboard_kind = SetpointKind.VELOCITY if vel_enu_mps is not None or \
                acc_enu_mps2 is None else SetpointKind.ACCELERATION
            vel = np.asarray(vel_enu_mps if vel_enu_mps is not None else np.zeros(3), float)
            flying_velocity = self.offboard_vel is not None and self.offboard_target is not None \
                and self.mode == OFFBOARD
            pos = self.offboard_target[0] if flying_velocity and self.offboard_target is not None \
                else self.pos.copy()
            yaw = yaw_rad if math.isfinite(yaw_rad) else (
                self.offboard_target[1] if flying_velocity and self.offboard_target is not None
                else self.yaw)
            self.offboard_target = (pos, yaw)
            self.offboard_vel = vel
            self.offboard_yaw_rate = yaw_rate_radps if not math.isfinite(yaw_rad) else 0.0
        else:
            self.offboard_kind = SetpointKind.POSITION
            self.offboard_target = (np.asarray(pos_enu_m, dtype=np.float64), yaw_rad)
            self.offboard_vel = None
        self.offboard_last_s = now_s
        if self.mode != OFFBOARD:
            return  # kept for OFFBOARD to start from
        if self.offboard_vel is None or was_attitude:
            self._apply_offboard()
        elif self.source not in SHAPED_SOURCES:
            self.source = Source.OFFBOARD_VELOCITY  # a velocity after a raw position step

    def set_attitude_target(self, euler_enu_rad: tuple[float, float, float] | None,
                            rates_flu_radps: tuple[float, float, float], thrust: float,
                            now_s: float) -> None:
        """An offboard attitude (``euler_enu_rad``; None: body rates only) with body rates
        ``rates_flu_radps`` and normalised thrust 0..1, flown by fc.core.attitude."""
        flying_attitude = self.offboard_kind is SetpointKind.ATTITUDE and self.mode == OFFBOARD
        if not flying_attitude:
            self.att_target.active = False  # start from the vehicle's attitude
        self.att_target.set(euler_enu_rad, rates_flu_radps, thrust, self.x)
        self.offboard_kind = SetpointKind.ATTITUDE
        # Back to positions later, the shaper starts from the state. Outside OFFBOARD this
        # stops a shaped goto too: the table is flown (the goto is kept for a speed change).
        if self.mode == OFFBOARD:
            self.source = Source.ATTITUDE
        elif self.source in SHAPED_SOURCES:
            self.source = Source.PLAN
        if self.offboard_target is None:
            self.offboard_target = (self.pos.copy(), self.yaw)
            self.offboard_vel = np.zeros(3)
        self.offboard_last_s = now_s

    def _apply_offboard(self) -> None:
        """OFFBOARD flies the setpoint: shaped (OFB_SHAPE 1), or raw: a velocity moves the
        held point, a position is a step (the paper's hover scenario: the reference jumps
        to the target). A shaper already running goes on from where it is."""
        assert self.offboard_target is not None
        pos, yaw = self.offboard_target
        if not math.isfinite(yaw):
            yaw = float(self.ref[R_YAW]) if self.mode == OFFBOARD else self.yaw
            self.offboard_target = (pos, yaw)
        if self.shape_offboard:
            self._start_shaping()
            shaped = True
        else:
            shaped = self.source in SHAPED_SOURCES
            if self.offboard_vel is None:
                self._hold_table(pos, yaw)
        if self.offboard_kind is SetpointKind.ATTITUDE:
            self.source = Source.ATTITUDE
        elif shaped:
            self.source = Source.OFFBOARD_SHAPED
        else:
            self.source = self._raw_offboard_source()

    def _start_shaping(self) -> None:
        """The shaper takes over from the reference flown until now (continuity)."""
        if self.source not in SHAPED_SOURCES:
            self.shaper.reset(self.ref)
            self.plan = None
            self.plan_items_left = []
            self.landing_after_s = math.inf

    def shaped_target(self, pos_enu_m: FloatArray, yaw_rad: float,
                      speed_mps: float = math.nan) -> str | None:
        """Go to ``pos_enu_m`` (ENU m) with yaw ``yaw_rad`` (ENU; NaN: keep the yaw) at a
        horizontal speed of at most ``speed_mps`` (NaN or <= 0: MPC_XY_VEL_MAX), shaped within
        the MPC_* limits, then hold there (HOLD, as PX4's reposition). None if accepted."""
        if not self.armed:
            return "Reposition denied: not armed"
        pos = np.asarray(pos_enu_m, dtype=np.float64)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return f"Reposition denied: position {pos_enu_m!r} is not a finite ENU point"
        speed = speed_mps if math.isfinite(speed_mps) and speed_mps > 0 else math.inf
        self.mode = HOLD
        self._start_shaping()
        yaw = yaw_rad if math.isfinite(yaw_rad) else float(self.ref[R_YAW])
        self.goto = GotoTarget(pos, yaw, speed)
        self.source = Source.GOTO
        return None

    # --- the reference of each source, one tick -------------------------------------------
    def _plan_ref(self) -> None:
        reference_at(self.table, self.t_s, self.ref)

    def _goto_ref(self) -> None:
        """One shaper step towards the goto."""
        assert self.goto is not None
        pos, yaw, speed = self.goto
        self.shaper.step(self.dt_s, pos, None, yaw, 0.0, self.ref, speed)

    def _offboard_shaped_ref(self) -> None:
        """One shaper step towards the offboard setpoint."""
        assert self.offboard_target is not None
        if self.offboard_vel is not None:
            vel = np.array(self.shaper.vel) if self.offboard_kind is SetpointKind.ACCELERATION \
                else self.offboard_vel
            self.shaper.step(self.dt_s, None, vel, self.offboard_yaw_t,
                             self.offboard_yaw_rate, self.ref, acc_ff=self.offboard_acc)
        else:
            self.shaper.step(self.dt_s, self.offboard_target[0], self.offboard_ff,
                             self.offboard_target[1], 0.0, self.ref, acc_ff=self.offboard_acc)

    def _offboard_velocity_ref(self) -> None:
        """Velocity offboard: the held point moves with the commanded velocity (and yaw
        rate), and the velocity is the SMC's feed-forward."""
        assert self.offboard_target is not None and self.offboard_vel is not None
        pos, yaw = self.offboard_target
        pos = pos + self.offboard_vel * self.dt_s
        yaw = yaw + self.offboard_yaw_rate * self.dt_s
        self.offboard_target = (pos, yaw)
        self.table = hold_table(pos, yaw, self.t_s)
        reference_at(self.table, self.t_s, self.ref)
        self.ref[R_VEL:R_VEL + 3] = self.offboard_vel

    _POSITION_REFS: dict[Source, Callable[[Flight], None]] = {
        Source.PLAN: _plan_ref, Source.GOTO: _goto_ref,
        Source.OFFBOARD_SHAPED: _offboard_shaped_ref,
        Source.OFFBOARD_VELOCITY: _offboard_velocity_ref}
    """The reference step of each source the position controller flies."""

    def _attitude_control(self) -> None:
        """One tick of the attitude path; the position reference follows the vehicle."""
        att = self.att_target.step(self.dt_s, self.tilt_max,
                                   self.ctrl.model.mass_kg * self.ctrl.model.g_mps2,
                                   self.thr_hover)
        attitude_update(self.gains, self.cfg, att, self.x, self.cstate, self.out)
        self.ref[R_POS:R_POS + 3] = self.pos
        self.ref[R_VEL:R_VEL + 3] = self.x[X_DX:X_DZ + 1]
        self.ref[R_ACC:R_ACC + 3] = 0.0
        self.ref[R_YAW], self.ref[R_YAW_RATE] = self.yaw, 0.0

    def _position_control(self) -> None:
        """One tick of the position controller on the source's reference; every source flies
        the same thrust-vector limits (MPC_TILTMAX_AIR, MPC_THR_MIN/MAX), as offline."""
        self._POSITION_REFS[self.source](self)
        controller_update(self.gains, self.cfg, self.ref, self.x, self.cstate, self.out)

    def warm_up(self) -> None:
        """Load (or compile) the controller and guidance kernels before the first tick."""
        out = np.zeros(N_OUT)
        ref = np.zeros(N_REF)
        reference_at(self.table, 0.0, ref)
        controller_update(self.gains, self.cfg.copy(), ref, self.x.copy(),
                          new_controller_state(), out)
        attitude_update(self.gains, self.cfg.copy(), AttitudeTarget().att, self.x.copy(),
                        new_controller_state(), out)
        b = self.battery
        plan_tick(self.table, 0.0, ref, self.gains, self.cfg.copy(), self.x.copy(),
                  new_controller_state(), out, b.state.copy(), b.idle_a, b.load_a, 0.002,
                  self.omega_max)
        battery_update(b.state.copy(), b.idle_a, b.load_a, 0.002, out, O_OMEGA, self.omega_max)

    # --- the tick -----------------------------------------------------------------------------
    def set_state(self, x12: FloatArray, t_s: float) -> None:
        if self.have_state:
            dt = t_s - self.t_s
            if 0.0 < dt < 0.1:
                self.cfg[C_DT] = dt  # the controller's period from the timestamps
                self.dt_s = dt
        self.x[:X_OMEGA0] = x12
        self.t_s = t_s
        self.have_state = True

    def blind_descent(self, thrust_frac: float = STALE_THRUST_FRAC) -> None:
        """Rotor commands for a tick without fresh state (real time, state stale).

        The controller is not run: fed a state that no longer answers its commands it would
        integrate garbage (the adaptive gain grows, the switching terms saturate) and steer
        by a position that is not the vehicle's. Instead the four rotors turn at one speed,
        sqrt(STALE_THRUST_FRAC) times the model's hover speed sqrt(m g / 4 b): no torque, so
        the attitude the controller last held (level, in a hover) is kept, and 90 % of the
        weight is carried, a descent starting at about 0.1 g (0.4 m/s after 0.4 s). On the
        ground the rotors stop. The controller state is left as it was, for when fresh state
        comes back.
        """
        w = 0.0 if self.on_ground or not self.armed else \
            self.ctrl.model.hover_omega_radps * math.sqrt(thrust_frac)
        self.out[O_OMEGA:O_OMEGA + 4] = min(w, self.omega_max)

    def offboard_lost(self, now_wall_s: float) -> bool:
        """Flying OFFBOARD with no setpoint for COM_OF_LOSS_T (wall s): the failsafe's
        question (fc.vehicle.failsafes decides what to do)."""
        return self.mode == OFFBOARD and \
            now_wall_s - self.offboard_last_s > self.registry.get("COM_OF_LOSS_T")

    def grounded(self, x: npt.NDArray[np.float64] | None = None) -> bool:
        """The state taken (or ``x``) is on the ground: below LANDED_Z_M, hardly moving
        vertically."""
        return bool(grounded.py_func(self.x if x is None else x))

    def tick(self) -> Events:
        """Run the controller on the latest state; returns what to report."""
        ev = Events()
        if not self.armed:
            self.on_ground = self.grounded()
            self.out[:] = 0.0
            reference_at(self.table, self.t_s, self.ref)
            return ev
        if self.source is Source.PLAN:  # the common case, in one call (fc.core.tick)
            b = self.battery
            self.on_ground = plan_tick(self.table, self.t_s, self.ref, self.gains, self.cfg,
                                       self.x, self.cstate, self.out, b.state, b.idle_a,
                                       b.load_a, self.dt_s, self.omega_max)
        else:
            self.on_ground = self.grounded()
            if self.source is Source.ATTITUDE:
                self._attitude_control()
            else:
                self._position_control()
            self.battery.update(self.dt_s, self.out, self.omega_max)
        self._plan_progress(ev)
        self._detect_landing(ev)
        return ev

    def next_progress_s(self) -> float:
        """The sim time from which :meth:`_plan_progress` has something to do: the plan's
        next item done, else its end where the end changes the mode; inf: nothing ahead."""
        if self.plan_items_left:
            return float(self.plan_items_left[0][1])
        if self.plan is not None and (self.mode == TAKEOFF or (
                self.mode == MISSION and not self.landing)):
            return float(self.plan.end_s)
        return math.inf

    def _plan_progress(self, ev: Events) -> None:
        """Items of the plan reached (reported flying a mission); a take-off or a mission
        that does not end landing holds at its end."""
        while self.plan_items_left and self.t_s >= self.plan_items_left[0][1]:
            seq, _ = self.plan_items_left.pop(0)
            if self.mode == MISSION and seq >= 0:
                ev.reached.append(seq)
                nxt = seq + 1
                ev.current = nxt if nxt < len(self.mission) else seq
        if self.plan is not None and not self.plan_items_left and self.t_s >= self.plan.end_s:
            if self.mode == TAKEOFF or (
                    self.mode == MISSION and not self.landing):
                text = "Mission finished, loitering" if self.mode == MISSION else \
                    f"{mode_name(self.mode).lower()} complete: holding"
                self.mission_finished = self.mission_finished or self.mode == MISSION
                ev.texts.append((ml.MAV_SEVERITY_INFO, text))
                self.mode = HOLD
                self.plan = None

    def _detect_landing(self, ev: Events) -> None:
        """On the ground with the reference at the ground for COM_DISARM_LAND: disarmed."""
        if (self.t_s >= self.landing_after_s and self.on_ground
                and self.ref[R_POS + 2] <= 0.01):
            if self.landed_since is None:
                self.landed_since = self.t_s
            delay = self.registry.get("COM_DISARM_LAND")
            if delay > 0 and self.t_s - self.landed_since >= delay:
                ev.texts.append((ml.MAV_SEVERITY_INFO, "Landing detected: disarmed"))
                if self.mode == MISSION:  # PX4's words for a mission that ends landed
                    ev.texts.append((ml.MAV_SEVERITY_INFO, "Mission finished, landed"))
                    self.mission_finished = True
                self.armed = False
                self.landing_after_s = math.inf
                self.mode = HOLD
                self.out[:] = 0.0
        else:
            self.landed_since = None
