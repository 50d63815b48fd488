"""A `.parm` with more than the twelve gains (switching function, boundary layer, rotor limit,
control rate, take-off speed) flies the same offline and in SITL: `quad-sitl fly` loads every
parameter into the FC over MAVLink and gives the plant its part, the offline run reads them
through the same mapping (fc.core.config); the ISE of each axis agrees within 0.5 %."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.sitl import launcher
from groundstation.tuning.metrics import M_F
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import simulate
from missions import PAPER_PSO, write_parm

pytestmark = [pytest.mark.timeout(300), pytest.mark.usefixtures("kernels_warm")]

SAT = {"SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.2}


@pytest.mark.parametrize(("scenario", "disturbance", "extra"), [
    ("hover", "off", {**SAT, "MOT_OMEGA_MAX": 350.0}),  # the rotor limit binds in the step
    # A plant that ignored the rotor limit would scale every command by 400/450.
    ("circle_land", "paper", {**SAT, "MOT_OMEGA_MAX": 450.0}),
    # The plant's state rate follows the control rate; take-off speed replans the mission.
    ("circle_land", "off", {"SMC_SW_MODE": 2.0, "CTRL_RATE_HZ": 250.0, "NAV_TKO_SPD": 1.0}),
], ids=["hover-sat-omega350", "circle-sat-omega450-paper", "circle-tanh-250Hz-takeoff"])
def test_a_parm_flies_the_same_offline_and_in_sitl(
        tmp_path: Path, scenario: str, disturbance: str, extra: dict[str, float]) -> None:
    parm = tmp_path / "vehicle.parm"
    write_parm(parm, {**PAPER_PSO.to_params(), **extra})
    report = tmp_path / "report"
    rc = launcher.main(["fly", scenario, "--gains", str(parm), "--disturbance", disturbance,
                        "--report", str(report)])
    doc = json.loads((report / "report.json").read_text())
    assert rc == 0, doc
    assert doc["diverged"] is None
    worst = max(doc["ise_rel_diff"].values())
    assert worst <= 0.005, doc["ise_rel_diff"]
    # The file's other parameters really flew: with the declared defaults the same gains
    # fly measurably differently.
    default = simulate(scenario_named(scenario, disturbance), PAPER_PSO.as_array())
    f_default = float(default.metrics[M_F])
    assert abs(doc["offline"]["F"] - f_default) > 0.01 * f_default
    assert abs(doc["sitl"]["F"] - f_default) > 0.01 * f_default
