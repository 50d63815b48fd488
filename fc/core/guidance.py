"""Guidance: timed reference trajectories with velocity and acceleration feed-forward.

A trajectory is a table of segments (rows laid out by the T_* indices), evaluated by the
numba kernel :func:`reference_at`, so the FC, the offline rollout and the tuner all fly the
very same reference. Segments: hold a point, a minimum-jerk line, a minimum-jerk arc of a
circle (the loiter), and an orbit: the same circle flown without end, its angular rate
rising along the minimum-jerk profile to a constant (MAV_CMD_DO_ORBIT). Minimum-jerk time
scaling (10 t^3 - 15 t^4 + 6 t^5) starts and ends every segment with zero velocity and
acceleration, so the references the SMC differentiates are smooth.

:func:`plan_mission` turns navigation items (local ENU, see :class:`NavItem`) into such a
table. Frames: ENU world, metres, radians, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from common.jit import inline_kernel, noalloc_kernel
from fc.core.control import N_REF, R_ACC, R_POS, R_VEL, R_YAW, R_YAW_ACC, R_YAW_RATE
from fc.core.cornering import Piece, Run, brake, join, plan_run
from fc.core.shaping import ShapingLimits, emergency_limits

FloatArray = npt.NDArray[np.float64]

SEG_HOLD, SEG_LINE, SEG_CIRCLE, SEG_ORBIT, SEG_BLEND = 0, 1, 2, 3, 4
T_KIND, T_T0, T_T1, T_P0, T_P1, T_YAW0, T_YAW1 = 0, 1, 2, 3, 6, 9, 10
T_CX, T_CY, T_RADIUS, T_ANGLE0, T_SWEEP = 11, 12, 13, 14, 15
T_RAMP, T_YAW_FOLLOW = 16, 17
"""SEG_ORBIT only: T_SWEEP is the final angular rate (rad/s, > 0 counter-clockwise seen
from above), T_RAMP the time it takes to reach it (s), T_YAW_FOLLOW the share of the angle
the yaw follows (1: turns with the vehicle about the centre, 0: fixed at T_YAW0)."""
T_V0, T_DV, T_YAW_T0, T_YAW_T1 = 18, 21, 24, 25
"""SEG_BLEND only (NAV_TRAJ 1, fc.core.cornering): the start velocity and its change over the
row (ENU m/s, 3 each): p = P0 + V0 tau + DV T (u^3 - u^4/2), u = tau / T; the yaw turns
from T_YAW0 to T_YAW1 along a minimum-jerk profile over [T_YAW_T0, T_YAW_T1] (s), a window
shared by the rows of one leg, so it may span several. T_A0: the start acceleration (ENU
m/s^2, 3; zero but where a plan starts from a reference that accelerates), adding
A0 T^2 (u^2/2 - 2u^3/3 + u^4/4) to p: a(0) = A0, a(T) = 0, the end velocity unchanged."""
T_A0 = 26
N_TCOL = 29
T_P0_ENU = slice(T_P0, T_P0 + 3)  # the segment's start (m, ENU)
T_P1_ENU = slice(T_P1, T_P1 + 3)  # and its end
T_V0_ENU = slice(T_V0, T_V0 + 3)
T_DV_ENU = slice(T_DV, T_DV + 3)
T_A0_ENU = slice(T_A0, T_A0 + 3)
ORBIT_FOREVER_S = 1e9


@inline_kernel
def _min_jerk(tau, duration):  # type: ignore[no-untyped-def]
    """(sigma, dsigma/dt, d2sigma/dt2) of the minimum-jerk profile at tau in [0, duration]."""
    if duration <= 0.0:
        return 1.0, 0.0, 0.0
    u = tau / duration
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    u3 = u2 * u
    s = 10.0 * u3 - 15.0 * u3 * u + 6.0 * u3 * u2
    ds = (30.0 * u2 - 60.0 * u3 + 30.0 * u2 * u2) / duration
    dds = (60.0 * u - 180.0 * u2 + 120.0 * u3) / (duration * duration)
    return s, ds, dds


@inline_kernel
def _on_circle(cx, cy, r, ang, w, dw, ref):  # type: ignore[no-untyped-def]
    """Horizontal position, velocity, acceleration at angle ``ang`` of the circle about
    (cx, cy) of radius ``r``, the angle turning at ``w`` rad/s, accelerating at ``dw``."""
    ca, sa = math.cos(ang), math.sin(ang)
    ref[R_POS] = cx + r * ca
    ref[R_POS + 1] = cy + r * sa
    ref[R_VEL] = -r * sa * w
    ref[R_VEL + 1] = r * ca * w
    ref[R_ACC] = -r * sa * dw - r * ca * w * w
    ref[R_ACC + 1] = r * ca * dw - r * sa * w * w


@inline_kernel
def _orbit_at(row, tau, ref):  # type: ignore[no-untyped-def]
    """A SEG_ORBIT row at ``tau`` s into it."""
    # Angular rate w_max * s(tau / T) (minimum-jerk rise), then w_max: the angle is its
    # integral, w_max * T * (2.5 u^4 - 3 u^5 + u^6) during the rise.
    ramp = row[T_RAMP]
    w_max = row[T_SWEEP]
    rs, rds, _ = _min_jerk(tau, ramp)
    if tau < ramp:
        u = tau / ramp
        u4 = u * u * u * u
        turned = w_max * ramp * (2.5 * u4 - 3.0 * u4 * u + u4 * u * u)
    else:
        turned = w_max * (0.5 * ramp + (tau - ramp))
    w = w_max * rs
    dw = w_max * rds
    _on_circle(row[T_CX], row[T_CY], row[T_RADIUS], row[T_ANGLE0] + turned, w, dw, ref)
    ref[R_POS + 2] = row[T_P0 + 2]
    k = row[T_YAW_FOLLOW]
    ref[R_YAW] = row[T_YAW0] + k * turned
    ref[R_YAW_RATE] = k * w
    ref[R_YAW_ACC] = k * dw


@inline_kernel
def _blend_at(row, t_s, tau, dur, ref):  # type: ignore[no-untyped-def]
    """A SEG_BLEND row at ``tau`` s into it: the velocity's smooth step (fc.core.cornering)."""
    tau = min(max(tau, 0.0), dur)
    u = tau / dur if dur > 0.0 else 1.0
    u3 = u * u * u
    shape = dur * (u3 - 0.5 * u3 * u)
    step = 3.0 * u * u - 2.0 * u3
    bump = 6.0 * u * (1.0 - u) / dur if dur > 0.0 else 0.0
    # The start acceleration's share (fc.core.cornering Piece): its integrals of (1-u)(1-3u).
    a_pos = dur * dur * (0.5 * u * u - 2.0 * u3 / 3.0 + 0.25 * u3 * u)
    a_vel = dur * u * (1.0 - u) * (1.0 - u)
    a_acc = (1.0 - u) * (1.0 - 3.0 * u)
    for k in range(3):
        v0 = row[T_V0 + k]
        dv = row[T_DV + k]
        a0 = row[T_A0 + k]
        ref[R_POS + k] = row[T_P0 + k] + v0 * tau + dv * shape + a0 * a_pos
        ref[R_VEL + k] = v0 + dv * step + a0 * a_vel
        ref[R_ACC + k] = dv * bump + a0 * a_acc
    s, ds, dds = _min_jerk(t_s - row[T_YAW_T0], row[T_YAW_T1] - row[T_YAW_T0])
    dyaw = row[T_YAW1] - row[T_YAW0]
    ref[R_YAW] = row[T_YAW0] + dyaw * s
    ref[R_YAW_RATE] = dyaw * ds
    ref[R_YAW_ACC] = dyaw * dds


