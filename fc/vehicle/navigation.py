"""Guided navigation commands: goto (MAV_CMD_DO_REPOSITION), orbit (MAV_CMD_DO_ORBIT), a
speed change in flight (MAV_CMD_DO_CHANGE_SPEED), loiter (MAV_CMD_NAV_LOITER_UNLIM), and the
rally points RTL may return to.

A goto in the air is a shaped target (:meth:`Flight.shaped_target`: fc.core.shaping within
PX4's MPC_* limits, continuous with the reference flown); the rest (a goto from the ground:
take-off first; the orbit; a replanned leg) are planner items (fc.core.guidance, the
minimum-jerk mission guidance) handed to :meth:`Flight.fly_nav`, each leg within
MPC_ACC_HOR and MPC_JERK_AUTO. Each returns None if accepted, else the reason, naming the
value received. As PX4 (Navigator, FlightTaskOrbit):
a goto switches to HOLD at the new position (taking off first when armed on the ground); an
orbit flies the loiter circle without end in PX4's ORBIT mode (custom mode POSCTL / ORBIT)
until another mode or command; param4 of DO_ORBIT (the number of orbits) is ignored, as PX4
ignores it; a speed change replans what is being flown at the new speed.

Positions: COMMAND_INT x/y arrive as degrees (fc.vehicle.services.command) with their frame.
A goto's altitude is in the command's frame: GLOBAL/GLOBAL_INT above mean sea level, the
RELATIVE_ALT frames above home; COMMAND_LONG (no frame) is AMSL, as PX4 reads it. An
orbit's altitude is AMSL whatever the frame: MAVSDK's do_orbit sends its absolute altitude
in GLOBAL_RELATIVE_ALT, QGC in GLOBAL, and both fly on PX4 at that altitude. NaN (or, in
COMMAND_INT, INT32_MAX; 0, 0 for lat/lon) means "where the vehicle is" for a coordinate.
The goto's yaw (param4) is in radians, as PX4's Navigator reads it and MAVSDK's
goto_location sends it (the MAVLink text says degrees; PX4 and its clients agree on
radians).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from common.frames import Home, geodetic_to_enu
from common.mavlink.modes import HOLD, MISSION, PX4_MAIN_POSCTL, Mode
from common.parameters import SPEC_BY_NAME
from fc.core.control import R_POS, R_VEL
from fc.core.guidance import (
    NAV_ORBIT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    ORBIT_YAW_FACE_CENTRE,
    ORBIT_YAW_TANGENT,
    SEG_BLEND,
    SET_SPEED,
    T_DV_ENU,
    T_KIND,
    T_T1,
    T_V0_ENU,
    NavItem,
)
from fc.vehicle.flight import Flight, PlanPrefix, Source
from fc.vehicle.params import ParamRegistry
from missions.rally import RallyPoint

PX4_POSCTL_ORBIT = 1
ORBIT: Mode = (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT)
"""PX4's orbit mode (navigation state ORBIT: custom main mode POSCTL, sub mode ORBIT)."""
ORBIT_RADIUS_M = (1.0, 1000.0)
"""PX4 FlightTaskOrbit's radius limits."""
RELATIVE_FRAMES = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT(_INT)
AMSL_FRAMES = frozenset({0, 5})  # GLOBAL(_INT)
SPEED_TYPES = {0: "airspeed", 1: "ground speed", 2: "climb speed", 3: "descent speed"}
Params = tuple[float, ...]


def target_enu(f: Flight, home: Home, lat: float, lon: float, alt: float,
               frame: int | None) -> tuple[tuple[float, float, float], str | None]:
    """(east, north, up m about home; or why the position is not one). NaN: here."""
    if frame is not None and frame not in RELATIVE_FRAMES | AMSL_FRAMES:
        return (math.nan,) * 3, f"frame {frame} not supported (GLOBAL, GLOBAL_INT or " \
            "GLOBAL_RELATIVE_ALT(_INT))"
    if lat == 0.0 and lon == 0.0:  # 0, 0: no position given (as COMMAND_INT sends it)
        lat = lon = math.nan
    if math.isnan(lat) != math.isnan(lon):
        return (math.nan,) * 3, f"latitude {lat} and longitude {lon}: both or neither NaN"
    if not math.isnan(lat) and not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        return (math.nan,) * 3, f"position ({lat}, {lon}) is not a place"
    if math.isinf(alt):
        return (math.nan,) * 3, f"altitude {alt} is not a number"
    up = alt if frame in RELATIVE_FRAMES else alt - home.alt_m
    if math.isnan(lat):
        e, n = float(f.pos[0]), float(f.pos[1])
    else:
        e, n, _ = geodetic_to_enu(lat, lon, home.alt_m, home)
    return (e, n, float(f.pos[2]) if math.isnan(up) else up), None


def leg_limits(registry: ParamRegistry) -> tuple[float, float]:
    """(acceleration m/s^2, jerk m/s^3) a commanded leg keeps within: PX4's MPC_ACC_HOR and
    MPC_JERK_AUTO, as its position controller shapes a goto."""
    return registry.get("MPC_ACC_HOR"), registry.get("MPC_JERK_AUTO")


