"""`quad-tune envelope`: the largest cruise speed each gain set flies a 90 deg corner mission
at, inside the envelope (the flight envelope's item 6).

    quad-tune envelope [--gains F.parm ...] [--tolerance 0.25] [--leg-m 150] [--alt-m 25]
                       [--sensors truth|PROFILE] [--sensor-seed N] [--json FILE]
                       [--markdown FILE]

The mission: take off to ``--alt-m``, DO_CHANGE_SPEED v, three waypoints ``--leg-m`` apart
with a 90 deg corner at the first two (east, north, west), then RTL; flown by the FC's
`Flight` in process on the plant (groundstation.tuning.onplant: the declared defaults, the
envelope; no wind), on the true state or, with ``--sensors``, on the FC's EKF fed by that
sensor profile (seeded ``--sensor-seed``), after it has aligned on the ground. A flight
passes when, all flight long (take-off included): the tilt stays within MPC_TILTMAX_AIR + 5
deg; the plant never crashes; the vehicle stays within TRACK_ERR_MAX_M of its reference;
and it lands and disarms within 1 m of home, at most LATE_S after the plan's end. A flight
stops at its first failure.

The speed is bisected in [1, MPC_XY_VEL_MAX] m/s to ``--tolerance``: the top first (a pass
ends it), then 1 m/s (a fail: the set flies no speed, 0), then halves, assuming a set that
flies a speed flies every lower one. Default: every shipped set for the paper's airframe.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from common.airframe import AIRFRAME_PARAM_IDS
from common.mavlink.modes import MISSION
from common.parameters import SPEC_BY_NAME
from common.state_layout import X_PHI, X_POS, X_THETA, X_VEL, X_X, X_Y, X_Z
from fc.core.control import R_POS
from fc.core.controllers import controller_of_params
from fc.core.guidance import NAV_RTL, NAV_TAKEOFF, NAV_WAYPOINT, SET_SPEED, NavItem
from groundstation.tuning.onplant import TICK_S, Crashed, OnPlant, OnSensors
from missions import gains_path, read_parm
from missions.gains import gains_dir, write_text_atomic
from sim_plant.sensor_profile import load_profile

LEG_M = 150.0
"""Long enough for MPC_XY_VEL_MAX (12 m/s): 3 m/s^2 and 4 m/s^3 reach it in 40 m from rest
and brake from it in as much, so each leg flies at the cruise in its middle."""
ALT_M = 25.0  # MAVSDK mission.py's altitude
TILT_MARGIN_DEG = 5.0
TRACK_ERR_MAX_M = 2.0
"""Distance from the reference (3-D) beyond which a flight fails: PX4's MPC_XY_ERR_MAX
default, the error past which its planner stops believing the vehicle follows. The sets that
fly the mission keep within 0.05 m; the one that loses its reference is 80 m off."""
LANDED_WITHIN_M = 1.0
LATE_S = 60.0  # landed at most this long after the plan's end
MIN_SPEED_MPS = 1.0
TRUTH = "truth"  # --sensors: fly the true state
TOLERANCE_MPS = 0.25


def corner_mission(speed_mps: float, leg_m: float = LEG_M, alt_m: float = ALT_M
                   ) -> list[NavItem]:
    """Take-off, the speed, three waypoints with two 90 deg corners, RTL (ENU m)."""
    return [NavItem(NAV_TAKEOFF, (math.nan, math.nan, alt_m)),
            NavItem(SET_SPEED, speed_mps=speed_mps),
            NavItem(NAV_WAYPOINT, (leg_m, 0.0, alt_m)),
            NavItem(NAV_WAYPOINT, (leg_m, leg_m, alt_m)),
            NavItem(NAV_WAYPOINT, (0.0, leg_m, alt_m)),
            NavItem(NAV_RTL)]


@dataclass(frozen=True)
class CornerFlight:
    """One corner mission at ``speed_mps``: passed, or why not (the first failure)."""

    speed_mps: float
    passed: bool
    why: str
    max_tilt_deg: float
    max_error_m: float
    peak_speed_mps: float
    """The vehicle's largest horizontal speed: the legs reached the cruise."""
    home_m: float
    """Where it landed from home (horizontal, m); NaN if it did not land."""
    sim_s: float


def _tilt_deg(x: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(x[X_PHI]) * math.cos(x[X_THETA])))))