@noalloc_kernel
def reference_at(table, t_s, ref):  # type: ignore[no-untyped-def]
    """Write the reference at time ``t_s`` into ``ref`` (N_REF, fc.core.control R_* layout).

    Before the first segment the first one's start holds; after the last, its end holds."""
    n = table.shape[0]
    i = 0
    while i < n - 1 and t_s >= table[i, T_T1]:
        i += 1
    row = table[i]
    dur = row[T_T1] - row[T_T0]
    tau = t_s - row[T_T0]
    if t_s >= row[T_T1]:
        tau = dur
    s, ds, dds = _min_jerk(tau, dur)
    kind = int(row[T_KIND])
    for k in range(N_REF):
        ref[k] = 0.0
    if kind == SEG_BLEND:
        _blend_at(row, t_s, tau, dur, ref)
        return
    if kind == SEG_ORBIT:
        _orbit_at(row, tau, ref)
        return
    if kind == SEG_CIRCLE:
        ang = row[T_ANGLE0] + row[T_SWEEP] * s
        w = row[T_SWEEP] * ds
        dw = row[T_SWEEP] * dds
        _on_circle(row[T_CX], row[T_CY], row[T_RADIUS], ang, w, dw, ref)
        dz = row[T_P1 + 2] - row[T_P0 + 2]
        ref[R_POS + 2] = row[T_P0 + 2] + dz * s
        ref[R_VEL + 2] = dz * ds
        ref[R_ACC + 2] = dz * dds
    elif kind == SEG_LINE:
        for k in range(3):
            dp = row[T_P1 + k] - row[T_P0 + k]
            ref[R_POS + k] = row[T_P0 + k] + dp * s
            ref[R_VEL + k] = dp * ds
            ref[R_ACC + k] = dp * dds
    else:
        for k in range(3):
            ref[R_POS + k] = row[T_P0 + k]
    dyaw = row[T_YAW1] - row[T_YAW0]
    ref[R_YAW] = row[T_YAW0] + dyaw * s
    ref[R_YAW_RATE] = dyaw * ds
    ref[R_YAW_ACC] = dyaw * dds


