"""Flight logic of the FC: arming, modes, the reference each mode flies, landing detection.

No sockets and no clock: times are sim seconds passed in by the process shell (fc.process).
Modes are PX4's (common.mavlink.modes, DESIGN section 9) so MAVSDK and QGC read them.
One cohesive thing: the modes and the reference each flies (external targets shaped by
fc.core.shaping, missions by fc.core.guidance).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.frames import Home
from common.mavlink.modes import HOLD, LAND, MISSION, OFFBOARD, RTL, TAKEOFF, Mode, mode_name
from common.parameters import AXES
from fc.core.attitude import AttitudeTarget, attitude_update
from fc.core.config import configs_from_params
from fc.core.control import (
    C_TILT_MAX,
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
from fc.vehicle.params import ParamRegistry
from missions.model import Mission
from sim_plant.params import N_STATE

FloatArray = npt.NDArray[np.float64]

LANDED_Z_M = 0.05
LANDED_VZ_MPS = 0.15
STALE_THRUST_FRAC = 0.9
"""Blind descent (plant state stale): the share of the model's hover thrust it commands."""


@dataclass
class Battery:
    """A simple pack model (4S LiPo, 5 Ah): the current follows the rotor load, the voltage
    falls linearly with the charge used. Not a plant output: the FC's own estimate, so
    ground stations get an honest "simulated" battery rather than none.

    current_a = idle_a + load_a * sum((omega_i / omega_max)^2); charge in mAh.
    """

    capacity_mah: float = 5000.0
    full_v: float = 16.8
    empty_v: float = 13.6
    idle_a: float = 0.4
    load_a: float = 12.0
    consumed_mah: float = 0.0
    current_a: float = 0.4

    def update(self, dt_s: float, omega_radps: FloatArray, omega_max_radps: float) -> None:
        load = sum(w * w for w in omega_radps.tolist()) / (omega_max_radps * omega_max_radps)
        self.current_a = self.idle_a + self.load_a * load
        self.consumed_mah += self.current_a * dt_s / 3.6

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