def _speed_error(registry: ParamRegistry, label: str, v: float) -> str | None:
    """Why ``v`` m/s is not a speed the planner may fly (NAV_CRUISE_SPD's bounds)."""
    spec = SPEC_BY_NAME["NAV_CRUISE_SPD"]
    if not (math.isfinite(v) and spec.min <= v <= spec.max):
        return f"{label} {v!r} m/s out of range [{spec.min:g}, {spec.max:g}]"
    return None


def reposition(f: Flight, registry: ParamRegistry, home: Home, a: Params,
               frame: int | None) -> str | None:
    """MAV_CMD_DO_REPOSITION: param1 ground speed (-1 or NaN: the cruise speed), param4 yaw
    rad, clockwise from north (NaN: keep), param5..7 the position."""
    if not f.armed:
        return "Reposition denied: not armed"
    pos, why = target_enu(f, home, a[4], a[5], a[6], frame)
    if why is not None:
        return f"Reposition denied: {why}"
    if pos[2] <= 0.0:
        return f"Reposition denied: altitude {a[6]!r} is {pos[2]:.1f} m above home, not above " \
            "the ground"
    if math.isinf(a[3]):
        return f"Reposition denied: yaw {a[3]} rad is not an angle"
    items: list[NavItem] = []
    speed = a[0]
    if math.isfinite(speed) and speed > 0:
        bad = _speed_error(registry, "ground speed", speed)
        if bad:
            return f"Reposition denied: {bad}"
        items.append(NavItem(SET_SPEED, speed_mps=speed))
    elif not (math.isnan(speed) or speed in (-1.0, 0.0)):
        return f"Reposition denied: ground speed {speed!r} (> 0, or -1 for the default)"
    yaw = math.nan if math.isnan(a[3]) else math.pi / 2.0 - a[3]  # NED rad -> ENU rad
    if not f.on_ground:
        # In the air: the setpoint shaper (fc.core.shaping, PX4's MPC_* limits) flies it from
        # the reference flown until now, so a goto while moving has no velocity step.
        return f.shaped_target(np.array(pos), yaw, items[0].speed_mps if items
                               else registry.get("NAV_CRUISE_SPD"))
    items.insert(0, NavItem(NAV_TAKEOFF, (math.nan, math.nan, pos[2])))
    items.append(NavItem(NAV_WAYPOINT, pos, yaw_rad=yaw))
    f.fly_nav(HOLD, items, leg_limits(registry))
    return None


def orbit(f: Flight, registry: ParamRegistry, home: Home, a: Params,
          frame: int | None) -> str | None:  # noqa: ARG001 - the frame is not used, see above
    """MAV_CMD_DO_ORBIT: param1 radius m (> 0 clockwise, < 0 counter-clockwise; NaN: the
    current orbit's), param2 tangential speed m/s (NaN: the cruise speed or the current
    orbit's; negative reverses the direction), param3 ORBIT_YAW_BEHAVIOUR (NaN: face the
    centre; 1, 2, 4 keep the heading), param4 ignored, param5..7 the centre (NaN: here)."""
    if not f.armed or f.on_ground:
        return "Orbit denied: not flying"
    current = next((it for it in f.nav if it.kind == NAV_ORBIT), None) \
        if f.mode == ORBIT else None
    r = a[0]
    if math.isnan(r):
        if current is None:
            return "Orbit denied: radius NaN (the current one) and not orbiting"
        r = current.radius_m * (1.0 if current.clockwise else -1.0)
    if not (math.isfinite(r) and ORBIT_RADIUS_M[0] <= abs(r) <= ORBIT_RADIUS_M[1]):
        return f"Orbit denied: radius {a[0]!r} m; |radius| must be in " \
            f"[{ORBIT_RADIUS_M[0]:g}, {ORBIT_RADIUS_M[1]:g}]"
    v = a[1]
    if math.isnan(v):
        v = current.speed_mps if current is not None else registry.get("NAV_CRUISE_SPD")
    bad = _speed_error(registry, "velocity", abs(v))
    if bad:
        return f"Orbit denied: {bad}"
    yaw = ORBIT_YAW_FACE_CENTRE if math.isnan(a[2]) else a[2]
    if yaw not in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0):
        return f"Orbit denied: yaw behaviour {a[2]!r} is not 0..5 (ORBIT_YAW_BEHAVIOUR)"
    centre, why = target_enu(f, home, a[4], a[5], a[6], None)  # AMSL: see the module text
    if why is not None:
        return f"Orbit denied: {why}"
    if centre[2] <= 0.0:
        return f"Orbit denied: altitude {a[6]!r} is {centre[2]:.1f} m above home"
    mode = int(yaw) if int(yaw) in (ORBIT_YAW_FACE_CENTRE, ORBIT_YAW_TANGENT) else 1
    f.fly_nav(ORBIT, [NavItem(NAV_ORBIT, centre, radius_m=abs(r), clockwise=(r > 0) == (v > 0),
                              speed_mps=abs(v), orbit_yaw=mode)], leg_limits(registry))
    return None