def _row(kind: int, t0: float, t1: float, p0: FloatArray, p1: FloatArray, yaw0: float,
         yaw1: float, centre: tuple[float, float] = (0.0, 0.0), radius: float = 0.0,
         angle0: float = 0.0, sweep: float = 0.0, ramp: float = 0.0,
         yaw_follow: float = 0.0) -> FloatArray:
    r = np.zeros(N_TCOL, dtype=np.float64)
    r[T_RAMP], r[T_YAW_FOLLOW] = ramp, yaw_follow
    r[T_KIND], r[T_T0], r[T_T1] = kind, t0, t1
    r[T_P0_ENU] = p0
    r[T_P1_ENU] = p1
    r[T_YAW0], r[T_YAW1] = yaw0, yaw1
    r[T_CX], r[T_CY], r[T_RADIUS] = centre[0], centre[1], radius
    r[T_ANGLE0], r[T_SWEEP] = angle0, sweep
    return r


def hold_table(pos_enu_m: npt.ArrayLike, yaw_rad: float, t0_s: float = 0.0,
               t1_s: float = 1e9) -> FloatArray:
    """A single-row table: hold a point (the paper's hover step when it differs from the
    start)."""
    p = np.asarray(pos_enu_m, dtype=np.float64)
    return _row(SEG_HOLD, t0_s, t1_s, p, p, yaw_rad, yaw_rad)[None, :]


# --- mission planning -------------------------------------------------------------------

NAV_TAKEOFF, NAV_WAYPOINT, NAV_LOITER, NAV_LAND, NAV_RTL, SET_SPEED, SET_YAW, NAV_ORBIT = range(8)

# MAVLink ORBIT_YAW_BEHAVIOUR (MAV_CMD_DO_ORBIT param3).
ORBIT_YAW_FACE_CENTRE, ORBIT_YAW_INITIAL, ORBIT_YAW_UNCONTROLLED, ORBIT_YAW_TANGENT = range(4)
ORBIT_RAMP_ACC_MPS2 = 0.5
"""Peak tangential acceleration of an orbit's rise to its speed: the minimum-jerk rise
lasts 1.875 v / ORBIT_RAMP_ACC_MPS2."""


@dataclass(frozen=True, slots=True)
class NavItem:
    """A mission item in local ENU terms. NaN in ``pos_enu_m`` means "where the vehicle is"
    for that coordinate; ``yaw_rad`` NaN means keep the current yaw.

    kind: NAV_* or SET_* above. LOITER: ``pos_enu_m`` is the centre, ``radius_m`` > 0,
    ``turns`` > 0, ``clockwise`` seen from above. WAYPOINT: ``hold_s`` after arrival,
    ``acc_rad_m`` its acceptance radius (MAV_CMD_NAV_WAYPOINT param2; 0: NAV_ACC_RAD), which
    sets its corner speed and how near it is passed (NAV_TRAJ 1).
    SET_SPEED: ``speed_mps``. SET_YAW: ``yaw_rad`` (absolute). ORBIT: ``pos_enu_m`` the
    centre, ``radius_m``, ``clockwise``, ``speed_mps`` the tangential speed (NaN: the
    cruise speed), ``orbit_yaw`` an ORBIT_YAW_* behaviour; flown without end.
    ``seq`` is the mission sequence number the item came from (-1 if none).
    """

    kind: int
    pos_enu_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    yaw_rad: float = math.nan
    hold_s: float = 0.0
    radius_m: float = 0.0
    turns: float = 0.0
    clockwise: bool = True
    speed_mps: float = math.nan
    seq: int = -1
    orbit_yaw: int = ORBIT_YAW_FACE_CENTRE
    acc_rad_m: float = 0.0


@dataclass(frozen=True, slots=True)
class GuidanceConfig:
    """Speeds and pauses of the planner (m/s, s); the FC fills them from its parameters.

    ``traj`` is NAV_TRAJ: 0 (the class's default, the paper's loop) times every leg as a
    minimum-jerk segment at the mean speed ``cruise_speed_mps`` (NAV_CRUISE_SPD), stopping at
    each item; 1 flies waypoints at the peak speed ``xy_cruise_mps`` (MPC_XY_CRUISE, or
    DO_CHANGE_SPEED) within ``limits`` (the MPC_* envelope), through corners at the speed
    their angle and ``acc_rad_m`` (NAV_ACC_RAD) allow (``traj_p``: MPC_XY_TRAJ_P;
    fc.core.cornering), and starts from the reference's velocity."""

    takeoff_speed_mps: float = 2.0 / 3.0
    land_speed_mps: float = 0.5
    cruise_speed_mps: float = 1.0
    settle_s: float = 1.0
    yaw_rate_radps: float = math.radians(45.0)
    rtl_alt_m: float = 2.0
    min_segment_s: float = 0.2
    traj: int = 0
    xy_cruise_mps: float = 5.0
    traj_p: float = 0.5
    acc_rad_m: float = 10.0
    limits: ShapingLimits = ShapingLimits()


@dataclass(frozen=True)
class Plan:
    """A planned trajectory: the table, and for each mission item the time it is done."""

    table: FloatArray
    item_done_s: list[tuple[int, float]] = field(default_factory=list)
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def end_s(self) -> float:
        return float(self.table[-1, T_T1])