def fly_corner(params: Mapping[str, float], speed_mps: float, leg_m: float = LEG_M,
               alt_m: float = ALT_M, sensors: str = TRUTH, seed: int = 0) -> CornerFlight:
    """Fly the corner mission at ``speed_mps`` with ``params``, on the true state or the
    EKF on the ``sensors`` profile; stop at the first failure."""
    vehicle = OnPlant(params) if sensors == TRUTH else OnSensors(params, seed, sensors)
    f, x = vehicle.flight, vehicle.x
    tilt_max = f.registry.get("MPC_TILTMAX_AIR") + TILT_MARGIN_DEG
    why = f.arm(True)
    if why is not None:
        raise ValueError(why)
    f.fly_nav(MISSION, corner_mission(speed_mps, leg_m, alt_m))
    t, tilt, err, peak, why = vehicle.t_s, 0.0, 0.0, 0.0, ""
    end_s = (f.plan.end_s if f.plan is not None else t) + LATE_S
    while f.armed and not why:
        try:
            vehicle.step(t)
        except Crashed as exc:
            why = f"crashed at {t:.1f} s: {exc}"
        t += TICK_S
        tilt = max(tilt, _tilt_deg(x))
        err = max(err, float(np.linalg.norm(x[X_POS] - f.ref[R_POS:R_POS + 3])))
        peak = max(peak, math.hypot(x[X_VEL][0], x[X_VEL][1]))
        if why:
            break
        if tilt > tilt_max:
            why = f"tilt {tilt:.1f} deg at {t:.1f} s"
        elif err > TRACK_ERR_MAX_M:
            why = f"{err:.1f} m off its reference at {t:.1f} s"
        elif t > end_s:
            why = f"not landed {LATE_S:g} s after the plan's end"
    home = math.hypot(x[X_X], x[X_Y]) if not f.armed and x[X_Z] < 0.1 else math.nan
    if not why and not home <= LANDED_WITHIN_M:
        why = f"landed {home:.2f} m from home"
    return CornerFlight(speed_mps, not why, why, tilt, err, peak, home, t)


Flyer = Callable[[Mapping[str, float], float], CornerFlight]


@dataclass
class EnvelopeRow:
    """A gain set's bisection: every flight flown, the largest speed that passed (0: none)."""

    label: str
    controller: str
    top_mps: float
    flights: list[CornerFlight] = field(default_factory=list)

    @property
    def largest_mps(self) -> float:
        return max((fl.speed_mps for fl in self.flights if fl.passed), default=0.0)

    def at_largest(self) -> CornerFlight | None:
        return next((fl for fl in self.flights if fl.passed and
                     fl.speed_mps == self.largest_mps), None)

    def first_failure(self) -> CornerFlight | None:
        """The lowest speed that failed (what limits the set)."""
        failed = [fl for fl in self.flights if not fl.passed]
        return min(failed, key=lambda fl: fl.speed_mps) if failed else None


def bisect_speed(row: EnvelopeRow, params: Mapping[str, float], fly: Flyer,
                 tolerance_mps: float) -> EnvelopeRow:
    """Fill ``row``: the top speed (a pass ends it), then MIN_SPEED_MPS (a fail ends it:
    no speed), then halves to ``tolerance_mps``."""
    lo, hi = MIN_SPEED_MPS, row.top_mps
    row.flights.append(fly(params, hi))
    if row.flights[-1].passed or hi <= lo:
        return row
    row.flights.append(fly(params, lo))
    if not row.flights[-1].passed:
        return row
    while hi - lo > tolerance_mps:
        mid = 0.5 * (lo + hi)
        row.flights.append(fly(params, mid))
        lo, hi = (mid, hi) if row.flights[-1].passed else (lo, mid)
    return row


def shipped_for_paper_airframe() -> list[Path]:
    """The shipped gain sets that fly the paper's quadrotor (no airframe ids of their own)."""
    frame = {n for n in AIRFRAME_PARAM_IDS if n.startswith(("AF_", "CA_ROTOR"))}
    return [p for p in sorted(gains_dir().glob("*.parm")) if not frame & set(read_parm(p))]


def controller_label(params: Mapping[str, float]) -> str:
    """The controller's name, smc-adapt for the SMC with SMC_ADAPT 1."""
    name = controller_of_params(params)
    return "smc-adapt" if name == "smc" and params.get("SMC_ADAPT", 0.0) else name


def gain_file(name: str) -> Path:
    """A gain file's path, or a shipped set's by its name (paper-pso)."""
    path = Path(name)
    if path.suffix == ".parm" or path.exists():
        return path
    try:
        return gains_path(name)
    except KeyError as exc:
        raise ValueError(f"--gains {name}: {exc.args[0]}") from None


def measure(paths: Iterable[Path], tolerance_mps: float, fly: Flyer,
            log: Callable[[str], None] = lambda _: None) -> list[EnvelopeRow]:
    """Bisect every set in ``paths``, saying which set flies and what it reached."""
    rows = []
    for path in paths:
        params = read_parm(path)
        row = EnvelopeRow(path.stem, controller_label(params),
                          float(params.get("MPC_XY_VEL_MAX", SPEC_BY_NAME["MPC_XY_VEL_MAX"]
                                           .default)))
        log(f"{row.label} ({row.controller}):")
        rows.append(bisect_speed(row, params, fly, tolerance_mps))
        log(f"  largest cruise: {largest_text(row)}")
    return rows


COLUMNS = ("set", "controller", "largest cruise (m/s)", "peak flown (m/s)", "max tilt (deg)",
           "max error (m)", "landed from home (m)", "lowest failure")


