"""Faults on the plant link (issue 7): packet loss, delay, reordering and duplication
injected by a UDP proxy between the FC and the plant; the lockstep flight still completes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common import link as ml
from groundstation import procs
from groundstation.mavclient import MavClient
from groundstation.sitl_cli import _fly_mission, wait_armable
from groundstation.sitl_report import read_flight_log
from missions import mission_path
from tests.udp_proxy import FaultProxy, Faults

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]


def fly_through(tmp: Path, faults: Faults) -> tuple[Path, FaultProxy]:
    plant = procs.start("plant", ["sim_plant", "--port", "0", "--unpaced"], tmp)
    proxy = FaultProxy(("127.0.0.1", int(plant.ready["port"])), faults).start()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    fc = None
    try:
        fc = procs.start("fc", ["fc", "--plant", f"127.0.0.1:{proxy.port}", "--gcs-target",
                                f"127.0.0.1:{gcs.port}", "--api-target", "none", "--listen",
                                "none", "--state-dir", str(tmp / "fc")], tmp)
        c = MavClient(gcs)
        c.wait_heartbeat(30)
        wait_armable(c)
        _fly_mission(c, mission_path("circle_land"), 150.0)
        return Path(fc.ready["log"]), proxy
    finally:
        if fc is not None:
            fc.stop()
        proxy.stop()
        plant.stop()
        gcs.close()


@pytest.mark.parametrize("faults", [
    Faults(loss=0.01, seed=1),
    Faults(loss=0.10, seed=2),
    Faults(dup=0.05, delay_s=0.0002, jitter_s=0.002, seed=3),  # duplicated and reordered
], ids=["loss-1pct", "loss-10pct", "dup-reorder"])
def test_lockstep_flight_completes_through_a_faulty_plant_link(tmp_path: Path,
                                                                faults: Faults) -> None:
    log_path, proxy = fly_through(tmp_path, faults)
    assert proxy.counts.dropped + proxy.counts.duplicated + proxy.counts.delayed > 50
    log = read_flight_log(log_path)
    t = log.t_s
    assert np.all(np.diff(t) > 0), "sim time went backwards in the FC's log"
    assert np.allclose(np.diff(t), 0.002, atol=1e-9), "a tick was skipped or doubled"
    start = log.first_tick(4, 4)
    armed = log.column("armed")[:, 0] > 0.5
    assert start is not None and not armed[-1]  # flown and disarmed after the landing
    x, ref = log.column("x")[armed], log.column("ref")[armed]
    assert np.linalg.norm(x[:, 3:6] - ref[:, 0:3], axis=1).max() < 0.05