MJ_PEAK_ACC = 10.0 / math.sqrt(3.0)
MJ_PEAK_JERK = 60.0
"""Peak acceleration and jerk of a minimum-jerk leg of length d and duration T, in units of
d / T^2 and d / T^3."""


class _Planner:
    def __init__(self, start: FloatArray, yaw: float, t0: float, cfg: GuidanceConfig,
                 leg_limits: tuple[float, float] | None = None) -> None:
        self.leg_limits = leg_limits
        self.pos = start.astype(np.float64).copy()
        self.yaw = yaw
        self.t = t0
        self.cfg = cfg
        self.speed = cfg.cruise_speed_mps
        self.rows: list[FloatArray] = []

    def _duration(self, dist: float, speed: float) -> float:
        dur = max(dist / speed, self.cfg.min_segment_s)
        if self.leg_limits is not None:  # a leg no harsher than (acceleration, jerk) allow
            acc, jerk = self.leg_limits
            dur = max(dur, math.sqrt(MJ_PEAK_ACC * dist / acc),
                      (MJ_PEAK_JERK * dist / jerk) ** (1.0 / 3.0))
        return dur

    def hold(self, duration: float, yaw1: float | None = None) -> None:
        if duration <= 0.0:
            return
        y1 = self.yaw if yaw1 is None else yaw1
        self.rows.append(_row(SEG_HOLD, self.t, self.t + duration, self.pos, self.pos,
                              self.yaw, y1))
        self.t += duration
        self.yaw = y1

    def line(self, target: FloatArray, speed: float, yaw1: float) -> None:
        dist = float(np.linalg.norm(target - self.pos))
        if dist < 1e-6 and abs(yaw1 - self.yaw) < 1e-9:
            return
        # Never faster than the yaw rate allows, however short the leg (a 180 deg turn on a
        # 5 cm leg would otherwise spin in min_segment_s).
        dur = max(self._duration(dist, speed), abs(yaw1 - self.yaw) / self.cfg.yaw_rate_radps)
        self.rows.append(_row(SEG_LINE, self.t, self.t + dur, self.pos, target, self.yaw, yaw1))
        self.t += dur
        self.pos = target.copy()
        self.yaw = yaw1

    def circle(self, centre: FloatArray, radius: float, turns: float, clockwise: bool,
               z_end: float, yaw1: float) -> None:
        rel = self.pos[:2] - centre[:2]
        if abs(float(np.hypot(*rel)) - radius) <= 0.01:
            # On the circle up to the mission's coordinate rounding (1e-7 deg ~ 1 cm): fly the
            # circle through where the vehicle is, so the reference does not jump.
            radius = float(np.hypot(*rel))
        else:
            rel = self._onto_circle(centre, radius, self.yaw)
        self._circle_rest(centre, radius, turns, clockwise, z_end, yaw1, rel)

    def orbit(self, centre: FloatArray, radius: float, clockwise: bool, speed: float,
              yaw_mode: int) -> None:
        """The circle of a loiter (same geometry, same way onto it), flown without end at
        ``speed`` (tangential, m/s) after a minimum-jerk rise; the yaw faces the centre,
        follows the tangent, or keeps the heading it had (MAV_CMD_DO_ORBIT param3)."""
        follow = yaw_mode in (ORBIT_YAW_FACE_CENTRE, ORBIT_YAW_TANGENT)
        offset = math.pi if yaw_mode == ORBIT_YAW_FACE_CENTRE else (
            -math.pi / 2.0 if clockwise else math.pi / 2.0)
        start_yaw = self.yaw

        def yaw_at(angle: float) -> float:
            return _unwrap_to(angle + offset, start_yaw) if follow else start_yaw

        rel = self._onto_circle(centre, radius, start_yaw)
        radius = float(np.hypot(*rel))
        angle0 = math.atan2(rel[1], rel[0])
        yaw0 = yaw_at(angle0)
        if abs(yaw0 - self.yaw) > 1e-9:  # turn on the spot to the orbit's heading first
            self.line(self.pos.copy(), self.speed, yaw0)
        rate = (-1.0 if clockwise else 1.0) * speed / radius
        ramp = max(1.875 * speed / ORBIT_RAMP_ACC_MPS2, self.cfg.min_segment_s)
        self.rows.append(_row(SEG_ORBIT, self.t, self.t + ORBIT_FOREVER_S, self.pos, self.pos,
                              yaw0, yaw0, (float(centre[0]), float(centre[1])), radius,
                              angle0, rate, ramp, 1.0 if follow else 0.0))
        self.t += ORBIT_FOREVER_S

    def _onto_circle(self, centre: FloatArray, radius: float, yaw_now: float) -> FloatArray:
        """Where the vehicle is relative to ``centre`` once on the circle: flown to its
        nearest point first when not on it, keeping the yaw ``yaw_now``."""
        rel = self.pos[:2] - centre[:2]
        if abs(float(np.hypot(*rel)) - radius) > 0.01:
            # Not on the circle: fly to its nearest point first.
            n = float(np.hypot(*rel))
            direction = rel / n if n > 1e-9 else np.array([1.0, 0.0])
            edge = np.array([centre[0] + radius * direction[0],
                             centre[1] + radius * direction[1], self.pos[2]])
            self.line(edge, self.speed, yaw_now)
            rel = self.pos[:2] - centre[:2]
        return rel

    def _circle_rest(self, centre: FloatArray, radius: float, turns: float, clockwise: bool,
                     z_end: float, yaw1: float, rel: FloatArray) -> None:
        angle0 = math.atan2(rel[1], rel[0])
        sweep = -2.0 * math.pi * turns if clockwise else 2.0 * math.pi * turns
        dur = self._duration(abs(sweep) * radius, self.speed)
        end = np.array([centre[0] + radius * math.cos(angle0 + sweep),
                        centre[1] + radius * math.sin(angle0 + sweep), z_end])
        self.rows.append(_row(SEG_CIRCLE, self.t, self.t + dur, self.pos, end, self.yaw, yaw1,
                              (float(centre[0]), float(centre[1])), radius, angle0, sweep))
        self.t += dur
        self.pos = end
        self.yaw = yaw1


