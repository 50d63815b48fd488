"""`quad-sitl campaign`'s pieces that fly nothing (groundstation.sitl.campaign): the seed
list, the summary rows over the flights with metrics, which flight is the worst, the table
and the tilt of a trace. The flights themselves: tests/process/test_campaign.py."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from common.state_layout import X_PHI, X_THETA
from groundstation.sitl import launcher
from groundstation.sitl.campaign import (
    COLUMNS,
    MAX_SEEDS,
    SeedResult,
    markdown_table,
    max_tilt_deg,
    parse_seeds,
    summary_rows,
    worst_flight,
)
from groundstation.tuning.rollout import N_TRACE, TR_X

GAINS = str(Path(__file__).resolve().parents[2] / "missions/gains/paper-pso.parm")


def test_seeds_ranges_lists_order_and_refusals() -> None:
    assert parse_seeds("0-3") == (0, 1, 2, 3)
    assert parse_seeds("7,2, 4-5,2") == (7, 2, 4, 5)  # as given, each once
    assert parse_seeds("9") == (9,)
    for bad, why in (("3-1", "N <= M"), ("-2", "not N or N-M"), ("a", "not N or N-M"),
                     ("1,,2", "not N or N-M"), (f"0-{MAX_SEEDS}", "more than")):
        with pytest.raises(ValueError, match=why):
            parse_seeds(bad)


def _result(seed: int, f: float, failed: str | None = None,
            diverged: str | None = None) -> SeedResult:
    row = {c: f * (i + 1) for i, c in enumerate(COLUMNS)}
    row.update(F=f, diverged=diverged, alerts=[], failed=failed)
    return SeedResult(seed, row, 1.0)


def test_summary_leaves_out_failed_and_diverged_flights() -> None:
    results = [_result(0, 1.0), _result(1, 3.0), _result(2, 2.0),
               _result(3, 100.0, diverged="DIVERGED at t = 1 s"),
               _result(4, math.nan, failed="QuadError: no heartbeat")]
    s = summary_rows(results)
    assert s["median"]["F"] == 2.0 and s["worst"]["F"] == 3.0
    assert s["worst"]["ise_pitch"] == 6.0  # column 2 of the stand-in rows: 2 x F
    assert math.isnan(summary_rows([_result(5, math.nan, failed="x")])["median"]["F"])


def test_the_worst_flight_a_failure_then_a_divergence_then_the_largest_f() -> None:
    ok = [_result(0, 1.0), _result(1, 5.0), _result(2, 2.0)]
    assert worst_flight(ok).seed == 1
    diverged = [*ok, _result(3, 0.5, diverged="DIVERGED")]
    assert worst_flight(diverged).seed == 3
    assert worst_flight([*diverged, _result(4, math.nan, failed="x")]).seed == 4


def test_table_has_a_row_per_seed_then_median_and_worst() -> None:
    results = [_result(0, 1.0), _result(1, 2.0, failed="GcsTimeout: no ACK")]
    lines = markdown_table(results, summary_rows(results)).splitlines()
    assert lines[0].split("|")[2].strip() == COLUMNS[0]
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == ["0", "1", "median", "worst"]
    assert "GcsTimeout: no ACK" in lines[3]


def test_max_tilt_of_a_trace() -> None:
    trace = np.zeros((3, N_TRACE))
    trace[1, TR_X + X_PHI] = math.radians(30.0)
    trace[2, TR_X + X_PHI] = trace[2, TR_X + X_THETA] = math.radians(20.0)
    expected = math.degrees(math.acos(math.cos(math.radians(20.0)) ** 2))
    assert max_tilt_deg(trace) == pytest.approx(max(30.0, expected))


def test_dask_without_the_cluster_extra_says_which_extra_to_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    code = launcher.main(["campaign", "hover", "--gains", GAINS, "--seeds", "0-1", "--report",
                          str(tmp_path / "r"), "--dask", "tcp://127.0.0.1:8786"])
    err = capsys.readouterr().err
    assert code == 2 and "pip install -e '.[cluster]'" in err, err
    assert not (tmp_path / "r" / "campaign.md").exists()
