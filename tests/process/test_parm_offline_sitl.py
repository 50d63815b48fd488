"""A `.parm` with more than the twelve gains (sat switching, its boundary layer, a rotor limit)
flies the same offline and in SITL: `quad-sitl fly` loads every parameter into the FC over
MAVLink and gives the plant its part, the offline run reads them through the same mapping
(fc.core.config); the ISE of each axis agrees within 0.5 %."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.sitl import launcher
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import simulate
from missions import PAPER_PSO, write_parm

pytestmark = [pytest.mark.timeout(300), pytest.mark.usefixtures("kernels_warm")]

AXES = ("roll", "pitch", "yaw", "x", "y", "z")


@pytest.mark.parametrize(("scenario", "disturbance", "omega_max_radps"), [
    ("hover", "off", 350.0),  # the rotor limit binds in the step
    ("circle_land", "paper", 450.0),  # a plant ignoring it would scale every command
])
def test_sat_switching_parm_flies_the_same_offline_and_in_sitl(
        tmp_path: Path, scenario: str, disturbance: str, omega_max_radps: float) -> None:
    parm = tmp_path / "sat.parm"
    write_parm(parm, {**PAPER_PSO.to_params(), "SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.2,
                      "MOT_OMEGA_MAX": omega_max_radps})
    report = tmp_path / "report"
    rc = launcher.main(["fly", scenario, "--gains", str(parm), "--disturbance", disturbance,
                        "--report", str(report)])
    doc = json.loads((report / "report.json").read_text())
    assert rc == 0, doc
    assert doc["diverged"] is None
    worst = max(doc["ise_rel_diff"].values())
    assert worst <= 0.005, doc["ise_rel_diff"]
    # The file's other parameters really flew: with the declared defaults (sign switching,
    # 400 rad/s) the same gains give a yaw ISE several times smaller.
    default = simulate(scenario_named(scenario, disturbance), PAPER_PSO.as_array())
    yaw_default = float(default.metrics[AXES.index("yaw")])
    assert doc["offline"]["yaw"]["ise"] > 2 * yaw_default
    assert doc["sitl"]["yaw"]["ise"] > 2 * yaw_default