def _fill(p: tuple[float, float, float], here: FloatArray) -> FloatArray:
    return np.array([here[i] if math.isnan(p[i]) else p[i] for i in range(3)])


def _unwrap_to(yaw_target: float, yaw_now: float) -> float:
    """The angle equal to ``yaw_target`` (mod 2 pi) nearest to ``yaw_now``: turn the short way."""
    return yaw_now + math.remainder(yaw_target - yaw_now, 2.0 * math.pi)


def _nearest(here: FloatArray, home: FloatArray,
             rally_enu_m: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """The horizontal point RTL returns to: the nearest of home and the rally points."""
    best = (float(home[0]), float(home[1]))
    best_d = math.hypot(best[0] - here[0], best[1] - here[1])
    for e, n in rally_enu_m:
        d = math.hypot(e - here[0], n - here[1])
        if d < best_d:
            best, best_d = (float(e), float(n)), d
    return best


def _other_item(pl: _Planner, it: NavItem, yaw1: float, cfg: GuidanceConfig, home: FloatArray,
                rally_enu_m: Sequence[tuple[float, float]]) -> None:
    """Every item but a waypoint and a speed change, flown from rest by ``pl``."""
    if it.kind == SET_YAW:
        turn = abs(yaw1 - pl.yaw)
        pl.hold(max(turn / cfg.yaw_rate_radps, cfg.min_segment_s) if turn > 0 else 0.0, yaw1)
    elif it.kind == NAV_TAKEOFF:
        alt = it.pos_enu_m[2]
        target = np.array([pl.pos[0], pl.pos[1], alt])
        pl.line(target, cfg.takeoff_speed_mps, yaw1)
        pl.hold(cfg.settle_s)
    elif it.kind == NAV_LOITER:
        centre = _fill(it.pos_enu_m, pl.pos)
        pl.circle(centre, it.radius_m, it.turns, it.clockwise, centre[2], yaw1)
    elif it.kind == NAV_ORBIT:
        centre = _fill(it.pos_enu_m, pl.pos)
        if abs(centre[2] - pl.pos[2]) > 1e-6:  # to the orbit's altitude first
            pl.line(np.array([pl.pos[0], pl.pos[1], centre[2]]), cfg.takeoff_speed_mps,
                    pl.yaw)
        speed = it.speed_mps if math.isfinite(it.speed_mps) and it.speed_mps > 0 \
            else pl.speed
        pl.orbit(centre, it.radius_m, it.clockwise, speed, it.orbit_yaw)
    elif it.kind in (NAV_LAND, NAV_RTL):
        if it.kind == NAV_RTL:
            if pl.pos[2] < cfg.rtl_alt_m:
                pl.line(np.array([pl.pos[0], pl.pos[1], cfg.rtl_alt_m]),
                        cfg.takeoff_speed_mps, pl.yaw)
            dest = _nearest(pl.pos, home, rally_enu_m)
            target = np.array([dest[0], dest[1], pl.pos[2]])
        else:
            target = _fill((it.pos_enu_m[0], it.pos_enu_m[1], math.nan), pl.pos)
        pl.line(target, pl.speed, yaw1)
        # The ground is z = 0 (home level); a land item's altitude is not a target.
        pl.line(np.array([pl.pos[0], pl.pos[1], 0.0]), cfg.land_speed_mps, pl.yaw)
    else:
        raise ValueError(f"unknown navigation item kind {it.kind}")


def plan_mission(items: list[NavItem], start_pos_enu_m: npt.ArrayLike, start_yaw_rad: float,
                 t0_s: float, cfg: GuidanceConfig,
                 home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 rally_enu_m: Sequence[tuple[float, float]] = (),
                 leg_limits: tuple[float, float] | None = None,
                 start_vel_enu_mps: npt.ArrayLike | None = None,
                 start_acc_enu_mps2: npt.ArrayLike | None = None) -> Plan:
    """Plan a timed trajectory through ``items`` from where the vehicle is at ``t0_s``.

    ``cfg.traj`` 1 (NAV_TRAJ) plans waypoints at speed (:func:`plan_smooth`), from the
    velocity ``start_vel_enu_mps`` (ENU m/s; None: at rest) and the acceleration
    ``start_acc_enu_mps2`` (ENU m/s^2; None: zero). With 0, as follows.
    Take-off: vertical minimum-jerk climb at the take-off speed, yawing to its yaw, then a
    settle hold. Waypoint: a straight minimum-jerk leg at the cruise speed, then its hold.
    Loiter: a leg to the circle's nearest point if not on it, then the turns at the cruise
    speed (mean speed over the arc). Land: a leg above the landing point, then a descent to
    z = 0 at the landing speed. RTL: climb to the return altitude if below it, a leg above
    home or the nearest rally point (``rally_enu_m``, east/north m: PX4's RTL_TYPE 0), a
    descent. Orbit: onto the circle, then round it without end (the plan never ends).
    Durations are distance / speed (mean speed of the segment), and with ``leg_limits``
    (acceleration m/s^2, jerk m/s^3: commands, not missions) at least what keeps a leg's
    peak acceleration and jerk within them, so a short leg (a goto 3 cm away) is not a jolt.
    """
    if cfg.traj == 1:
        return plan_smooth(items, start_pos_enu_m, start_yaw_rad, t0_s, cfg, home_enu_m,
                           rally_enu_m, start_vel_enu_mps, start_acc_enu_mps2)
    pl = _Planner(np.asarray(start_pos_enu_m, dtype=np.float64), start_yaw_rad, t0_s, cfg,
                  leg_limits)
    done: list[tuple[int, float]] = []
    home = np.asarray(home_enu_m, dtype=np.float64)
    for it in items:
        yaw1 = pl.yaw if math.isnan(it.yaw_rad) else _unwrap_to(it.yaw_rad, pl.yaw)
        if it.kind == SET_SPEED:
            if it.speed_mps > 0:
                pl.speed = it.speed_mps
        elif it.kind == NAV_WAYPOINT:
            pl.line(_fill(it.pos_enu_m, pl.pos), pl.speed, yaw1)
            pl.hold(it.hold_s)
        else:
            _other_item(pl, it, yaw1, cfg, home, rally_enu_m)
        done.append((it.seq, pl.t))
    if not pl.rows:
        pl.hold(cfg.min_segment_s)
    return Plan(np.vstack(pl.rows), done, (float(home[0]), float(home[1]), float(home[2])))


# --- NAV_TRAJ 1: waypoints flown at speed (fc.core.cornering) ---------------------------

MJ_PEAK_SPEED = 1.875
"""Peak speed of a minimum-jerk segment, in units of its mean speed."""
LOITER_ACC_SHARE = 0.8
"""NAV_TRAJ 1: the share of MPC_ACC_HOR a loiter's centripetal acceleration may take."""
ALIGNED_COS = math.cos(math.radians(0.01))
"""A start velocity along the first leg (within 0.01 deg: a step below 2 mm/s at 10 m/s) with no
acceleration flows into it as it is (a speed change mid-leg, cruising); any other first joins
the line to the first target (fc.core.cornering.join)."""


class _SmoothPlanner(_Planner):
    """The planner of NAV_TRAJ 1: straight legs are runs of SEG_BLEND rows at peak speed,
    through the corners of consecutive waypoints; a run ends at rest. A plan started from a
    velocity and acceleration flows into its first run (or brakes first, beyond the speed
    limits or when it cannot). Loiters and orbits are the minimum-jerk table segments of
    NAV_TRAJ 0, entered from rest."""

    def __init__(self, start: FloatArray, yaw: float, t0: float, cfg: GuidanceConfig,
                 vel: FloatArray, acc: FloatArray | None = None) -> None:
        super().__init__(start, yaw, t0, cfg)
        self.speed = cfg.xy_cruise_mps
        self.vel = vel.astype(np.float64).copy()
        self.acc = np.zeros(3) if acc is None else np.asarray(acc, dtype=np.float64).copy()

    def _emit(self, p: Piece, yaw_window: tuple[float, float, float, float]) -> None:
        y0, y1, yt0, yt1 = yaw_window
        r = _row(SEG_BLEND, self.t, self.t + p.dur_s, p.p0, p.end_pos, y0, y1)
        r[T_V0_ENU], r[T_DV_ENU], r[T_A0_ENU] = p.v0, p.dv, p.a0
        r[T_YAW_T0], r[T_YAW_T1] = yt0, yt1
        self.rows.append(r)
        self.t += p.dur_s

    def settle(self) -> None:
        """Brake to rest within the limits from the velocity and acceleration in force, if
        moving (a plan started from a velocity); far beyond the speed limits, within PX4's
        emergency-braking ones (fc.core.shaping.emergency_limits)."""
        if float(np.linalg.norm(self.vel)) < 1e-6 and float(np.linalg.norm(self.acc)) < 1e-9:
            return
        lim = emergency_limits(self.vel, self.cfg.limits) or self.cfg.limits
        p = brake(self.vel, lim, self.acc)
        p = Piece(self.pos.copy(), p.v0, p.dv, p.dur_s, p.a0)
        self._emit(p, (self.yaw, self.yaw, self.t, self.t))
        self.pos = p.end_pos
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)

    def _flowing(self, pts: list[FloatArray], legs: list[float], radii: list[float],
                 window: tuple[float, float, float, float]) -> Run | None:
        """The run from the velocity in force, without a stop (None: brake first): along the
        first leg as it is when the velocity points along it and nothing accelerates, else
        after a piece that joins the line to the first target (cornering.join)."""
        lim, cfg = self.cfg.limits, self.cfg
        speed0 = float(np.linalg.norm(self.vel))
        first = pts[1] - pts[0]
        if speed0 < 1e-6 or emergency_limits(self.vel, lim) is not None:
            return None
        if float(np.linalg.norm(self.acc)) < 1e-9 and float(self.vel @ first) >= \
                ALIGNED_COS * speed0 * float(np.linalg.norm(first)):
            return plan_run(pts, legs, lim, radii, cfg.traj_p, speed0)
        p = join(self.pos, self.vel, self.acc, pts[1], lim, legs[0])
        if p is None:
            return None
        plan = plan_run([p.end_pos, *pts[1:]], legs, lim, radii, cfg.traj_p,
                        float(np.linalg.norm(p.v0 + p.dv)))
        if plan is None:
            return None
        self._emit(p, window)
        self.pos, self.vel, self.acc = p.end_pos, p.v0 + p.dv, np.zeros(3)
        return plan

    def run(self, targets: list[FloatArray], speeds: list[float], yaw1: float,
            radii: list[float] | None = None) -> list[float]:
        """Fly through ``targets`` to a stop at the last, leg i at most ``speeds[i]``, the
        corner at target i within its acceptance radius ``radii[i]`` (m; 0 or None:
        NAV_ACC_RAD); the yaw turns to ``yaw1`` over the run (and after it, at rest, if the
        run is too short for the yaw rate). Returns the time each target is passed."""
        pts, legs, index = [self.pos.copy()], [], []
        rad = [self.cfg.acc_rad_m]  # per point of pts (the start's is not used)
        for k, (tgt, v) in enumerate(zip(targets, speeds, strict=True)):
            if float(np.linalg.norm(tgt - pts[-1])) > 1e-6:
                pts.append(np.asarray(tgt, dtype=np.float64).copy())
                legs.append(v)
                r = radii[k] if radii is not None else 0.0
                rad.append(r if r > 0.0 else self.cfg.acc_rad_m)  # PX4: 0 is NAV_ACC_RAD
            index.append(len(pts) - 2)  # the waypoint passed with it (-1: the start)
        cfg = self.cfg
        t_start = self.t
        yaw_s = abs(yaw1 - self.yaw) / cfg.yaw_rate_radps
        window = (self.yaw, yaw1, t_start, t_start + yaw_s)
        plan = self._flowing(pts, legs, rad, window) if legs else None
        if plan is None:
            self.settle()
            window = (self.yaw, yaw1, self.t, self.t + yaw_s)  # the turn starts after the stop
            pts[0] = self.pos.copy()
            if legs and float(np.linalg.norm(pts[1] - pts[0])) <= 1e-6:  # braked onto it
                pts.pop(1)
                legs.pop(0)
                rad.pop(1)
                index = [max(i - 1, -1) for i in index]
            if legs:
                plan = plan_run(pts, legs, cfg.limits, rad, cfg.traj_p)
        t_run = self.t
        dur = t_run - window[2] + (plan.dur_s if plan is not None else 0.0)
        for p in plan.pieces if plan is not None else []:
            self._emit(p, window)
        if yaw_s > dur:  # the rest of the turn at rest
            self._emit(Piece(pts[-1].copy(), np.zeros(3), np.zeros(3), yaw_s - dur), window)
        self.pos = pts[-1].copy()
        self.yaw = yaw1
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)
        reached = plan.reached_s if plan is not None else []
        return [t_run + (reached[i] if 0 <= i < len(reached) else 0.0) for i in index]

    def circle(self, centre: FloatArray, radius: float, turns: float, clockwise: bool,
               z_end: float, yaw1: float) -> None:
        """NAV_TRAJ 0's minimum-jerk circle, its mean speed cut so that its peak (1.875 times
        the mean) is at most the speed in force and its centripetal acceleration at most
        LOITER_ACC_SHARE of MPC_ACC_HOR (leaving the rest for the along-track one)."""
        saved = self.speed
        peak = min(saved, math.sqrt(LOITER_ACC_SHARE * self.cfg.limits.acc_hor_mps2 * radius))
        self.speed = peak / MJ_PEAK_SPEED
        try:
            super().circle(centre, radius, turns, clockwise, z_end, yaw1)
        finally:
            self.speed = saved

    def line(self, target: FloatArray, speed: float, yaw1: float) -> None:
        if float(np.linalg.norm(target - self.pos)) < 1e-6:
            self.settle()
            super().line(target, speed, yaw1)  # a turn on the spot, as NAV_TRAJ 0
            return
        self.run([target], [speed], yaw1)


