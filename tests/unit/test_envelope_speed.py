"""`quad-tune envelope` (groundstation.tuning.envelope): the bisection of the largest cruise
speed on the 90 deg corner mission, and the command flown on the FC's Flight in process
(groundstation.tuning.onplant) for a set that flies PX4's default cruise (on the true state
and on the EKF) and one that cannot."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import pytest

from groundstation.tuning.cli import main
from groundstation.tuning.envelope import (
    MIN_SPEED_MPS,
    TRACK_ERR_MAX_M,
    CornerFlight,
    EnvelopeRow,
    bisect_speed,
    shipped_for_paper_airframe,
)

PX4_CRUISE_MPS = 5.0  # MPC_XY_CRUISE's default


def _threshold(limit_mps: float, flown: list[float]):  # type: ignore[no-untyped-def]
    def fly(params: Mapping[str, float], v: float) -> CornerFlight:
        flown.append(v)
        ok = v <= limit_mps
        return CornerFlight(v, ok, "" if ok else "too fast", 10.0, 0.01, v, 0.0, 100.0)
    return fly


@pytest.mark.parametrize("limit", [0.5, 1.0, 3.3, 7.77, 11.9, 12.0])
def test_the_bisection_finds_the_largest_speed_within_the_tolerance(limit: float) -> None:
    flown: list[float] = []
    row = bisect_speed(EnvelopeRow("s", "smc", 12.0), {}, _threshold(limit, flown), 0.25)
    if limit >= 12.0:
        assert flown == [12.0] and row.largest_mps == 12.0  # the top passes: one flight
    elif limit < MIN_SPEED_MPS:
        assert flown == [12.0, MIN_SPEED_MPS] and row.largest_mps == 0.0
        assert row.at_largest() is None and row.first_failure() is not None
    else:
        assert limit - 0.25 < row.largest_mps <= limit
        fail = row.first_failure()
        assert fail is not None and fail.speed_mps - row.largest_mps <= 0.25


def _envelope(tmp_path: Path, gains: str, capsys: pytest.CaptureFixture[str]
              ) -> tuple[dict[str, object], str]:
    out = tmp_path / "envelope.json"
    assert main(["envelope", "--gains", gains, "--tolerance", "4", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["sets"]) == 1
    return doc["sets"][0], capsys.readouterr().out


def test_paper_pso_flies_px4s_default_cruise_inside_the_envelope(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    row, _ = _envelope(tmp_path, "paper-pso", capsys)
    assert row["largest_mps"] >= PX4_CRUISE_MPS  # type: ignore[operator]
    best = next(f for f in row["flights"] if f["speed_mps"] == row["largest_mps"])  # type: ignore[attr-defined]
    assert best["passed"] and best["max_tilt_deg"] <= 45.0 + 5.0
    assert best["max_error_m"] < TRACK_ERR_MAX_M and best["home_m"] <= 1.0
    # The legs reach the speed: the vehicle flies it, not a planner's cut of it.
    assert best["peak_speed_mps"] >= 0.95 * best["speed_mps"]


def test_a_set_that_loses_its_reference_reports_a_low_speed_and_why(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # tuned-cs (CS on the paper's hover step, our loop) drifts off its reference on a leg.
    row, said = _envelope(tmp_path, "tuned-cs", capsys)
    assert MIN_SPEED_MPS <= row["largest_mps"] < PX4_CRUISE_MPS  # type: ignore[operator]
    failed = [f for f in row["flights"] if not f["passed"]]  # type: ignore[attr-defined]
    assert failed and all("off its reference" in f["why"] for f in failed)
    assert "tuned-cs (smc):" in said


def test_on_the_ekf_and_px4_gazebo_sensors_paper_pso_flies_px4s_cruise(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "envelope.json"
    assert main(["envelope", "--gains", "paper-pso", "--tolerance", "4", "--sensors",
                 "px4-gazebo", "--sensor-seed", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["settings"]["sensors"] == "px4-gazebo"
    row = doc["sets"][0]
    assert row["largest_mps"] >= PX4_CRUISE_MPS
    best = next(f for f in row["flights"] if f["speed_mps"] == row["largest_mps"])
    assert best["max_tilt_deg"] <= 45.0 + 5.0 and best["home_m"] <= 1.0
    assert "on the EKF on px4-gazebo (seed 1)" in capsys.readouterr().out


def test_the_default_sets_are_the_paper_airframes() -> None:
    names = {p.stem for p in shipped_for_paper_airframe()}
    assert {"paper-pso", "paper-cs", "pid", "sta", "ismc", "tuned-cs"} <= names
    assert not any(n.startswith(("hummingbird", "px4-sih")) for n in names)
