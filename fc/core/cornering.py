"""Waypoints flown at speed (NAV_TRAJ 1): the speed profile of a run of straight legs through
waypoints, slowing for each corner as PX4's mission flight does, as pieces of one kind.

A piece moves from ``p0`` with velocity ``v0`` to velocity ``v0 + dv`` in ``dur`` seconds,
the velocity following the smooth step v0 + dv (3u^2 - 2u^3), u = tau / dur:

    p(tau) = p0 + v0 tau + dv dur (u^3 - u^4 / 2),    a(tau) = dv 6 u (1 - u) / dur.

The acceleration is zero at both ends of every piece, so a chain of pieces has continuous
acceleration; its peak is 1.5 |dv| / dur and the jerk at most 6 |dv| / dur^2, so a change of
speed dv within acceleration A and jerk J lasts max(1.5 dv / A, sqrt(6 dv / J)). Three kinds
of piece make a run: a speed change along a leg, a cruise (dv = 0), and a corner blend, the
velocity turning from v_c d1 to v_c d2 about the waypoint (fc.core.guidance SEG_BLEND rows).

Corner speed: PX4's ``TrajectoryConstraints::computeXYSpeedAtWaypoint``,
v_wp = min(sqrt(MPC_XY_TRAJ_P * a * r * tan(alpha / 2)), cruise), alpha the angle between
(wp - prev) and (wp - next) (pi: straight on, 0: a reversal, which stops), r the acceptance
radius NAV_ACC_RAD. The blend that flies it starts D before the waypoint and ends D after
(D = v_c dur / 2); it passes the waypoint at 3/8 D sin(theta/2) (theta = pi - alpha, the
turn), which D is held to keep within r, and its peak acceleration 1.5 v_c^2 sin(theta/2) / D
and end jerk 3 v_c^3 sin(theta/2) / D^2 within the limits. Frames: ENU, m, s.

Pure: no I/O, plain floats and numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from fc.core.shaping import ShapingLimits

FloatArray = npt.NDArray[np.float64]

BLEND_MISS = 0.375
"""A blend of half-length D passes its waypoint at BLEND_MISS * D * sin(turn / 2)."""
STOP_SPEED_MPS = 0.05
"""A corner slower than this is a stop (no blend)."""
STRAIGHT_RAD = 1e-4
"""A turn smaller than this is straight on (no blend, the speed flows through)."""
REVERSAL_RAD = math.radians(179.0)
"""A turn larger than this reverses: the waypoint is a stop."""


@dataclass(frozen=True, slots=True)
class Piece:
    """One piece of a run: start (ENU m), start velocity and its change (ENU m/s), seconds,
    and the start acceleration (ENU m/s^2; zero but for a plan started from a reference that
    accelerates), which adds a0 dur (u - 2u^2 + u^3) to the velocity: a(0) = a0, a(dur) = 0,
    the end velocity unchanged."""

    p0: FloatArray
    v0: FloatArray
    dv: FloatArray
    dur_s: float
    a0: FloatArray = field(default_factory=lambda: np.zeros(3))

    @property
    def end_pos(self) -> FloatArray:
        return self.p0 + self.dur_s * (self.v0 + 0.5 * self.dv) + \
            self.dur_s ** 2 / 12.0 * self.a0


@dataclass(slots=True)
class Run:
    """A run's pieces and, per waypoint, the time (from the run's start) it is passed."""

    pieces: list[Piece] = field(default_factory=list)
    reached_s: list[float] = field(default_factory=list)

    @property
    def dur_s(self) -> float:
        return sum(p.dur_s for p in self.pieces)


def corner_speed(alpha_rad: float, acc_mps2: float, radius_m: float, traj_p: float) -> float:
    """PX4's corner speed (without the cruise cap): sqrt(traj_p a r tan(alpha / 2)), alpha the
    angle at the waypoint between the legs (pi: straight on, inf; 0: reversal, 0)."""
    half = 0.5 * min(max(alpha_rad, 0.0), math.pi)
    if half >= 0.5 * math.pi - 1e-12:
        return math.inf
    return math.sqrt(traj_p * acc_mps2 * radius_m * math.tan(half))


def change_time(dv: float, acc: float, jerk: float) -> float:
    """Seconds a smooth-step speed change of |dv| takes within ``acc`` and ``jerk``."""
    dv = abs(dv)
    return max(1.5 * dv / acc, math.sqrt(6.0 * dv / jerk))


def change_dist(v1: float, v2: float, acc: float, jerk: float) -> float:
    """Metres a smooth-step change from speed v1 to v2 (>= 0) covers."""
    return 0.5 * (v1 + v2) * change_time(v2 - v1, acc, jerk)


def _max_speed_from(v_other: float, dist: float, acc: float, jerk: float, cap: float) -> float:
    """The largest speed v <= cap that changes to ``v_other`` within ``dist``."""
    if change_dist(cap, v_other, acc, jerk) <= dist:
        return cap
    lo, hi = min(v_other, cap), cap
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if change_dist(mid, v_other, acc, jerk) <= dist:
            lo = mid
        else:
            hi = mid
    return lo


def axis_limits(u: FloatArray, speed: float, lim: ShapingLimits) -> tuple[float, float]:
    """The speed and acceleration along unit direction ``u`` within the MPC_* limits: the
    horizontal part within MPC_XY_VEL_MAX and MPC_ACC_HOR, the vertical within the climb or
    descent speed and the lesser of MPC_ACC_UP_MAX and MPC_ACC_DOWN_MAX (a leg both speeds up
    and brakes)."""
    h, z = math.hypot(u[0], u[1]), abs(float(u[2]))
    vz = lim.z_vel_up_mps if u[2] > 0 else lim.z_vel_dn_mps
    v = min(speed, lim.xy_vel_max_mps / h if h > 1e-9 else math.inf,
            vz / z if z > 1e-9 else math.inf)
    a = min(lim.acc_hor_mps2 / h if h > 1e-9 else math.inf,
            min(lim.acc_up_mps2, lim.acc_dn_mps2) / z if z > 1e-9 else math.inf)
    return v, a


@dataclass(slots=True)
class _Corner:
    speed: float = 0.0  # m/s through the waypoint (0: a stop)
    half_m: float = 0.0  # D: the blend starts D before the waypoint and ends D after
    sin_half: float = 0.0  # sin(turn / 2)
    acc: float = 0.0  # the acceleration the blend may use


def _blend_half(v: float, c: _Corner, jerk: float) -> float:
    """The shortest blend half-length D that flies corner ``c`` at ``v`` within the limits."""
    if v <= 0.0 or c.sin_half <= 0.0:
        return 0.0
    return max(1.5 * v * v * c.sin_half / c.acc, math.sqrt(3.0 * v ** 3 * c.sin_half / jerk))


def _corner(u_in: FloatArray, u_out: FloatArray, room_in: float, room_out: float, v_cap: float,
            lim: ShapingLimits, acc_rad_m: float, traj_p: float) -> _Corner:
    """The corner between unit legs ``u_in`` and ``u_out``, its blend at most ``room_in`` and
    ``room_out`` long on either side (half of a leg it shares with another blend)."""
    cos_turn = min(1.0, max(-1.0, float(u_in @ u_out)))
    turn = math.acos(cos_turn)
    if turn > REVERSAL_RAD:
        return _Corner()
    if turn < STRAIGHT_RAD:
        return _Corner(speed=v_cap)
    s = math.sin(0.5 * turn)
    flat = abs(float(u_in[2])) < 1e-9 and abs(float(u_out[2])) < 1e-9
    acc = lim.acc_hor_mps2 if flat else min(lim.acc_hor_mps2, lim.acc_up_mps2, lim.acc_dn_mps2)
    d_max = min(acc_rad_m / (BLEND_MISS * s), room_in, room_out)
    v = min(v_cap, corner_speed(math.pi - turn, lim.acc_hor_mps2, acc_rad_m, traj_p),
            math.sqrt(acc * d_max / (1.5 * s)), (lim.jerk_mps3 * d_max ** 2 / (3.0 * s)) ** (1 / 3))
    c = _Corner(speed=v, sin_half=s, acc=acc)
    if v < STOP_SPEED_MPS:
        return _Corner()
    c.half_m = min(_blend_half(v, c, lim.jerk_mps3), d_max)
    return c


def _straight_len(i: int, lengths: list[float], corners: list[_Corner]) -> float:
    """Leg i's length between the blends at its ends (corners[i] at its start)."""
    return max(0.0, lengths[i] - corners[i].half_m - corners[i + 1].half_m)


