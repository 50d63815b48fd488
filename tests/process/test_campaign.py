"""`quad-sitl campaign` (issue 23, item 5): the same seeds flown on this machine and on a real
Dask cluster (a `dask scheduler` and two `dask worker` processes on 127.0.0.1, each flight
its own plant and FC processes) give the same table, and so do two flights at a time on
the EKF: a lockstep flight is the same bit for bit wherever and beside whatever it flies."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from groundstation.sitl import launcher, runner
from tests.process.test_mavsdk import free_port

pytestmark = [pytest.mark.timeout(300), pytest.mark.usefixtures("kernels_warm")]
ROOT = Path(__file__).resolve().parents[2]
GAINS = str(ROOT / "missions/gains/paper-pso.parm")
DASK = Path(sys.executable).with_name("dask")
CLUSTER_UP_S = 60.0


def _flights(report: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    doc = json.loads((report / "campaign.json").read_text())
    rows = [{k: v for k, v in f.items() if k != "wall_s"} for f in doc["flights"]]
    return rows, doc["summary"]


def _campaign(report: Path, *extra: str) -> int:
    return launcher.main(["campaign", "circle_land", "--gains", GAINS, "--seeds", "0-2",
                          "--turbulence", "light", "--report", str(report), *extra])


def _cluster(tmp: Path) -> tuple[str, list[runner.Child]]:
    """A scheduler and two single-threaded workers, up and registered; by their PIDs."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    children = [runner.spawn("dask-scheduler", ["scheduler", "--host", "127.0.0.1", "--port",
                                                str(port), "--no-dashboard"], script=DASK,
                             stderr_path=tmp / "scheduler.stderr")]
    try:
        for i in (1, 2):
            children.append(runner.spawn(
                f"dask-worker{i}", ["worker", address, "--nthreads", "1", "--host",
                                    "127.0.0.1", "--no-dashboard", "--memory-limit", "4GB"],
                script=DASK, stderr_path=tmp / f"worker{i}.stderr"))
        with Client(address, timeout=CLUSTER_UP_S) as client:  # type: ignore[no-untyped-call]
            client.wait_for_workers(2, timeout=CLUSTER_UP_S)
    except BaseException:
        runner.stop_all(children)
        raise
    return address, children


def test_the_same_table_locally_and_on_a_dask_cluster(tmp_path: Path) -> None:
    local, remote = tmp_path / "local", tmp_path / "dask"
    assert _campaign(local) == 0
    address, children = _cluster(tmp_path)
    try:
        assert _campaign(remote, "--dask", address) == 0
    finally:
        runner.stop_all(children)
    local_rows, local_summary = _flights(local)
    remote_rows, remote_summary = _flights(remote)
    assert [r["seed"] for r in local_rows] == [0, 1, 2]
    assert remote_rows == local_rows and remote_summary == local_summary
    assert (local / "campaign.md").read_text() == (remote / "campaign.md").read_text()
    for row in local_rows:  # flown, scored, met by the offline run, within the envelope
        assert row["failed"] is None and row["diverged"] is None and not row["alerts"]
        assert row["offline_diff_pct"] < 5.0 and 0.0 < row["max_tilt_deg"] < 30.0
    # The seeds are different flights (the turbulence differs), the worst one is plotted.
    assert len({r["ise_x"] for r in local_rows}) == 3
    worst = max(local_rows, key=lambda r: r["F"])["seed"]
    assert (local / f"worst-seed-{worst}.png").stat().st_size > 0
    assert (remote / f"worst-seed-{worst}.png").stat().st_size > 0
    # The local flights' logs and state stay in the report; a worker's scratch dir does not.
    assert list((local / "flights").glob("seed-*/sitl/vehicle1/logs/*.tlog"))
    assert not (remote / "flights").exists()


def test_two_jobs_side_by_side_fly_the_same_flights_on_the_ekf(tmp_path: Path) -> None:
    """On px4-gazebo sensors and the EKF too: the scenario starts at the plant's hold, the
    same tick every time, however loaded the machine (two flights at once here)."""
    one, two = tmp_path / "one", tmp_path / "two"
    ekf = ("--sensors", "px4-gazebo")
    assert _campaign(one, *ekf) == 0
    assert _campaign(two, *ekf, "--jobs", "2") == 0
    assert _flights(one) == _flights(two)
    assert {f["seed"] for f in _flights(one)[0]} == {0, 1, 2}
