"""`make demo`: the paper's scenario with the shipped gains, metrics printed, plots written.

Runs the SITL flight (plant and FC processes over MAVLink) when the SITL launcher is
available, else the offline rollout of the same scenario.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPORT_DIR = Path("reports/demo")


def main() -> int:
    try:
        from groundstation import sitl_cli
    except ImportError:
        sitl_cli = None  # type: ignore[assignment]
    if sitl_cli is not None:
        return sitl_cli.main(["fly", "circle_land", "--gains", "missions/gains/paper-pso.parm",
                              "--disturbance", "paper", "--report", str(REPORT_DIR)])
    from groundstation import tune_cli

    REPORT_DIR.mkdir(parents=True, exist_ok=True)
    rc = tune_cli.main(["eval", "--gains", "missions/gains/paper-pso.parm",
                        "--gains", "missions/gains/paper-cs.parm", "--scenario", "hover",
                        "--plot", str(REPORT_DIR / "hover.png"),
                        "--json", str(REPORT_DIR / "hover.json")])
    print(f"report: {REPORT_DIR.resolve()}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
