"""`quad-tune`: offline evaluation (and tuning) of gain sets on the paper's scenarios.

    quad-tune eval --gains FILE [--gains FILE2 ...] --scenario hover|circle_land|FILE.plan
                   [--disturbance off|paper|constant] [--plot PNG] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rich.console import Console

from fc.core.control import ControllerConfig
from groundstation.report.table3 import divergence_message, record, table3
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import simulate
from missions import GainFileError, MissionError, read_gains
from sim_plant.params import QuadParams


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that flies the model offline."""
    p.add_argument("--scenario", default="hover",
                   help="hover, circle_land, or a mission file (.plan/.waypoints)")
    p.add_argument("--disturbance", default="off", choices=("off", "paper", "constant"))
    p.add_argument("--rate-hz", type=float, default=500.0, help="control rate (Hz)")
    p.add_argument("--omega-max", type=float, default=400.0, help="rotor limit (rad/s)")
    p.add_argument("--motor-tau", type=float, default=0.0, help="motor lag (s); 0 = none")
    p.add_argument("--switching", default="sign", choices=("sign", "sat", "tanh"))
    p.add_argument("--bl-phi", type=float, default=0.05, help="boundary-layer width")
    p.add_argument("--adaptive", action="store_true", help="adaptive k (paper III.B)")


def configs(args: argparse.Namespace) -> tuple[ControllerConfig, QuadParams]:
    plant = QuadParams(omega_max_radps=args.omega_max, tau_motor_s=args.motor_tau)
    ctrl = ControllerConfig(switching=args.switching, bl_phi=args.bl_phi,
                            adaptive=args.adaptive, rate_hz=args.rate_hz,
                            model=QuadParams(omega_max_radps=args.omega_max))
    return ctrl, plant


def cmd_eval(args: argparse.Namespace, console: Console) -> int:
    scn = scenario_named(args.scenario, args.disturbance)
    ctrl, plant = configs(args)
    rows = {}
    traces = {}
    for path in args.gains:
        gains = read_gains(path)
        res = simulate(scn, gains.as_array(), ctrl, plant)
        label = Path(path).stem
        rows[label] = res.metrics
        traces[label] = res.trace
    title = f"{scn.name}, disturbance {args.disturbance}, control {args.rate_hz:g} Hz"
    table3(rows, scn.name, console)
    if args.plot:
        from groundstation.report.plots import plot_flight

        for label, trace in traces.items():
            out = Path(args.plot)
            if len(traces) > 1:
                out = out.with_name(f"{out.stem}-{label}{out.suffix}")
            files = plot_flight(trace, out, f"{label}: {title}")
            console.print("plots: " + ", ".join(str(f) for f in files))
    if args.json:
        doc: dict[str, Any] = {"scenario": scn.name, "disturbance": args.disturbance,
                               "control_rate_hz": args.rate_hz, "runs": {}}
        for label, row in rows.items():
            doc["runs"][label] = {"metrics": record(row), "diverged": divergence_message(row)}
        Path(args.json).write_text(json.dumps(doc, indent=2))
        console.print(f"metrics: {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="quad-tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="fly a scenario offline with gain sets; Table III metrics")
    ev.add_argument("--gains", action="append", required=True, help=".parm gain file (repeat)")
    add_model_options(ev)
    ev.add_argument("--plot", help="PNG of outputs vs references and rotor speeds")
    ev.add_argument("--json", help="write the metrics as JSON here")
    ev.set_defaults(func=cmd_eval)
    try:
        from groundstation.tuning import run as tune_run
    except ImportError:
        pass
    else:
        tune_run.add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    console = Console()
    try:
        return int(args.func(args, console))
    except (GainFileError, MissionError, ValueError, OSError) as exc:
        console.print(f"[bold red]error:[/] {exc}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
