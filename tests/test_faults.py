"""Faults on the plant link (issue 7): packet loss, delay, reordering and duplication
injected by a UDP proxy between the FC and the plant; the lockstep flight still completes."""

from __future__ import annotations

import os
import signal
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
    err = float(np.linalg.norm(x[:, 3:6] - ref[:, 0:3], axis=1).max())
    assert err < 0.05
    from tests.figures import record

    record("plant_link_faults", faults=vars(faults), proxy=vars(proxy.counts),
           outcome="completed", max_tracking_error_m=round(err, 4), ticks=int(t.size))


def test_fc_killed_and_restarted_comes_back_disarmed_with_everything_kept(tmp_path: Path) -> None:
    from missions import read_mission_file
    from tests.sitl_helpers import TUNED, Vehicle, quad_gcs

    with Vehicle(tmp_path, paused=False) as veh:
        c = veh.client
        assert quad_gcs("--connect", veh.listen, "params", "load", str(TUNED)).returncode == 0
        assert quad_gcs("--connect", veh.listen, "mission", "upload",
                        str(mission_path("circle_land"))).returncode == 0
        c.arm()
        c.takeoff(2.0)
        seen = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.0, 30,
                          "climb through 1 m")
        fc = veh.v["fc"]
        os.kill(fc.pid, signal.SIGKILL)
        fc.proc.wait(5)
        old_log = read_flight_log(veh.v["log"])
        lost_s = seen.time_boot_ms * 1e-3 - old_log.t_s[-1]
        assert lost_s < 1.0  # at most a second lost
        from tests.figures import record

        record("fc_killed", log_lost_s=round(float(lost_s), 3), outcome="restarted disarmed")
        # The same FC again, on the same state directory and plant.
        fc2 = procs.start("fc-restarted", [
            "fc", "--plant", f"127.0.0.1:{veh.v['plant_port']}", "--gcs-target",
            f"127.0.0.1:{veh.gcs.port}", "--api-target", "none", "--listen", "none",
            "--state-dir", str(veh.v["dir"])], tmp_path)
        veh.sitl.children.append(fc2)
        hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 20, "heartbeat of the new FC")
        assert not hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
        wait_armable(c)  # the plant took the new FC's hello: state flows again
        from missions import read_gains

        for name, value in read_gains(TUNED).to_params().items():
            assert c.param_get(name) == pytest.approx(value, rel=1e-6), name
        down = c.mission_download()
        assert len(down) == len(read_mission_file(mission_path("circle_land"))[0])


def test_plant_killed_and_restarted_on_its_port_is_taken_back(tmp_path: Path) -> None:
    from tests.sitl_helpers import Vehicle

    with Vehicle(tmp_path, paused=False) as veh:
        c = veh.client
        c.arm()
        plant = veh.v["plant"]
        plant.proc.kill()
        plant.proc.wait(5)
        c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Plant link lost" in m.text, 5,
                   "plant lost")
        new = procs.start("plant-restarted", ["sim_plant", "--port", str(veh.v["plant_port"]),
                                              "--unpaced"], tmp_path)
        veh.sitl.children.append(new)
        wait_armable(c, 20)  # state from the new plant, whose clock starts again at 0
        c.arm()
        c.takeoff(1.0)
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.5, 30,
                   "climb on the new plant")


# --- the on-board log's disk: full, slow --------------------------------------------------

def wait_text(c: MavClient, needle: str, timeout_s: float) -> str:
    """A STATUSTEXT containing ``needle``, already seen or still to come."""
    for t in c.statustexts:
        if needle in t:
            return t
    return str(c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and needle in m.text,
                          timeout_s, f"STATUSTEXT {needle!r}").text)


def test_a_full_log_disk_is_reported_and_the_flight_completes(tmp_path: Path) -> None:
    from common.errors import MissionRefused, ParamRefused
    from fc.params import ParamRegistry
    from fc.svc_mission import MissionStore
    from missions import read_gains, read_mission_file
    from tests.sitl_helpers import TUNED, Vehicle, quad_gcs

    full = tmp_path / "full.tlog"
    full.symlink_to("/dev/full")  # every write fails with ENOSPC, as on a full disk
    circle = read_mission_file(mission_path("circle_land"))[0]
    with Vehicle(tmp_path, paused=False, fc_args=["--log-file", str(full)]) as veh:
        c = veh.client
        vdir = Path(veh.v["dir"])
        assert quad_gcs("--connect", veh.listen, "params", "load", str(TUNED)).returncode == 0
        text = wait_text(c, "Log: disk full", 10.0)
        assert "logging stopped" in text
        bit = int(ml.MAV_SYS_STATUS_LOGGING)
        ss = c.wait_for(lambda m: m.get_type() == "SYS_STATUS", 5.0, "SYS_STATUS")
        assert ss.onboard_control_sensors_present & bit
        assert not ss.onboard_control_sensors_health & bit
        _fly_mission(c, mission_path("circle_land"), 150.0)  # flown, landed, disarmed
        fc = veh.v["fc"]
        assert fc.proc.poll() is None
        # Now the state directory's disk is full too: changes are refused, nothing is lost.
        (vdir / ".params.json.tmp").symlink_to("/dev/full")
        before = c.param_get("SMC_K_Z")
        with pytest.raises(ParamRefused):
            c.param_set("SMC_K_Z", before * 2.0)
        assert c.param_get("SMC_K_Z") == before
        (vdir / ".mission.json.tmp").symlink_to("/dev/full")
        with pytest.raises(MissionRefused):
            c.mission_upload(read_mission_file(mission_path("hover"))[0])
        assert len(c.mission_download()) == len(circle)
        assert fc.stop() == 0  # a clean exit on SIGTERM
    err = (vdir / "fc1.stderr").read_text()
    summary = next(ln for ln in err.splitlines() if "records written" in ln)
    assert " 0 records written" in summary and "No space left" in summary, summary
    dropped = int(summary.split(" records written, ")[1].split()[0])
    reg = ParamRegistry(vdir / "params.json")
    assert not reg.warnings
    for name, value in read_gains(TUNED).to_params().items():
        assert reg.get(name) == pytest.approx(value, rel=1e-6), name
    assert len(MissionStore(vdir / "mission.json").get()) == len(circle)
    from tests.figures import record

    record("log_disk_full", outcome="completed, reported", log_records_lost=dropped,
           params_mission="intact")
