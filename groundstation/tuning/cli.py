"""`quad-tune`: offline evaluation (and tuning) of gain sets on the paper's scenarios.

    quad-tune eval --gains FILE [--gains FILE2 ...] --scenario hover|circle_land|FILE.plan
                   [--disturbance off|paper|constant] [--plot PNG] [--json FILE]
                   [--sensors PROFILE --estimator truth|ekf --sensor-seed S]

Each gain file flies with every parameter it sets (switching function, boundary layer,
adaptive law, control rate, rotor limit, planner speeds: fc.core.config, as the FC reads
them); --rate-hz, --omega-max, --switching, --bl-phi and --adaptive override the file.
On sensors (--sensors, --estimator ekf) the metrics are the true state's, with the
estimation error beside them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rich.console import Console

from groundstation.report.table3 import divergence_message, record, table3
from groundstation.tuning import compare as tune_compare
from groundstation.tuning import envelope as tune_envelope
from groundstation.tuning import run as tune_run
from groundstation.tuning.claims import chattering_of
from groundstation.tuning.metrics import M_EST_ATT, M_EST_POS, M_EST_VEL, chattering_dict
from groundstation.tuning.options import add_model_options, model_setup
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import simulate
from missions import GainFileError, MissionError, read_gains, read_parm


def cmd_eval(args: argparse.Namespace, console: Console) -> int:
    rows = {}
    traces = {}
    runs: dict[str, Any] = {}
    name = args.scenario
    for path in args.gains:
        gains = read_gains(path)  # all twelve gains present
        setup = model_setup(args, read_parm(path), origin=Path(path).name)
        vc = setup.vehicle
        scn = scenario_named(args.scenario, args.disturbance, vc.guidance)
        name = scn.name
        res = simulate(scn, gains.as_array(), vc.ctrl, setup.plant, sensing=setup.sensing)
        label = Path(path).stem
        console.print(f"{label}: {setup.describe()}")
        if setup.sensing is not None and setup.sensing.estimator == "ekf":
            m = res.metrics
            console.print(f"{label}: estimation RMS position {m[M_EST_POS]:.4f} m, velocity "
                          f"{m[M_EST_VEL]:.4f} m/s, attitude {m[M_EST_ATT]:.3f} deg")
        rows[label] = res.metrics
        traces[label] = res.trace
        runs[label] = {"control_rate_hz": vc.ctrl.rate_hz, "params": dict(vc.values),
                       "chattering": chattering_dict(chattering_of(res.trace,
                                                                   vc.ctrl.kind != "pid"))}
    rates = sorted({r["control_rate_hz"] for r in runs.values()})
    title = (f"{name}, disturbance {args.disturbance}, control "
             f"{'/'.join(f'{r:g}' for r in rates)} Hz")
    table3(rows, name, console)
    if args.plot:
        from groundstation.report.plots import plot_flight

        for label, trace in traces.items():
            out = Path(args.plot)
            if len(traces) > 1:
                out = out.with_name(f"{out.stem}-{label}{out.suffix}")
            files = plot_flight(trace, out, f"{label}: {title}")
            console.print("plots: " + ", ".join(str(f) for f in files))
    if args.json:
        sensing = {"sensors": args.sensors, "estimator": args.estimator,
                   "sensor_seed": args.sensor_seed}
        doc: dict[str, Any] = {"scenario": name, "disturbance": args.disturbance, **sensing,
                               "control_rate_hz": rates[0] if len(rates) == 1 else rates,
                               "runs": {}}
        for label, row in rows.items():
            doc["runs"][label] = {"metrics": record(row), "diverged": divergence_message(row),
                                  **runs[label]}
        Path(args.json).write_text(json.dumps(doc, indent=2))
        console.print(f"metrics: {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="quad-tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="fly a scenario offline with gain sets; Table III metrics")
    ev.add_argument("--gains", action="append", required=True,
                    help=".parm gain file (repeat); flown with every parameter it sets")
    add_model_options(ev)
    ev.add_argument("--plot", help="PNG of outputs vs references and rotor speeds")
    ev.add_argument("--json", help="write the metrics as JSON here")
    ev.set_defaults(func=cmd_eval)
    tune_run.add_parser(sub)
    tune_compare.add_parser(sub)
    tune_envelope.add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    console = Console(soft_wrap=True)  # a line piped to a script stays one line
    try:
        return int(args.func(args, console))
    except (GainFileError, MissionError, ValueError, OSError) as exc:
        print(f"quad-tune: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