def _level_leg(it: NavItem, yaw1: float, yaw: float,
               pending: list[tuple[FloatArray, float, float]], cfg: GuidanceConfig,
               home: FloatArray, rally_enu_m: Sequence[tuple[float, float]]
               ) -> FloatArray | None:
    """Where a LAND or an RTL after a run of waypoints (``pending``) first flies, level: the
    landing point, or home or the nearest rally point, at the last waypoint's altitude. PX4
    does not stop at that waypoint: the LAND item is the triplet's next (its corner is
    blended; MissionBase moves to the landing point at the current altitude first), and an
    RTL item switches to RTL, which takes over the smoothed velocity and returns at the
    current altitude if above RTL_RETURN_ALT. None (a stop first, as before): no run, a
    yaw to turn on the way, or an RTL that must climb first."""
    if it.kind not in (NAV_LAND, NAV_RTL) or not pending or abs(yaw1 - yaw) > 1e-9:
        return None
    here = pending[-1][0]
    if it.kind == NAV_LAND:
        return _fill((it.pos_enu_m[0], it.pos_enu_m[1], math.nan), here)
    if here[2] < cfg.rtl_alt_m:
        return None
    dest = _nearest(here, home, rally_enu_m)
    return np.array([dest[0], dest[1], here[2]])