def _settle_speeds(lengths: list[float], caps: list[tuple[float, float]],
                   corners: list[_Corner], jerk: float) -> None:
    """Lower corner speeds until every leg can change from its entry to its exit speed in
    the length its blends leave (backward, then forward; a lower speed shortens the blends,
    so the legs only grow)."""
    n = len(lengths)
    for _ in range(4):
        for i in range(n - 1, -1, -1):  # each entry speed can still brake to the exit
            c = corners[i]
            if i > 0 and c.speed > 0.0:
                v = _max_speed_from(corners[i + 1].speed, _straight_len(i, lengths, corners),
                                    caps[i][1], jerk, c.speed)
                c.speed = v if v >= STOP_SPEED_MPS else 0.0
                c.half_m = min(c.half_m, _blend_half(c.speed, c, jerk))
        for i in range(n):  # each exit speed is reachable from the entry
            c = corners[i + 1]
            if c.speed > 0.0 and i + 1 < n:
                v = _max_speed_from(corners[i].speed, _straight_len(i, lengths, corners),
                                    caps[i][1], jerk, c.speed)
                c.speed = v if v >= STOP_SPEED_MPS else 0.0
                c.half_m = min(c.half_m, _blend_half(c.speed, c, jerk))


def _leg_pieces(a: FloatArray, u: FloatArray, length: float, v_in: float, v_out: float,
                cap: tuple[float, float], jerk: float) -> list[Piece]:
    """Speed up from v_in to a peak, cruise, slow to v_out over ``length`` from ``a``."""
    vmax, acc = cap
    lo = max(v_in, v_out)
    peak = lo
    if change_dist(v_in, vmax, acc, jerk) + change_dist(vmax, v_out, acc, jerk) <= length:
        peak = vmax
    elif vmax > lo:
        hi = vmax
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if change_dist(v_in, mid, acc, jerk) + change_dist(mid, v_out, acc, jerk) <= length:
                lo = mid
            else:
                hi = mid
        peak = lo
    d1, d2 = change_dist(v_in, peak, acc, jerk), change_dist(peak, v_out, acc, jerk)
    cruise = max(0.0, length - d1 - d2)
    out: list[Piece] = []
    t1, t2 = change_time(peak - v_in, acc, jerk), change_time(peak - v_out, acc, jerk)
    if t1 > 0.0:
        out.append(Piece(a.copy(), v_in * u, (peak - v_in) * u, t1))
    if cruise > 0.0 and peak > 0.0:
        out.append(Piece(a + d1 * u, peak * u, np.zeros(3), cruise / peak))
    if t2 > 0.0:
        out.append(Piece(a + (length - d2) * u, peak * u, (v_out - peak) * u, t2))
    return out


