"""`make demo`: the paper's circle-and-land scenario (V.B) with its disturbance and the
Table II PSO gains, flown in SITL (plant and FC processes over MAVLink), metrics printed
beside the offline rollout, plots written to reports/demo/."""

from __future__ import annotations

import sys

from groundstation.sitl import launcher as sitl_cli

REPORT_DIR = "reports/demo"


def main() -> int:
    return sitl_cli.main(["fly", "circle_land", "--gains", "missions/gains/paper-pso.parm",
                          "--disturbance", "paper", "--report", REPORT_DIR])


if __name__ == "__main__":
    sys.exit(main())
