"""How a lockstep plant and FC wait for each other (groundstation.sitl.launcher.lockstep_wait):
polling on a CPU each, or sleeping on one shared CPU. That the choice does not change a
flight is in tests/process/test_sitl.py; what it is worth in speed, in bench/RESULTS.md."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from common.errors import QuadError
from fc.process import parse_args as fc_args
from groundstation.sitl.launcher import SIDE_BY_SIDE_ENV, SPIN_US, Sitl, lockstep_wait
from sim_plant.plant import parse_args as plant_args
from tests.sitl_helpers import Vehicle

CPUS = len(os.sched_getaffinity(0))


def test_auto_spins_only_unpaced_with_two_cpus_per_vehicle(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(SIDE_BY_SIDE_ENV, raising=False)  # this SITL alone on the machine
    assert lockstep_wait("auto", ["--unpaced"], 1) == ("spin" if CPUS >= 2 else "block")
    assert lockstep_wait("auto", ["--unpaced"], CPUS) == "block"  # fewer than 2 a vehicle
    assert lockstep_wait("auto", ["--speed", "1.0"], 1) == "block"  # paced: mostly asleep
    assert lockstep_wait("block", ["--unpaced"], CPUS) == "block"
    assert lockstep_wait("spin", ["--realtime"], CPUS) == "block"  # no lockstep to wait in
    with pytest.raises(QuadError, match="lockstep wait 'poll'"):
        lockstep_wait("poll", ["--unpaced"], 1)
    # Asked for without two CPUs a vehicle: refused, not two pollers on one CPU.
    with pytest.raises(QuadError, match=f"need {2 * CPUS} CPUs"):
        lockstep_wait("spin", ["--unpaced"], CPUS)
    if CPUS >= 2:
        assert lockstep_wait("spin", ["--speed", "1.0"], 1) == "spin"  # asked for


@pytest.mark.parametrize("parse", [fc_args, plant_args])
@pytest.mark.parametrize("bad", ["-1", "10001", "nan"])
def test_spin_budget_out_of_range_is_refused(parse, bad: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(["--spin-us", bad])
    assert exc.value.code == 2
    assert "--spin-us" in capsys.readouterr().err


def _cpus(pid: int) -> set[int]:
    return os.sched_getaffinity(pid)


def _cmdline(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")


@pytest.mark.timeout(120)
@pytest.mark.fresh_processes  # reads the children's command lines
@pytest.mark.skipif(CPUS < 2, reason="placement on a CPU each needs two CPUs")
def test_spin_puts_plant_and_fc_on_a_cpu_each_and_block_on_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(SIDE_BY_SIDE_ENV, raising=False)  # this SITL alone on the machine
    with Vehicle(tmp_path / "spin", wait="spin") as veh:
        plant, fc = veh.v["plant"].pid, veh.v["fc"].pid
        assert len(_cpus(plant)) == 1 and len(_cpus(fc)) == 1 and _cpus(plant) != _cpus(fc)
        for pid in (plant, fc):
            args = _cmdline(pid)
            assert args[args.index("--spin-us") + 1] == str(SPIN_US)
    with Vehicle(tmp_path / "block", wait="block") as veh:
        plant, fc = veh.v["plant"].pid, veh.v["fc"].pid
        assert len(_cpus(plant)) == 1 and _cpus(plant) == _cpus(fc)
        assert "--spin-us" not in _cmdline(plant) + _cmdline(fc)
        assert "sim_plant" in _cmdline(plant) and "fc" in _cmdline(fc)  # theirs, read


def test_beside_other_sitls_auto_blocks_and_a_blocking_pair_is_not_pinned(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(SIDE_BY_SIDE_ENV, "1")
    assert lockstep_wait("auto", ["--unpaced"], 1) == "block"
    assert lockstep_wait("spin", ["--unpaced"], 1) == "spin"  # asked for by name: kept
    assert not Sitl(tmp_path, ["--unpaced"]).pin_cpus
    assert Sitl(tmp_path, ["--unpaced"], wait="spin").pin_cpus == (CPUS >= 2)
    monkeypatch.setenv(SIDE_BY_SIDE_ENV, "0")
    assert Sitl(tmp_path, ["--unpaced"], wait="block").pin_cpus
