"""`quad-tune compare` (groundstation.tuning.compare, issue 14): the issue's table reproduced,
the convergence claim measured, and every controller tuned and evaluated the same way."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from fc.core.config import configs_from_params
from fc.core.control import N_OUT, O_ERR
from fc.core.controllers import CONTROLLERS, controller_named
from groundstation.report.table3 import PAPER_TABLE3
from groundstation.tuning import claims, compare
from groundstation.tuning.cli import main
from groundstation.tuning.metrics import M_DIVERGED, N_METRICS
from groundstation.tuning.rollout import N_TRACE, TR_OUT, TR_T, RunResult
from missions import read_parm


@pytest.fixture(scope="module")
def issue() -> dict[str, object]:
    return claims.reproduce_issue_table()


def test_the_issue_table_is_reproduced(issue: dict[str, object]) -> None:
    rows = issue["rows"]
    assert isinstance(rows, dict)
    expect = {  # issue 14's table: residual x/y/z (m), ISE x/y/z, control TV, F
        "Table II PSO, sign": ((0.120, 0.161, 0.067), (0.630, 2.434, 1.811), 115250, 4.890),
        "Table II PSO, sat phi 0.05": ((0.120, 0.161, 0.067), (0.630, 2.434, 1.811), 2730,
                                       4.891),
        "tuned-pso, sign": ((0.051, 0.049, 0.036), (0.425, 1.591, 1.332), 1749740, 3.426),
    }
    for label, (res, ise, tv, f) in expect.items():
        r = rows[label]
        assert not r["diverged"]
        assert r["residual_m"] == pytest.approx(res, abs=6e-4)
        assert r["ise"] == pytest.approx(ise, abs=6e-4)
        assert r["tv_radps"] == pytest.approx(tv, rel=1e-3)
        assert r["F"] == pytest.approx(f, abs=6e-4)
    assert "Table II PSO, adaptive" in rows
    md = claims.issue_table_markdown(issue)
    assert md.count("\n") == 1 + len(rows)
    assert "115,250" in md


def test_the_two_second_claim_fails_for_the_paper_gains(issue: dict[str, object]) -> None:
    rows = issue["rows"]
    assert isinstance(rows, dict)
    for label in ("Table II PSO, sign", "Table II PSO, sat phi 0.05", "tuned-pso, sign"):
        r = rows[label]
        assert r["claim_holds"] is False
        # A residual error of centimetres: x and y are never inside 1 cm for good.
        assert r["converged_s"]["x"] > claims.CLAIM_S


def _result(err_x: np.ndarray, dt: float = 0.01, diverged: bool = False) -> RunResult:
    tr = np.zeros((err_x.size, N_TRACE))
    tr[:, TR_T] = np.arange(err_x.size) * dt
    tr[:, TR_OUT + O_ERR + 3] = err_x
    m = np.zeros(N_METRICS)
    m[M_DIVERGED] = 1.0 if diverged else 0.0
    assert TR_OUT + N_OUT == N_TRACE
    return RunResult(m, tr)


def test_convergence_time_is_the_end_of_the_last_tick_outside_the_band() -> None:
    e = np.concatenate([np.linspace(1.0, 0.0, 100), np.zeros(100)])  # inside from 0.99 m ...
    tc = claims.convergence_times(_result(e))
    last = int(np.nonzero(e >= claims.CONVERGED_M)[0][-1])
    assert tc[3] == pytest.approx((last + 1) * 0.01)
    assert tc[4] == 0.0  # never outside
    e2 = e.copy()
    e2[150] = 0.02  # a late excursion resets it
    assert claims.convergence_times(_result(e2))[3] == pytest.approx(1.51)
    e3 = np.full(50, 0.5)
    assert math.isinf(claims.convergence_times(_result(e3))[3])
    assert math.isinf(claims.convergence_times(_result(e, diverged=True))[3])


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_the_search_box_is_the_controllers_own(name: str) -> None:
    spec = controller_named(name)
    box, log = compare.search_box(spec)
    assert box.lo.shape == (len(spec.slots),)
    g_lo = compare.to_gains(spec, log, box.lo[None, :])[0]
    g_hi = compare.to_gains(spec, log, box.hi[None, :])[0]
    for j, slot in enumerate(spec.slots):
        b = spec.boxes[slot]
        assert b is not None
        assert g_lo[slot] == pytest.approx(b.lo) and g_hi[slot] == pytest.approx(b.hi)
        assert log[j] == b.log
    unused = [i for i in range(18) if i not in spec.slots]
    assert np.all(g_hi[unused] == 0.0)


def test_vehicle_params_select_the_controller() -> None:
    for name in CONTROLLERS:
        assert configs_from_params(compare.vehicle_params(name)).ctrl.kind == name


@pytest.mark.parametrize("kw", [{"population": 2}, {"iterations": 0}, {"seeds": 0}])
def test_a_bad_budget_is_refused(kw: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="budget"):
        compare.Budget(**kw)


def test_significance_separates_what_differs() -> None:
    low, high = [1.0, 1.1, 1.2, 1.3, 1.4], [5.0, 5.5, 6.0, 6.5, 7.0]
    assert compare.significance(low, high)["p"] < 0.01
    assert compare.significance(low, list(low))["p"] > 0.5
    assert compare.significance([1.0], high)["p"] is None


def test_stats_keep_a_diverged_run_and_skip_undefined_ones() -> None:
    s = compare._stats([1.0, 2.0, math.inf, math.nan, 3.0, math.inf])
    assert s["n"] == 5 and s["median"] == 3.0 and math.isinf(s["q3"]) and s["q1"] == 2.0
    assert math.isinf(s["iqr"])
    assert compare._stats([math.nan])["n"] == 0


def test_compare_end_to_end_small(tmp_path: Path) -> None:
    budget = compare.Budget(population=4, iterations=2, seeds=2)
    doc = compare.run_compare(["smc", "pid"], budget, ("hover:off",), 1, tmp_path,
                              Console(quiet=True), figures=False)
    assert len(doc["runs"]) == 2 * 2 * 2
    for r in doc["runs"]:
        assert r["n_evaluations"] == budget.evaluations
        assert set(r["eval"]) == {*compare.EVAL_CASES, f"{compare.ROBUST_CASE} robust x1"}
        parm = read_parm(tmp_path / f"{r['controller']}-{r['algorithm']}-seed{r['seed']}.parm")
        vc = configs_from_params(parm)
        assert vc.ctrl.kind == r["controller"]
        assert np.allclose(vc.gains, r["gains18"])
    tests = doc["summary"]["tests"]
    assert set(tests) == {"PSO-SMC vs PSO-PID", "CS-SMC vs CS-PID"}
    assert json.loads((tmp_path / "compare.json").read_text())["budget"]["seeds"] == 2
    md = (tmp_path / "compare.md").read_text()
    assert "PSO-SMC" in md and "Mann-Whitney" in md
    for key, row in PAPER_TABLE3.items():  # every row of the paper's table, as printed
        assert f"| {key} (paper) | " + " | ".join(f"{v:.4f}" for v in row.ise_row()) in md
    # Seeded: the same command gives the same tuned sets.
    again = compare.tune("smc", "pso", 0, budget, ("hover:off",))
    first = next(r for r in doc["runs"] if (r["controller"], r["algorithm"], r["seed"])
                 == ("smc", "pso", 0))
    assert again["gains18"] == first["gains18"] and again["best_F"] == first["best_F"]


def test_the_hover_table_prints_the_papers_own_rows_beside_ours() -> None:
    """Table III is declared once (report.table3); a hover table shows the paper's own
    controllers (not the PID rows it cites), each line from that declaration."""
    import io

    from groundstation.report.table3 import PAPER_OWN_ROWS, table3

    assert list(PAPER_OWN_ROWS) == ["PSO-SMC", "CS-SMC"]
    assert {k for k, r in PAPER_TABLE3.items() if r.cited} == {"PSO-PID [26]", "CS-PID [26]"}
    row = np.zeros(N_METRICS)
    out = io.StringIO()
    table3({"ours": row}, "hover", Console(file=out, width=200))
    text = out.getvalue()
    assert "paper PSO-SMC" in text and "paper CS-SMC" in text and "PID" not in text
    y_line = next(line for line in text.splitlines() if line.startswith("│ y "))
    assert "2.3509" in y_line and "2.8501" in y_line  # Table III's ISE of y
    rms = [line for line in text.splitlines() if "RMS" in line][4]  # y's
    assert f"{math.sqrt(2.3509):.4f}" in rms
    out = io.StringIO()
    table3({"ours": row}, "circle_land", Console(file=out, width=200))
    assert "paper" not in out.getvalue()


@pytest.mark.parametrize(("argv", "word"), [
    (["compare", "--controllers", "lqr"], "lqr"),
    (["compare", "--robust", "-1"], "--robust"),
    (["compare", "--seeds", "0"], "seeds"),
])
def test_bad_input_is_refused_naming_it(argv: list[str], word: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert word in capsys.readouterr().err


def test_the_cli_prints_the_issue_table(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    js = tmp_path / "issue.json"
    assert main(["compare", "--reproduce-issue-table", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "Table II PSO, sign" in out and "holds for" in out
    assert json.loads(js.read_text())["claim_s"] == claims.CLAIM_S