def plan_run(points: list[FloatArray], speeds: list[float], lim: ShapingLimits,
             acc_rad_m: float | Sequence[float], traj_p: float, v_start_mps: float = 0.0
             ) -> Run | None:
    """The pieces from ``points[0]`` through each later point to a stop at the last: leg i
    (points[i] to points[i+1], none of zero length) at most ``speeds[i]`` m/s, entered at
    ``v_start_mps`` along the first leg. None if that entry speed cannot stop in the run.
    ``acc_rad_m``: the acceptance radius of every corner, or of each point (its corner's:
    a mission item's own, PX4's triplet acceptance_radius).
    Entered moving (a replan in flight: the first leg may be what is left of one, the rest
    of its blend included), the first corner's blend may take the whole first leg, which
    has no blend at its start; if the entry speed cannot slow to that corner's speed in
    it (a lower speed asked for near a corner), the corner is flown faster, up to the
    entry speed and what its angle allows, and the next leg slows; failing both, the
    first corner's blend takes half the first leg, as from rest."""
    if v_start_mps > 0.0:
        for first_cap in (0.0, v_start_mps):
            run = _plan_run(points, speeds, lim, acc_rad_m, traj_p, v_start_mps, 1.0, first_cap)
            if run is not None:
                return run
    return _plan_run(points, speeds, lim, acc_rad_m, traj_p, v_start_mps, 0.5, 0.0)


