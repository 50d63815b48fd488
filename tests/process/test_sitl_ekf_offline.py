"""`quad-sitl fly` on sensors and the EKF meets its offline rollout (issue 13): the plant
samples px4-gazebo sensors with a seed, the FC flies its EKF's estimate, and the offline run
with the same profile, seed and estimator, over the same timeline from sim t = 0 (the
ground wait while the EKF aligns included), gives the same flight: the ISE of the TRUE
state (the log's STATE64) within 1 % on every axis, and the same estimation error. The
vehicle, the hover's target and the mission are the FC's as they came over MAVLink
(float32), the mission planned from the estimate the FC planned it from."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.sitl import launcher
from missions import PAPER_PSO, write_parm

pytestmark = [pytest.mark.timeout(300), pytest.mark.usefixtures("kernels_warm")]


@pytest.mark.parametrize(("scenario", "seed"), [("hover", 2), ("circle_land", 0)])
def test_a_flight_on_px4_gazebo_and_the_ekf_agrees_with_offline_within_1_percent(
        tmp_path: Path, scenario: str, seed: int) -> None:
    parm = tmp_path / "paper-pso.parm"  # the paper's PSO gains
    write_parm(parm, PAPER_PSO.to_params())
    report = tmp_path / "report"
    rc = launcher.main(["fly", scenario, "--gains", str(parm),
                        "--sensors", "px4-gazebo", "--estimator", "ekf", "--sensor-seed", str(seed),
                        "--report", str(report)])
    doc = json.loads((report / "report.json").read_text())
    assert rc == 0, doc
    assert doc["diverged"] is None and doc["estimator"] == "ekf"
    # The scenario started after the EKF had aligned on the ground, at the tick the plant
    # held its clock (--hold-at-s): the same every run, whatever the machine's load.
    assert doc["scenario_start_s"] == pytest.approx(launcher.EKF_HOLD_S, abs=0.005)
    assert max(doc["ise_rel_diff"].values()) <= 0.01, doc["ise_rel_diff"]
    sitl, offline = doc["sitl"], doc["offline"]
    for key in ("est_pos_rms_m", "est_vel_rms_mps", "est_att_rms_deg"):
        assert sitl[key] == pytest.approx(offline[key], rel=0.01), key
    # The estimate was flown, not the truth: its error is there, and small.
    assert 0.0 < sitl["est_pos_rms_m"] < 0.05
    # Scored over the scenario: hover 20 s; the mission until it disarmed after landing (when
    # depends on the estimate: the landing is detected on it).
    if scenario == "hover":
        assert sitl["duration_s"] == pytest.approx(20.0)
    else:
        assert 17.0 < sitl["duration_s"] <= 20.0