def largest_text(row: EnvelopeRow) -> str:
    return f"{row.largest_mps:.2f} m/s" if row.at_largest() else "none (0 m/s)"


def row_cells(row: EnvelopeRow) -> tuple[str, ...]:
    """The table's cells for ``row``: the flight at the largest speed, and the first
    failure's speed and reason."""
    best, fail = row.at_largest(), row.first_failure()
    largest = f"{row.largest_mps:.2f}" if best else "none (0)"
    figures = (f"{best.peak_speed_mps:.2f}", f"{best.max_tilt_deg:.1f}",
               f"{best.max_error_m:.3f}", f"{best.home_m:.2f}") if best else ("-",) * 4
    above = f"{fail.speed_mps:.2f} m/s: {fail.why}" if fail else "- (passed MPC_XY_VEL_MAX)"
    return (row.label, row.controller, largest, *figures, above)


def rich_table(rows: list[EnvelopeRow], title: str) -> Table:
    t = Table(*COLUMNS, title=title)
    for row in rows:
        t.add_row(*row_cells(row))
    return t


def markdown(rows: list[EnvelopeRow]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in row_cells(r)) + " |"
              for r in rows]
    return "\n".join(lines) + "\n"


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def as_json(rows: list[EnvelopeRow], settings: Mapping[str, Any]) -> dict[str, Any]:
    return {"settings": dict(settings), "sets": [
        {"set": r.label, "controller": r.controller, "top_mps": r.top_mps,
         "largest_mps": r.largest_mps,
         "flights": [{k: _finite(v) if isinstance(v, float) else v
                      for k, v in asdict(fl).items()} for fl in r.flights]}
        for r in rows]}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("envelope", help="the largest cruise speed each gain set flies "
                              "a 90 deg corner mission at, inside the envelope",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gains", action="append", default=None, metavar="F.parm|NAME",
                   help="a gain set (repeat; a shipped one by name); default every shipped "
                        "set for the paper's airframe")
    p.add_argument("--tolerance", type=float, default=TOLERANCE_MPS,
                   help="bisect until the speed is known to this, m/s")
    p.add_argument("--leg-m", type=float, default=LEG_M, help="leg length, m")
    p.add_argument("--alt-m", type=float, default=ALT_M, help="mission altitude, m")
    p.add_argument("--sensors", default=TRUTH, metavar="truth|PROFILE",
                   help="fly the true state (truth) or the EKF on this sensor profile "
                        "(px4-gazebo, ...)")
    p.add_argument("--sensor-seed", type=int, default=0, help="the sensors' seed")
    p.add_argument("--json", help="write every flight as JSON here")
    p.add_argument("--markdown", help="write the table as Markdown here")
    p.set_defaults(func=cmd_envelope)


def cmd_envelope(args: argparse.Namespace, console: Console) -> int:
    if not args.tolerance > 0.0:
        raise ValueError(f"--tolerance {args.tolerance}: must be > 0 m/s")
    if not (args.leg_m > 0.0 and args.alt_m > 0.0):
        raise ValueError(f"--leg-m {args.leg_m} and --alt-m {args.alt_m}: must be > 0 m")
    if args.sensors != TRUTH:
        load_profile(args.sensors)  # a bad name or file fails here, naming it
    if args.sensor_seed < 0:
        raise ValueError(f"--sensor-seed {args.sensor_seed}: must be >= 0")
    paths = [gain_file(g) for g in args.gains] if args.gains else shipped_for_paper_airframe()

    def fly(params: Mapping[str, float], v: float) -> CornerFlight:
        fl = fly_corner(params, v, args.leg_m, args.alt_m, args.sensors, args.sensor_seed)
        console.print(f"  {v:5.2f} m/s: " + ("passed" if fl.passed else fl.why))
        return fl

    rows = measure(paths, args.tolerance, fly, console.print)
    flown = "the true state" if args.sensors == TRUTH else \
        f"the EKF on {args.sensors} (seed {args.sensor_seed})"
    title = (f"90 deg corner mission, {args.leg_m:g} m legs at {args.alt_m:g} m, RTL, on "
             f"{flown}; speed to {args.tolerance:g} m/s")
    console.print(rich_table(rows, title))
    settings = {"leg_m": args.leg_m, "alt_m": args.alt_m, "tolerance_mps": args.tolerance,
                "sensors": args.sensors, "sensor_seed": args.sensor_seed,
                "tilt_margin_deg": TILT_MARGIN_DEG, "track_err_max_m": TRACK_ERR_MAX_M,
                "landed_within_m": LANDED_WITHIN_M}
    if args.json:
        write_text_atomic(Path(args.json), json.dumps(as_json(rows, settings), indent=2) + "\n")
        console.print(f"flights: {args.json}")
    if args.markdown:
        write_text_atomic(Path(args.markdown), markdown(rows))
        console.print(f"table: {args.markdown}")
    return 0