def _plan_run(points: list[FloatArray], speeds: list[float], lim: ShapingLimits,
              acc_rad_m: float | Sequence[float], traj_p: float, v_start_mps: float,
              first_share: float, first_cap_mps: float) -> Run | None:
    dirs = [(points[i + 1] - points[i]) for i in range(len(points) - 1)]
    lengths = [float(np.linalg.norm(d)) for d in dirs]
    units = [d / n for d, n in zip(dirs, lengths, strict=True)]
    caps = [axis_limits(u, s, lim) for u, s in zip(units, speeds, strict=True)]
    jerk = lim.jerk_mps3
    corners = [_Corner(speed=v_start_mps)]  # a faster entry slows along the first leg
    for i in range(1, len(units)):
        room_in = (first_share if i == 1 else 0.5) * lengths[i - 1]
        v_cap = min(caps[i - 1][0], caps[i][0])
        if i == 1 and first_cap_mps > v_cap:  # within the axis limits of both legs
            v_cap = min(axis_limits(units[0], first_cap_mps, lim)[0],
                        axis_limits(units[1], first_cap_mps, lim)[0])
        radius = acc_rad_m if isinstance(acc_rad_m, (int, float)) else acc_rad_m[i]
        corners.append(_corner(units[i - 1], units[i], room_in, 0.5 * lengths[i], v_cap, lim,
                               float(radius), traj_p))
    corners.append(_Corner())
    _settle_speeds(lengths, caps, corners, jerk)
    if change_dist(corners[0].speed, corners[1].speed, caps[0][1], jerk) > \
            _straight_len(0, lengths, corners) + 1e-9:
        return None
    return _assemble(points, units, lengths, caps, corners, jerk)


def _assemble(points: list[FloatArray], units: list[FloatArray], lengths: list[float],
              caps: list[tuple[float, float]], corners: list[_Corner], jerk: float) -> Run:
    run = Run()
    t = 0.0
    for i, u in enumerate(units):
        start = points[i] + corners[i].half_m * u
        for p in _leg_pieces(start, u, _straight_len(i, lengths, corners), corners[i].speed,
                             corners[i + 1].speed, caps[i], jerk):
            run.pieces.append(p)
            t += p.dur_s
        c = corners[i + 1]
        if c.half_m > 0.0 and i + 1 < len(units):
            dur = 2.0 * c.half_m / c.speed
            run.pieces.append(Piece(points[i + 1] - c.half_m * u, c.speed * u,
                                    c.speed * (units[i + 1] - u), dur))
            run.reached_s.append(t + 0.5 * dur)  # nearest the waypoint mid-blend
            t += dur
        else:
            run.reached_s.append(t)
    return run