class Flight:
    """The vehicle's flight state; :meth:`tick` runs the controller for one state sample."""

    def __init__(self, registry: ParamRegistry, home: Home) -> None:
        self.registry = registry
        self.home = home
        self.armed = False
        self.mode: Mode = HOLD
        self.x = np.zeros(N_STATE)
        self.t_s = 0.0
        self.have_state = False
        self.table: FloatArray = hold_table((0.0, 0.0, 0.0), 0.0)
        self.plan: Plan | None = None
        self.plan_items_left: list[tuple[int, float]] = []
        self.on_ground = True
        self.landing = False
        self.landing_after_s = math.inf  # landing detection armed from this sim time
        self.landed_since: float | None = None
        self.cstate = new_controller_state()
        self.out = np.zeros(N_OUT)
        self.ref = np.zeros(N_REF)
        self.offboard_target: tuple[FloatArray, float] | None = None
        # Velocity offboard: ENU m/s (None = position target) and the yaw rate, rad/s
        self.offboard_vel: FloatArray | None = None
        self.offboard_yaw_rate = 0.0
        # Shaped external targets (fc.core.shaping): the offboard velocity feed-forward given
        # with a position, the yaw asked for (NaN: turn at the yaw rate), a goto's target.
        self.offboard_ff: FloatArray | None = None
        self.offboard_yaw_t = math.nan
        self.goto: tuple[FloatArray, float, float] | None = None
        self.shaper = Shaper()
        self.shaping = False  # the reference comes from the shaper
        self.offboard_acc: FloatArray | None = None  # acceleration feed-forward, ENU m/s^2
        self.offboard_acc_only = False  # acceleration control: no position, no velocity
        self.att_target = AttitudeTarget()  # SET_ATTITUDE_TARGET (fc.core.attitude)
        self.att_active = False
        self.dt_s = 0.0
        self.battery = Battery()
        self.offboard_last_s = -math.inf
        self.mission: Mission = ()
        # RTL's other destinations: the rally points, ENU east/north m (fc.vehicle.navigation).
        self.rally_enu_m: tuple[tuple[float, float], ...] = ()
        self.nav: list[NavItem] = []  # the items the plan flies (fc.vehicle.navigation)
        self.leg_limits: tuple[float, float] | None = None  # fly_nav's (m/s^2, m/s^3)
        # Further pre-arm checks (fc.vehicle.failsafes: the geofence): each returns why arming is
        # refused now, or None.
        self.arm_checks: list[Callable[[], str | None]] = []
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
        self.tilt_max = vc.tilt_max_rad

    def gains_problem(self) -> str | None:
        for i, a in enumerate(AXES):
            if not self.gains[i] > 0.0:
                return f"SMC_LAM_{a} = {self.gains[i]:g}: every lambda must be > 0 to arm"
        return None

    # --- references -----------------------------------------------------------------------
    @property
    def pos(self) -> FloatArray:
        return self.x[3:6]

    @property
    def yaw(self) -> float:
        return float(self.x[2])

    def hold_here(self) -> None:
        self.table = hold_table(self.pos.copy(), self.yaw, self.t_s)
        self.plan = None
        self.plan_items_left = []
        self.landing = False
        self.shaping = False
        self.goto = None

    def _fly(self, items: list[NavItem]) -> None:
        self.shaping = False
        self.goto = None
        self.plan = plan_mission(items, self.pos.copy(), self.yaw, self.t_s, self.guidance,
                                 rally_enu_m=self.rally_enu_m, leg_limits=self.leg_limits)
        self.nav = list(items)
        self.table = self.plan.table
        self.plan_items_left = list(self.plan.item_done_s)
        # A plan that ends with a landing: detect touch-down once its final descent begins.
        ends_landing = bool(items) and items[-1].kind in (NAV_LAND, NAV_RTL)
        self.landing = ends_landing
        self.landing_after_s = float(self.table[-1, T_T0]) if ends_landing else math.inf

    def fly_nav(self, mode: Mode, items: list[NavItem],
                leg_limits: tuple[float, float] | None = None) -> None:
        """Fly planner items in ``mode``: goto, orbit, a speed change (fc.vehicle.navigation),
        each leg within ``leg_limits`` (acceleration m/s^2, jerk m/s^3)."""
        self.mode = mode
        self.leg_limits = leg_limits
        try:
            self._fly(items)
        finally:
            self.leg_limits = None

    # --- commands (return None if accepted, else the reason) ---------------------------------
    def arm(self, plant_alive: bool) -> str | None:
        if self.armed:
            return None
        if not plant_alive or not self.have_state:
            return "Arming denied: no state from the plant"
        why = self.gains_problem() or next(
            (w for w in (check() for check in self.arm_checks) if w), None)
        if why:
            return "Arming denied: " + why
        self.armed = True
        self.cstate = new_controller_state()
        self.mode = HOLD
        self.hold_here()
        self.landed_since = None
        return None

    def disarm(self, force: bool = False) -> str | None:
        if self.armed and not self.on_ground and not force:
            return "Disarm denied: in the air (use force)"
        self.armed = False
        self.landing = False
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
        was_attitude, self.att_active = self.att_active, False
        self.offboard_yaw_t = yaw_rad
        self.offboard_acc = None if acc_enu_mps2 is None else \
            np.asarray(acc_enu_mps2, dtype=np.float64)
        self.offboard_acc_only = pos_enu_m is None and vel_enu_mps is None and \
            acc_enu_mps2 is not None
        self.offboard_ff = None if pos_enu_m is None or vel_enu_mps is None else \
            np.asarray(vel_enu_mps, dtype=np.float64)
        if pos_enu_m is None:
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
            self.offboard_target = (np.asarray(pos_enu_m, dtype=np.float64), yaw_rad)
            self.offboard_vel = None
        self.offboard_last_s = now_s
        if self.mode == OFFBOARD and (self.offboard_vel is None or was_attitude):
            self._apply_offboard()

    def set_attitude_target(self, euler_enu_rad: tuple[float, float, float] | None,
                            rates_flu_radps: tuple[float, float, float], thrust: float,
                            now_s: float) -> None:
        """An offboard attitude (``euler_enu_rad``; None: body rates only) with body rates
        ``rates_flu_radps`` and normalised thrust 0..1, flown by fc.core.attitude."""
        if not self.att_active or self.mode != OFFBOARD:
            self.att_target.active = False  # start from the vehicle's attitude
        self.att_target.set(euler_enu_rad, rates_flu_radps, thrust, self.x)
        self.att_active = True
        self.shaping = False  # back to positions later: the shaper starts from the state
        if self.offboard_target is None:
            self.offboard_target = (self.pos.copy(), self.yaw)
            self.offboard_vel = np.zeros(3)
        self.offboard_last_s = now_s

    def _attitude_ref(self) -> None:
        """One tick of the attitude path; the position reference follows the vehicle."""
        att = self.att_target.step(self.dt_s, self.tilt_max,
                                   self.ctrl.model.mass_kg * self.ctrl.model.g_mps2,
                                   self.thr_hover)
        attitude_update(self.gains, self.cfg, att, self.x, self.cstate, self.out)
        self.ref[R_POS:R_POS + 3] = self.pos
        self.ref[R_VEL:R_VEL + 3] = self.x[9:12]
        self.ref[R_ACC:R_ACC + 3] = 0.0
        self.ref[R_YAW], self.ref[R_YAW_RATE] = self.yaw, 0.0
        self.shaping = False  # a later position or velocity: the shaper starts from here

    def _apply_offboard(self) -> None:
        assert self.offboard_target is not None
        pos, yaw = self.offboard_target
        if not math.isfinite(yaw):
            yaw = float(self.ref[R_YAW]) if self.mode == OFFBOARD else self.yaw
            self.offboard_target = (pos, yaw)
        if self.shape_offboard:
            self._start_shaping()
            return  # the shaper moves the reference in tick()
        if self.offboard_vel is not None:
            return  # velocity: the reference moves in tick()
        # A position step, as the paper's hover scenario: the reference jumps to the target.
        self.table = hold_table(pos, yaw, self.t_s)
        self.plan = None
        self.plan_items_left = []

    def _start_shaping(self) -> None:
        """The shaper takes over from the reference flown until now (continuity)."""
        if not self.shaping:
            self.shaper.reset(self.ref)
            self.plan = None
            self.plan_items_left = []
            self.landing = False
            self.shaping = True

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
        self.goto = (pos, yaw, speed)
        return None

    def _shaped_ref(self) -> None:
        """One shaper step towards the goto or offboard target, into ``self.ref``."""
        if self.goto is not None:
            pos, yaw, speed = self.goto
            self.shaper.step(self.dt_s, pos, None, yaw, 0.0, self.ref, speed)
        elif self.offboard_target is not None:
            if self.offboard_vel is not None:
                vel = np.array(self.shaper.vel) if self.offboard_acc_only else self.offboard_vel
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

    def warm_up(self) -> None:
        """Load (or compile) the controller and guidance kernels before the first tick."""
        out = np.zeros(N_OUT)
        ref = np.zeros(N_REF)
        reference_at(self.table, 0.0, ref)
        controller_update(self.gains, self.cfg.copy(), ref, self.x.copy(),
                          new_controller_state(), out)
        attitude_update(self.gains, self.cfg.copy(), AttitudeTarget().att, self.x.copy(),
                        new_controller_state(), out)

    # --- the tick -----------------------------------------------------------------------------
    def set_state(self, x12: FloatArray, t_s: float) -> None:
        if self.have_state:
            dt = t_s - self.t_s
            if 0.0 < dt < 0.1:
                self.cfg[9] = dt  # C_DT: the controller's period from the timestamps
                self.dt_s = dt
        self.x[:12] = x12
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

    def tick(self) -> Events:
        """Run the controller on the latest state; returns what to report."""
        ev = Events()
        z, vz = float(self.x[5]), float(self.x[11])
        self.on_ground = z < LANDED_Z_M and abs(vz) < LANDED_VZ_MPS
        if not self.armed:
            self.out[:] = 0.0
            reference_at(self.table, self.t_s, self.ref)
            return ev
        if self.mode == OFFBOARD and self.att_active:
            self._attitude_ref()
        else:
            # External targets fly in the MPC_* envelope, tilt limit included; missions fly
            # the paper's controller (C_TILT_MAX 0), as offline.
            shaped = self.shaping and (self.mode == OFFBOARD or self.goto is not None)
            self.cfg[C_TILT_MAX] = self.tilt_max if shaped else self.ctrl.tilt_max_rad
            if shaped:
                self._shaped_ref()
            elif self.mode == OFFBOARD and self.offboard_vel is not None:
                self._offboard_velocity_ref()
            else:
                reference_at(self.table, self.t_s, self.ref)
            controller_update(self.gains, self.cfg, self.ref, self.x, self.cstate, self.out)
        self.battery.update(self.dt_s, self.out[O_OMEGA:O_OMEGA + 4], self.omega_max)
        while self.plan_items_left and self.t_s >= self.plan_items_left[0][1]:
            seq, _ = self.plan_items_left.pop(0)
            if self.mode == MISSION and seq >= 0:
                ev.reached.append(seq)
                nxt = seq + 1
                ev.current = nxt if nxt < len(self.mission) else seq
        if self.plan is not None and not self.plan_items_left and self.t_s >= self.plan.end_s:
            if self.mode == TAKEOFF or (
                    self.mode == MISSION and not self.landing):
                ev.texts.append((6, f"{mode_name(self.mode).lower()} complete: holding"))
                self.mode = HOLD
                self.plan = None
        # Landing detection: on the ground with the reference at the ground.
        if (self.landing and self.t_s >= self.landing_after_s and self.on_ground
                and self.ref[2] <= 0.01):
            if self.landed_since is None:
                self.landed_since = self.t_s
            delay = self.registry.get("COM_DISARM_LAND")
            if delay > 0 and self.t_s - self.landed_since >= delay:
                ev.texts.append((6, "Landing detected: disarmed"))
                self.armed = False
                self.landing = False
                self.mode = HOLD
                self.out[:] = 0.0
        else:
            self.landed_since = None
        return ev