def change_speed(f: Flight, registry: ParamRegistry, a: Params) -> str | None:
    """MAV_CMD_DO_CHANGE_SPEED in flight: param1 speed type (0 air, 1 ground: the horizontal
    speed; 2 climb, 3 descent are accepted and, as PX4's multicopters, not used), param2
    speed m/s (-1: no change, -2: back to the default). What is being flown is replanned
    from where the vehicle is at the new speed (NAV_TRAJ 1: from the reference in force,
    its velocity flowing into the leg it is on); the next command or mode starts again from
    the parameters (PX4 resets its cruising speed on a mode change too)."""
    kind = a[0]
    if kind not in SPEED_TYPES:
        return f"Change speed denied: speed type {kind!r} is not 0..3 (0 air, 1 ground, " \
            "2 climb, 3 descent)"
    v = a[1]
    if v == -1.0 or kind in (2.0, 3.0):
        return None
    if v == -2.0:  # the default: NAV_TRAJ 1's peak speed, or NAV_TRAJ 0's mean
        v = registry.get("MPC_XY_CRUISE" if registry.get("NAV_TRAJ") == 1 else "NAV_CRUISE_SPD")
    bad = _speed_error(registry, SPEED_TYPES[int(kind)], v)
    if bad:
        return f"Change speed denied: {bad}"
    if f.armed and f.goto is not None and f.mode == HOLD:  # a shaped goto: same target
        goto_pos, goto_yaw, _ = f.goto
        return f.shaped_target(goto_pos, goto_yaw, v)
    if not f.armed or f.plan is None:
        return None  # nothing in flight to change; PX4 accepts it as well
    done = max(len(f.nav) - len(f.plan_items_left), 0)
    keep = _piece_to_finish(f, done)
    skip = 0 if keep is None else len(keep.items)
    rest = [dataclasses.replace(it, speed_mps=v) if it.kind == NAV_ORBIT else it
            for it in f.nav[done + skip:] if it.kind != SET_SPEED or it.seq >= 0]
    if not rest:
        return None
    f.fly_nav(f.mode, [NavItem(SET_SPEED, speed_mps=v), *rest],
              leg_limits(registry) if f.mode != MISSION else None, keep)
    return None


def _piece_to_finish(f: Flight, done: int) -> PlanPrefix | None:
    """A speed change in a corner blend or while braking (NAV_TRAJ 1) takes effect where that
    piece ends, with no acceleration, on the leg ahead. PX4 locks the speed while turning
    (PositionSmoothing::_generateVelocitySetpoint, "Lock speed during turn"), and braking
    for a corner or a stop is set by the distance to it (computeMaxSpeedFromDistance), not
    by the cruise speed. The piece is flown as planned, and the items it completes (its
    corner's waypoint) keep their times. None elsewhere: the plan starts now."""
    if f.source is not Source.PLAN or f.guidance.traj != 1:
        return None
    table = f.table
    i = min(int(np.searchsorted(table[:, T_T1], f.t_s, side="right")), len(table) - 1)
    row = table[i]
    v0, dv = row[T_V0_ENU], row[T_DV_ENU]
    scale = float(np.linalg.norm(v0)) * float(np.linalg.norm(dv))
    turning = float(np.linalg.norm(np.cross(v0, dv))) > 1e-6 * scale
    braking = float(v0 @ dv) < -1e-6 * scale
    if int(row[T_KIND]) != SEG_BLEND or row[T_T1] <= f.t_s or not (turning or braking):
        return None
    at = float(row[T_T1])
    done_then = [d for d in f.plan_items_left if d[1] <= at]
    return PlanPrefix(at, f.nav[done:done + len(done_then)], done_then)


def hold(f: Flight, registry: ParamRegistry) -> str | None:
    """HOLD (DO_SET_MODE AUTO_LOITER, NAV_LOITER_UNLIM): in the air and moving, brake within
    MPC_ACC_HOR to where that stops the vehicle (the setpoint shaper, starting from the
    reference flown: no velocity step), as PX4's hold decelerates; otherwise hold here."""
    vel = f.ref[R_VEL:R_VEL + 2]  # horizontal, ENU m/s
    speed = float(math.hypot(vel[0], vel[1]))
    if not f.armed or f.on_ground or speed < 0.05:
        return f.hold()
    stop = f.ref[R_POS:R_POS + 3].copy()
    stop[0:2] += vel * speed / (2.0 * registry.get("MPC_ACC_HOR"))
    return f.shaped_target(stop, math.nan)


def rally_enu(points: tuple[RallyPoint, ...], home: Home) -> tuple[tuple[float, float], ...]:
    """Rally points (lat, lon deg) as east/north m about ``home``, for RTL."""
    out = []
    for lat, lon, _alt in points:
        e, n, _ = geodetic_to_enu(lat, lon, home.alt_m, home)
        out.append((float(e), float(n)))
    return tuple(out)