def _quad_peak(c0: FloatArray, c1: FloatArray, c2: FloatArray) -> float:
    """max over u in [0, 1] of |c0 + c1 u + c2 u^2| (vectors): at an end or where the
    derivative of the squared norm (a cubic) vanishes."""
    sq = np.zeros(5)  # the squared norm's coefficients, highest power first
    for a, b, c in zip(c0, c1, c2, strict=True):
        sq += np.polymul([c, b, a], [c, b, a])
    cand = [0.0, 1.0] + [float(r.real) for r in np.roots(np.polyder(sq))
                         if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
    return math.sqrt(max(max(float(np.polyval(sq, u)), 0.0) for u in cand))


def fits(dv: FloatArray, a0: FloatArray, dur: float, lim: ShapingLimits) -> bool:
    """Whether a piece changing the velocity by ``dv`` from the acceleration ``a0`` in ``dur``
    seconds stays within MPC_ACC_HOR, MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX and MPC_JERK_AUTO.
    a(u) = a0 + (6 dv / dur - 4 a0) u + (3 a0 - 6 dv / dur) u^2; the jerk is linear in u, so
    its largest norm is at an end."""
    k = 6.0 * dv / dur
    c1, c2 = k - 4.0 * a0, 3.0 * a0 - k
    tol = 1.0 + 1e-9
    j0, j1 = (k - 4.0 * a0) / dur, (2.0 * a0 - k) / dur
    if max(float(np.linalg.norm(j0)), float(np.linalg.norm(j1))) > lim.jerk_mps3 * tol:
        return False
    if _quad_peak(a0[:2], c1[:2], c2[:2]) > lim.acc_hor_mps2 * tol:
        return False
    z = np.array([a0[2], a0[2] + c1[2] + c2[2]])
    if abs(float(c2[2])) > 1e-12:
        u = -float(c1[2]) / (2.0 * float(c2[2]))
        if 0.0 < u < 1.0:
            z = np.append(z, a0[2] + c1[2] * u + c2[2] * u * u)
    return bool(z.max() <= lim.acc_up_mps2 * tol and z.min() >= -lim.acc_dn_mps2 * tol)


def _first_fit(dur0: float, make_dv: Callable[[float], FloatArray | None], a0: FloatArray,
               lim: ShapingLimits) -> tuple[float, FloatArray] | None:
    """The shortest duration (from ``dur0``, in steps of 2 %) whose velocity change
    ``make_dv(dur)`` fits the limits from ``a0``; None if none does within 300 steps."""
    dur = max(dur0, 1e-3)
    for _ in range(300):
        dv = make_dv(dur)
        if dv is not None and fits(dv, a0, dur, lim):
            return dur, dv
        dur *= 1.02
    return None


def brake(v0: FloatArray, lim: ShapingLimits, a0: FloatArray | None = None) -> Piece:
    """The smooth-step stop from velocity ``v0`` (ENU m/s) within the limits: horizontal
    within MPC_ACC_HOR, vertical within the acceleration that opposes it, the jerk vector
    within MPC_JERK_AUTO; from the acceleration ``a0`` (ENU m/s^2) in force, if any."""
    vh = math.hypot(v0[0], v0[1])
    vz = float(v0[2])
    acc_z = lim.acc_dn_mps2 if vz > 0 else lim.acc_up_mps2
    # The jerk bounds the vector: |dv| is the full speed.
    dur = max(change_time(vh, lim.acc_hor_mps2, lim.jerk_mps3),
              change_time(vz, acc_z, lim.jerk_mps3),
              change_time(math.hypot(vh, vz), math.inf, lim.jerk_mps3))
    v = np.asarray(v0, dtype=np.float64).copy()
    if a0 is None or float(np.linalg.norm(a0)) < 1e-9:
        return Piece(np.zeros(3), v, -v, dur)
    a = np.asarray(a0, dtype=np.float64).copy()
    found = _first_fit(max(dur, float(np.linalg.norm(a)) / lim.jerk_mps3), lambda _: -v, a,
                       lim)
    if found is None:  # an acceleration beyond the limits: the jerk limit alone
        return Piece(np.zeros(3), v, -v, max(dur, 6.0 * float(np.linalg.norm(a)) /
                                              lim.jerk_mps3), a)
    return Piece(np.zeros(3), v, -v, found[0], a)


def join(p0: FloatArray, v0: FloatArray, a0: FloatArray, target: FloatArray,
         lim: ShapingLimits, speed_mps: float = math.inf) -> Piece | None:
    """The piece from the state (``p0`` m, ``v0`` m/s, ``a0`` m/s^2, ENU) in force to straight
    flight towards ``target`` (its end velocity points at it, its end acceleration is zero),
    within the limits: the acceleration in force ramps out while the velocity turns onto
    the line, keeping the speed it is heading for, (v0 + a0 dur / 2) along the line, at
    most the line's own limit (:func:`axis_limits`) and no faster over the ground than
    ``speed_mps`` (the line's speed) or the vehicle now. None if that is a stop or
    overshoots the target."""
    ground_cap_mps = max(speed_mps, math.hypot(float(v0[0]), float(v0[1])))

    def dv_at(dur: float) -> FloatArray | None:
        # The end point is c + s dur / 2 u with c independent of u: u points from c at it.
        c = p0 + 0.5 * dur * v0 + dur * dur / 12.0 * a0
        d = target - c
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            return None
        u = d / n
        # Not above the line's own speed limit: a descent that steepens the path would
        # otherwise end the join faster down than MPC_Z_VEL_MAX_DN, and a climb that
        # flattens it faster over the ground than before or the line's speed (hypothesis
        # found both).
        h = math.hypot(float(u[0]), float(u[1]))
        s = min(float((v0 + 0.5 * dur * a0) @ u),
                axis_limits(u, ground_cap_mps / h if h > 1e-9 else math.inf, lim)[0])
        if s < STOP_SPEED_MPS or 0.5 * s * dur >= n:
            return None
        return s * u - v0

    found = _first_fit(max(float(np.linalg.norm(a0)) / lim.jerk_mps3, 0.05), dv_at, a0, lim)
    if found is None:
        return None
    return Piece(p0.copy(), v0.copy(), found[1], found[0], a0.copy())