def plan_smooth(items: list[NavItem], start_pos_enu_m: npt.ArrayLike, start_yaw_rad: float,
                t0_s: float, cfg: GuidanceConfig,
                home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                rally_enu_m: Sequence[tuple[float, float]] = (),
                start_vel_enu_mps: npt.ArrayLike | None = None,
                start_acc_enu_mps2: npt.ArrayLike | None = None) -> Plan:
    """NAV_TRAJ 1: consecutive waypoints (speed changes between them included) are one run
    flown at speed through their corners, stopping at the last (before a take-off, loiter,
    land, RTL, orbit, a hold time or a yaw change); every other item as NAV_TRAJ 0 from rest.
    An item is done when the path passes nearest its waypoint (mid-blend at a corner)."""
    vel = np.zeros(3) if start_vel_enu_mps is None else \
        np.asarray(start_vel_enu_mps, dtype=np.float64)
    acc = None if start_acc_enu_mps2 is None else np.asarray(start_acc_enu_mps2, np.float64)
    pl = _SmoothPlanner(np.asarray(start_pos_enu_m, dtype=np.float64), start_yaw_rad, t0_s,
                        cfg, vel, acc)
    done: list[list[float]] = []
    home = np.asarray(home_enu_m, dtype=np.float64)
    pending: list[tuple[FloatArray, float, float]] = []  # (waypoint, speed, radius)
    waiting: list[tuple[int, int]] = []  # (entry of done, index of its pending waypoint)

    def flush(yaw1: float) -> None:
        if pending:
            times = pl.run([p for p, _, _ in pending], [v for _, v, _ in pending], yaw1,
                           [r for _, _, r in pending])
            for d, k in waiting:
                done[d][1] = times[k]
        pending.clear()
        waiting.clear()

    for it in items:
        yaw1 = pl.yaw if math.isnan(it.yaw_rad) else _unwrap_to(it.yaw_rad, pl.yaw)
        done.append([it.seq, pl.t])
        if it.kind == SET_SPEED:
            if it.speed_mps > 0:
                pl.speed = it.speed_mps
            if pending:
                waiting.append((len(done) - 1, len(pending) - 1))
        elif it.kind == NAV_WAYPOINT:
            if abs(yaw1 - pl.yaw) > 1e-9:  # a yaw change: its own run, from rest
                flush(pl.yaw)
            here = pending[-1][0] if pending else pl.pos
            pending.append((_fill(it.pos_enu_m, here), pl.speed, it.acc_rad_m))
            waiting.append((len(done) - 1, len(pending) - 1))
            if abs(yaw1 - pl.yaw) > 1e-9 or it.hold_s > 0.0:
                flush(yaw1)
                pl.hold(it.hold_s)
                done[-1][1] = pl.t
        else:
            if (leg := _level_leg(it, yaw1, pl.yaw, pending, cfg, home, rally_enu_m)) is not None:
                pending.append((leg, pl.speed, 0.0))  # on from the last waypoint, no stop
            flush(pl.yaw)
            pl.settle()
            _other_item(pl, it, yaw1, cfg, home, rally_enu_m)
            done[-1][1] = pl.t
    flush(pl.yaw)
    pl.settle()
    if not pl.rows:
        pl.hold(cfg.min_segment_s)
    return Plan(np.vstack(pl.rows), [(int(s), float(t)) for s, t in done],
                (float(home[0]), float(home[1]), float(home[2])))
