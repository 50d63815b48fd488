"""Which control rates each shipped controller flies at (issue 22: a simulator sets the FC's
rate, one tick per sample, as PX4's lockstep does): the hover step on our plant, offline,
at each CTRL_RATE_HZ, in the paper's loop and in the envelope.

    PYTHONPATH=. python bench/bench_rates.py

Prints a Markdown table of the hover's position ISE (x + y + z, m^2 s) per gain set, loop
and rate; "div" where the flight diverged. The plant steps at 1 kHz (2 kHz for the rates
that do not divide 1 kHz)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fc.core.config import configs_from_params  # noqa: E402
from groundstation.tuning.metrics import M_DIVERGED, M_ISE  # noqa: E402
from groundstation.tuning.scenarios import scenario_named  # noqa: E402
from groundstation.tuning.sim import simulate  # noqa: E402
from missions.gains import read_parm  # noqa: E402
from missions.scenarios import Loop, gains_path  # noqa: E402

RATES_HZ = (50, 100, 200, 250, 400, 500, 1000)
GAIN_SETS = ("paper-pso", "tuned-pso", "smc-adapt", "sta", "pid", "ismc")
X_AXES = (3, 4, 5)  # x, y, z in the metrics' per-axis order


def position_ise(gains: str, loop: Loop, rate_hz: int) -> str:
    vc = configs_from_params(loop.applied({**read_parm(gains_path(gains)),
                                           "CTRL_RATE_HZ": rate_hz}))
    phys = 1000.0 if 1000 % rate_hz == 0 else 2000.0
    m = simulate(scenario_named("hover", "off"), vc.gains, vc.ctrl, vc.plant,
                 phys_rate_hz=phys).metrics
    return "div" if m[M_DIVERGED] > 0.5 else f"{sum(m[M_ISE + i] for i in X_AXES):.3f}"


def main() -> int:
    print("| gains | loop | " + " | ".join(f"{hz} Hz" for hz in RATES_HZ) + " |")
    print("|---|---|" + "---|" * len(RATES_HZ))
    for g in GAIN_SETS:
        for loop in (Loop.PAPER, Loop.ENVELOPE):
            cells = [position_ise(g, loop, hz) for hz in RATES_HZ]
            print(f"| {g} | {loop.value} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
