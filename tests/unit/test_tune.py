"""`quad-tune run` on the quadrotor: small swarms, short budgets, real properties."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from groundstation.tuning.cli import build_parser
from groundstation.tuning.fitness import BatchFitness, Case, FitnessSpec, sample_variations
from groundstation.tuning.metrics import M_DIVERGED, M_F, M_TV
from groundstation.tuning.optim import Box, make_optimizer, minimize
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import evaluate_batch
from missions import PAPER_CS, PAPER_PSO, Loop, read_gains

pytestmark = pytest.mark.timeout(180)

SMALL = ["--particles", "20", "--iterations", "3", "--no-progress"]


def tune(tmp: Path, *extra: str, name: str = "t.parm") -> tuple[int, dict, Path]:
    out = tmp / name
    args = build_parser().parse_args(["run", *SMALL, *extra, "-o", str(out)])
    rc = args.func(args, Console(quiet=True))
    return rc, json.loads(out.with_suffix(".json").read_text()), out


@pytest.mark.parametrize("bounds", ["paper", "wide-log", "log"])
def test_run_writes_parm_whose_recomputed_f_is_the_recorded_best(tmp_path: Path,
                                                                 bounds: str) -> None:
    rc, doc, out = tune(tmp_path, "--algo", "pso", "--bounds", bounds, "--seed", "1")
    assert rc == 0 and not doc["interrupted"]
    gains = read_gains(out)
    row = evaluate_batch(scenario_named("hover"), gains.as_array()[None, :])[0]
    assert row[M_F] == doc["best_F"]
    assert doc["best_F"] == min(doc["history"]["best_F"])
    assert doc["history"]["evaluations"] == [20, 40, 60]
    assert doc["n_evaluations"] == 60
    lo, hi = {"paper": (0.0, 50.0), "wide-log": (1e-3, 1e3), "log": (1e-5, 1e3)}[bounds]
    g = gains.as_array()
    assert np.all(g >= lo) and np.all(g <= hi)
    assert {"numpy", "numba", "python"} <= set(doc["versions"])


def test_same_seed_bit_identical_different_seed_differs(tmp_path: Path) -> None:
    for algo in ("pso", "cs"):
        _, a, pa = tune(tmp_path, "--algo", algo, "--bounds", "wide-log", "--seed", "5",
                        name=f"a-{algo}.parm")
        _, b, pb = tune(tmp_path, "--algo", algo, "--bounds", "wide-log", "--seed", "5",
                        name=f"b-{algo}.parm")
        _, c, _ = tune(tmp_path, "--algo", algo, "--bounds", "wide-log", "--seed", "6",
                       name=f"c-{algo}.parm")
        assert a["best_F"] == b["best_F"] and a["history"] == b["history"]
        assert a["best_gains"] == b["best_gains"]
        assert pa.read_text().splitlines()[2:] == pb.read_text().splitlines()[2:]
        assert a["best_gains"] != c["best_gains"]


def test_divergent_candidates_get_the_graded_penalty_not_nan() -> None:
    fit = BatchFitness(FitnessSpec())
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 50, (40, 12))  # almost all of [0, 50]^12 is unstable
    m = fit.metrics(x)[0, 0]
    f = fit(x)
    assert np.all(np.isfinite(f))
    div = m[:, M_DIVERGED] > 0.5
    assert div.sum() >= 30
    assert np.all((f[div] >= 1000.0) & (f[div] <= 2000.0 + 100.0))
    assert len(np.unique(np.round(f[div], 6))) > 5  # graded: not one flat value
    assert fit(PAPER_PSO.as_array())[0] < 10.0
    assert fit(PAPER_CS.as_array())[0] > 1000.0  # the CS gains of Table II diverge here


def test_several_cases_tv_weight_and_robust_worst_case() -> None:
    g = np.stack([PAPER_PSO.as_array(), PAPER_PSO.as_array() * 1.1])
    cases = (Case("hover"), Case("circle_land", "paper"))
    base = BatchFitness(FitnessSpec(cases=cases))
    m = base.metrics(g)
    assert m.shape[:3] == (2, 1, 2)
    assert np.array_equal(base(g), m[0, 0, :, M_F] + m[1, 0, :, M_F])
    w = 1e-5
    tv = BatchFitness(FitnessSpec(cases=cases, tv_weight=w))
    assert np.allclose(tv(g), base(g) + w * (m[0, 0, :, M_TV] + m[1, 0, :, M_TV]), rtol=0,
                       atol=1e-12)
    var = sample_variations(np.random.default_rng(0), 3)
    mean = BatchFitness(FitnessSpec(cases=cases, variations=var, aggregate="mean"))
    worst = BatchFitness(FitnessSpec(cases=cases, variations=var, aggregate="worst"))
    mm = mean.metrics(g)
    assert mm.shape[:3] == (2, 3, 2)
    per_var = mm[..., M_F].sum(axis=0)
    assert np.array_equal(worst(g), per_var.max(axis=0))
    assert np.allclose(mean(g), per_var.mean(axis=0))
    assert np.all(worst(g) >= mean(g))
    # The variations differ from the nominal plant and from each other.
    assert len({(v.mass, v.inertia, v.amplitude) for v in var}) == 3
    assert all(0.8 <= v.mass <= 1.2 and 0.8 <= v.inertia <= 1.2 for v in var)
    assert np.all(worst.disturbance_bound() == pytest.approx(max(v.amplitude for v in var)))


def test_robust_cli_reports_k_against_delta(tmp_path: Path) -> None:
    rc, doc, _ = tune(tmp_path, "--algo", "cs", "--bounds", "wide-log", "--disturbance",
                      "paper", "--robust", "2", "--robust-agg", "worst", "--particles", "6")
    assert rc == 0
    assert len(doc["fitness"]["variations"]) == 2
    kd = doc["k_vs_delta"]
    assert set(kd) == {"roll", "pitch", "yaw", "x", "y", "z"}
    assert all(v["delta"] > 0 and v["k_ge_delta"] == (v["k"] >= v["delta"]) for v in kd.values())


def test_ctrl_c_writes_the_best_so_far_and_marks_the_record(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    calls = {"n": 0}
    real = BatchFitness.__call__

    def interrupted(self, x):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, x)

    monkeypatch.setattr(BatchFitness, "__call__", interrupted)
    out = tmp_path / "i.parm"
    args = build_parser().parse_args(["run", "--algo", "pso", "--particles", "10",
                                      "--iterations", "50", "--bounds", "wide-log",
                                      "--no-progress", "-o", str(out)])
    rc = args.func(args, Console(quiet=True))
    doc = json.loads(out.with_suffix(".json").read_text())
    assert rc == 130 and doc["interrupted"] is True
    assert doc["n_evaluations"] == 20
    assert read_gains(out).as_array().shape == (12,)
    assert "INTERRUPTED" in out.read_text()


def test_plot_of_best_f_against_evaluations(tmp_path: Path) -> None:
    png = tmp_path / "conv.png"
    rc, _, _ = tune(tmp_path, "--algo", "pso", "--plot", str(png))
    assert rc == 0 and png.stat().st_size > 1000


def test_bad_output_suffix_is_refused(tmp_path: Path) -> None:
    from groundstation.tuning.cli import main

    assert main(["run", "--algo", "pso", *SMALL, "-o", str(tmp_path / "x.txt")]) == 2


def test_dask_without_the_cluster_extra_says_which_extra_to_install(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from groundstation.tuning.cli import main

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    out = tmp_path / "x.parm"
    assert main(["run", "--algo", "pso", *SMALL, "--dask", "tcp://127.0.0.1:8786",
                 "-o", str(out)]) == 2
    assert "pip install -e '.[cluster]'" in capsys.readouterr().err
    assert not out.exists()


def test_optimizer_on_the_quadrotor_fitness_is_the_same_code() -> None:
    fit = BatchFitness(FitnessSpec(log10=True))
    opt = make_optimizer("pso", Box.uniform(-3, 3, 12), np.random.default_rng(2), 12)
    r = minimize(opt, fit, 3)
    assert r.f == opt.best_f and r.n_evals == 36 and np.isfinite(r.f)


@pytest.mark.process  # the cluster's workers are child processes
def test_dask_localcluster_result_equals_local(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address="127.0.0.1:0")
    try:
        with distributed.Client(cluster, timeout=60) as client:
            g = np.stack([PAPER_PSO.as_array(), PAPER_CS.as_array()] * 3)
            spec = FitnessSpec(cases=(Case("hover"), Case("circle_land", "paper")),
                               variations=sample_variations(np.random.default_rng(0), 2))
            remote = BatchFitness(spec, client=client, n_chunks=3).metrics(g)
            local = BatchFitness(spec).metrics(g)
            assert np.array_equal(remote, local, equal_nan=True)
            addr = cluster.scheduler_address
            assert addr.startswith("tcp://127.0.0.1:")
            _, rd, _ = tune(tmp_path, "--algo", "pso", "--bounds", "wide-log", "--seed", "3",
                            "--dask", addr, name="remote.parm")
        _, ld, _ = tune(tmp_path, "--algo", "pso", "--bounds", "wide-log", "--seed", "3",
                        name="local.parm")
        assert rd["best_F"] == ld["best_F"] and rd["history"] == ld["history"]
        assert rd["best_gains"] == ld["best_gains"] and rd["dask"] == addr
    finally:
        cluster.close()


def test_also_adds_flights_and_reflect_mode_is_recorded(tmp_path: Path) -> None:
    rc, doc, out = tune(tmp_path, "--algo", "cs", "--bounds", "wide-log", "--bound-mode",
                        "reflect", "--also", "circle_land:paper", "--particles", "6")
    assert rc == 0
    assert doc["fitness"]["cases"] == ["hover:off", "circle_land:paper"]
    assert doc["settings"]["bound_mode"] == "reflect"
    fit = BatchFitness(FitnessSpec(cases=(Case("hover"), Case.parse("circle_land:paper"))))
    assert fit(read_gains(out).as_array())[0] == doc["best_F"]


def _eval(tmp: Path, parm: Path, *extra: str) -> tuple[dict, str]:
    js = tmp / f"{parm.stem}-{len(extra)}.json"
    args = build_parser().parse_args(["eval", "--gains", str(parm), "--scenario", "hover",
                                      "--json", str(js), *extra])
    buf = io.StringIO()
    assert args.func(args, Console(file=buf, width=200)) == 0
    return json.loads(js.read_text())["runs"][parm.stem], buf.getvalue()


def test_eval_flies_every_parameter_of_the_file_and_options_override_it(tmp_path: Path) -> None:
    """A `.parm` with SMC_SW_MODE 1 and a rotor limit flies as the FC would read it (not
    "checked, then ignored"); a command-line option overrides one parameter, and says so."""
    from fc.core.config import configs_from_params
    from groundstation.tuning.sim import simulate
    from missions import write_parm

    sat = tmp_path / "sat.parm"
    write_parm(sat, {**PAPER_PSO.to_params(), "SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.2,
                     "MOT_OMEGA_MAX": 350.0})
    plain = tmp_path / "plain.parm"
    write_parm(plain, PAPER_PSO.to_params())
    run, text = _eval(tmp_path, sat)
    vc = configs_from_params(Loop.PAPER.applied({
        **PAPER_PSO.to_params(), "SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.2, "MOT_OMEGA_MAX": 350.0}))
    want = simulate(scenario_named("hover"), vc.gains, vc.ctrl, vc.plant).metrics
    assert run["metrics"]["F"] == want[M_F]
    assert run["params"]["SMC_SW_MODE"] == 1.0 and run["params"]["MOT_OMEGA_MAX"] == 350.0
    assert "SMC_SW_MODE 1 (sat.parm)" in text and "MOT_OMEGA_MAX 350 (sat.parm)" in text
    default, _ = _eval(tmp_path, plain)
    assert default["metrics"]["F"] != run["metrics"]["F"]
    # The plain file with the same three overrides on the command line flies the same.
    over, text = _eval(tmp_path, plain, "--switching", "sat", "--bl-phi", "0.2",
                       "--omega-max", "350")
    assert over["metrics"]["F"] == run["metrics"]["F"]
    assert "SMC_SW_MODE 1 (--switching)" in text and "MOT_OMEGA_MAX 350 (--omega-max)" in text
    # And an override undoes the file's value.
    back, _ = _eval(tmp_path, sat, "--switching", "sign", "--omega-max", "400")
    assert back["metrics"]["F"] != run["metrics"]["F"]


def test_switching_and_disturbance_options_take_the_declared_choices() -> None:
    """--switching offers SMC_SW_MODE's choices and sets its value; --disturbance offers the
    disturbance kinds; the help names each switching value."""
    import argparse

    from common.parameters import SwitchingMode
    from groundstation.tuning.options import add_model_options, overrides
    from sim_plant.params import DISTURBANCE_KINDS

    p = argparse.ArgumentParser()
    add_model_options(p)
    for mode in SwitchingMode:
        args = p.parse_args(["--switching", mode.name.lower()])
        assert overrides(args) == {"SMC_SW_MODE": float(mode)}
    assert "(SMC_SW_MODE 0 sign, 1 sat, 2 tanh)" in " ".join(p.format_help().split())
    for kind in DISTURBANCE_KINDS:
        assert p.parse_args(["--disturbance", kind]).disturbance == kind
    with pytest.raises(SystemExit):
        p.parse_args(["--switching", "step"])


def test_disturbance_named_takes_every_kind_and_none_and_refuses_others() -> None:
    from groundstation.tuning.scenarios import disturbance_named
    from sim_plant.params import DISTURBANCE_KINDS

    assert [disturbance_named(k).kind for k in DISTURBANCE_KINDS] == list(DISTURBANCE_KINDS)
    assert disturbance_named("none").kind == "off"
    with pytest.raises(ValueError, match="'gust': expected off, paper or constant"):
        disturbance_named("gust")


def test_run_flies_the_base_file_and_writes_its_parameters_beside_the_gains(
        tmp_path: Path) -> None:
    from missions import read_parm, write_parm

    base = tmp_path / "base.parm"
    write_parm(base, {"SMC_SW_MODE": 2.0, "SMC_BL_PHI": 0.1, "MOT_OMEGA_MAX": 380.0})
    rc, doc, out = tune(tmp_path, "--algo", "pso", "--seed", "1", "--base", str(base))
    assert rc == 0
    assert doc["controller"]["switching"] == "tanh" and doc["controller"]["bl_phi"] == 0.1
    assert doc["controller"]["omega_max_radps"] == 380.0
    written = read_parm(out)
    assert written["SMC_SW_MODE"] == 2.0 and written["MOT_OMEGA_MAX"] == 380.0
    # The written file flies (offline) to the recorded best F: it carries what it was tuned with.
    run, _ = _eval(tmp_path, out)
    assert run["metrics"]["F"] == doc["best_F"]


def test_quad_tune_run_is_imported_plainly() -> None:
    import ast
    import inspect

    from groundstation.tuning import cli

    tree = ast.parse(inspect.getsource(cli))
    handlers = [ast.unparse(h.type) for n in ast.walk(tree) if isinstance(n, ast.Try)
                for h in n.handlers if h.type is not None]
    assert not any("ImportError" in h for h in handlers), handlers
    assert "run" in build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]


def _tune_console(tmp: Path, *argv: str) -> tuple[int, dict, str]:
    out = tmp / "t.parm"
    args = build_parser().parse_args(["run", *argv, "--no-progress", "-o", str(out)])
    console = Console(file=io.StringIO(), width=200, soft_wrap=True)
    rc = args.func(args, console)
    return rc, json.loads(out.with_suffix(".json").read_text()), console.file.getvalue()


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_a_default_run_beats_the_shipped_gains(tmp_path: Path, seed: int) -> None:
    # Issue 15: `quad-tune run --algo pso --scenario hover --seed S` with every other option
    # at its default must beat Table II's PSO gains on its own fitness.
    rc, doc, text = _tune_console(tmp_path, "--algo", "pso", "--scenario", "hover",
                                  "--seed", str(seed))
    shipped = evaluate_batch(scenario_named("hover"), PAPER_PSO.as_array()[None, :])[0]
    assert rc == 0
    assert doc["settings"]["bounds"] == "log"
    assert doc["shipped_F"] == shipped[M_F]
    assert doc["best_F"] < doc["shipped_F"]
    assert f"shipped Table II PSO gains on the same fitness: F = {shipped[M_F]:.6g}" in text
    assert "WARNING" not in text


def test_a_run_worse_than_the_shipped_gains_says_so(tmp_path: Path) -> None:
    rc, doc, text = _tune_console(tmp_path, "--algo", "pso", "--bounds", "paper",
                                  "--particles", "3", "--iterations", "1", "--seed", "7")
    assert rc == 0
    assert doc["best_F"] > doc["shipped_F"]  # three random draws in [0, 50]^12
    assert "WARNING: " in text
    assert ("not better than the shipped Table II PSO gains" in text
            or "diverged" in text)
