"""The FC process against real clients (issue 4): arming checks, gains loaded with
`quad-gcs params load` and kept across a restart, bad files and refused parameters that
change nothing, the on-board log (read by pymavlink's mavlogdump.py, at most a second lost
when the FC is killed)."""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from common.errors import CommandRefused
from common.mavlink.modes import OFFBOARD
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner as procs
from groundstation.sitl.compare import read_flight_log, to_trace, trace_metrics
from groundstation.sitl.launcher import _fly_hover
from groundstation.tuning.metrics import M_ISE
from groundstation.tuning.scenarios import hover
from groundstation.tuning.sim import simulate
from missions import Loop, mission_path, read_gains, read_mission_file
from tests.sitl_helpers import PSO, ROOT, TUNED, Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]


def test_arming_refused_when_the_plant_is_silent(tmp_path: Path) -> None:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    silent = ml.UdpLink(bind=("127.0.0.1", 0))  # a port where no plant answers
    fc = procs.start("fc", ["fc", "--plant", f"127.0.0.1:{silent.port}", "--gcs-target",
                            f"127.0.0.1:{gcs.port}", "--api-target", "none", "--listen", "0",
                            "--state-dir", str(tmp_path)], tmp_path)
    try:
        r = quad_gcs("--connect", f"udpout:127.0.0.1:{fc.ready['listen']}", "--timeout", "10",
                     "arm")
        assert r.returncode == 1, r.stdout + r.stderr
        assert "no state from the plant" in r.stderr
    finally:
        fc.stop()
        gcs.close()
        silent.close()


def test_arming_refused_with_a_reason_when_gains_are_invalid(tmp_path: Path) -> None:
    with Vehicle(tmp_path, paused=False) as veh:
        veh.client.param_set("SMC_LAM_ROLL", 0.0)
        with pytest.raises(CommandRefused) as refused:
            veh.client.arm()
        # The reason comes as a STATUSTEXT ahead of the COMMAND_ACK.
        texts = [*veh.client.statustexts, str(refused.value)]
        assert any("Preflight Fail: gains not valid" in t and "SMC_LAM_ROLL" in t
                   for t in texts), texts


def hover_ise(log_path: str) -> np.ndarray:
    log = read_flight_log(log_path)
    start = log.first_tick(*OFFBOARD)
    assert start is not None
    scn = hover()
    trace = to_trace(log, start, int(scn.duration_s * 500))
    return trace_metrics(trace, scn.step, scn.duration_s, 0.002)[M_ISE:M_ISE + 6]


def test_params_load_changes_the_flight_and_a_restart_keeps_it(tmp_path: Path) -> None:
    # The paper's loop, as the offline runs below fly it (their ControllerConfig's defaults).
    with Vehicle(tmp_path / "tuned", params=Loop.PAPER.overlay()) as veh:
        r = quad_gcs("--connect", veh.listen, "params", "load", str(TUNED))
        assert r.returncode == 0, r.stdout + r.stderr
        _fly_hover(veh.client, 20.0, 120.0, veh.resume)
        log_path = veh.v["log"]
        state_dir = veh.v["dir"]
    ise = hover_ise(log_path)
    tuned, paper = read_gains(TUNED), read_gains(PSO)
    offline_tuned = simulate(hover(), tuned.as_array()).metrics[M_ISE:M_ISE + 6]
    offline_paper = simulate(hover(), paper.as_array()).metrics[M_ISE:M_ISE + 6]
    np.testing.assert_allclose(ise, offline_tuned, rtol=0.05)
    assert abs(ise[4] - offline_paper[4]) > 0.1 * offline_paper[4]  # the gains made a difference
    # Restart the FC on the same state directory: the uploaded gains are still there.
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    fc = procs.start("fc-again", ["fc", "--plant", "127.0.0.1:9", "--gcs-target",
                                  f"127.0.0.1:{gcs.port}", "--api-target", "none", "--listen",
                                  "none", "--state-dir", str(state_dir)], tmp_path)
    try:
        c = MavClient(gcs)
        c.wait_heartbeat(20)
        for name, value in tuned.to_params().items():
            assert c.param_get(name) == pytest.approx(value, rel=1e-6), name
        hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3, "heartbeat")
        assert not hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED  # comes up disarmed
    finally:
        fc.stop()
        gcs.close()


def test_a_boot_in_the_same_second_as_another_logs_to_a_file_of_its_own(
        tmp_path: Path) -> None:
    """Logs that an earlier boot left under this second's name (and the next minute's)
    stay as they were: the FC's log is a new file, which the log list gives after the one
    of its second."""
    logs = tmp_path / "logs"
    logs.mkdir()
    t0 = time.time()
    earlier = {logs / f"fc-{time.strftime('%Y%m%d-%H%M%S', time.localtime(t0 + k))}-1.tlog":
               f"boot {k}".encode() for k in range(60)}
    for path, data in earlier.items():
        path.write_bytes(data)
    fc = procs.start("fc", ["fc", "--plant", "127.0.0.1:9", "--gcs-target", "none",
                            "--api-target", "none", "--listen", "none", "--state-dir",
                            str(tmp_path)], tmp_path)
    try:
        log = Path(fc.ready["log"])
    finally:
        fc.stop()
    assert log.parent == logs and log.name.endswith("-1_02.tlog"), log
    first = logs / log.name.replace("_02.tlog", ".tlog")  # the boot before, in its second
    assert first in earlier and first.name < log.name  # listed before it (name order)
    for path, data in earlier.items():
        assert path.read_bytes() == data


def wire(mission: tuple) -> list[tuple]:  # type: ignore[type-arg]
    """A mission as MISSION_ITEM_INT carries it: float32 params, 1e-7 deg, NaN as None."""
    def f32(v: float) -> float | None:
        return None if math.isnan(v) else float(np.float32(v))

    def deg7(v: float) -> int | None:
        return None if math.isnan(v) else round(v * 1e7)

    return [(it.command, it.frame, f32(it.param1), f32(it.param2), f32(it.param3),
             f32(it.param4), deg7(it.lat_deg), deg7(it.lon_deg), f32(it.alt_m))
            for it in mission]


def test_bad_mission_file_and_refused_param_change_nothing(tmp_path: Path) -> None:
    with Vehicle(tmp_path, paused=False) as veh:
        good = mission_path("circle_land")
        assert quad_gcs("--connect", veh.listen, "mission", "upload", str(good)).returncode == 0
        for broken in ("truncated.plan", "latitude-out-of-range.plan", "unknown-command.plan",
                       "malformed-line.waypoints"):
            r = quad_gcs("--connect", veh.listen, "mission", "upload",
                         str(ROOT / "tests/data/broken" / broken))
            assert r.returncode == 2 and broken in r.stderr, r.stderr
        out = tmp_path / "down.plan"
        assert quad_gcs("--connect", veh.listen, "mission", "download", str(out)).returncode == 0
        assert wire(read_mission_file(out)[0]) == wire(read_mission_file(good)[0])
        before = veh.client.param_get("SMC_K_Z")
        r = quad_gcs("--connect", veh.listen, "params", "set", "SMC_K_Z", "-5")
        assert r.returncode == 1 and "SMC_K_Z" in r.stderr
        r = quad_gcs("--connect", veh.listen, "params", "set", "SMC_K_Z", "nan")
        assert r.returncode != 0
        assert veh.client.param_get("SMC_K_Z") == before
        assert quad_gcs("--connect", veh.listen, "params", "load",
                        str(ROOT / "tests/data/broken/negative-gain.parm")).returncode == 2
        assert veh.client.param_get("SMC_K_Z") == before


def test_onboard_log_is_read_by_mavlogdump_and_survives_a_kill(tmp_path: Path) -> None:
    with Vehicle(tmp_path, pacing=["--speed", "1.0"], paused=False) as veh:
        c = veh.client
        c.arm()
        c.takeoff(2.0)
        last_seen = 0.0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            m = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2, "position")
            last_seen = m.time_boot_ms * 1e-3
            if m.z < -1.0 and last_seen > 3.0:
                break
        fc = veh.v["fc"]
        os.kill(fc.pid, signal.SIGKILL)  # no chance to flush or close
        fc.proc.wait(5)
        killed_at = last_seen
        log = read_flight_log(veh.v["log"])
    lost = killed_at - float(log.t_s[-1])
    assert lost < 1.0, f"{lost:.3f} s of log lost"
    assert log.column("armed")[-1, 0] == 1.0
    dump = Path(sys.executable).with_name("mavlogdump.py")
    if not dump.exists():
        pytest.fail(f"pymavlink's mavlogdump.py not found beside {sys.executable}")
    r = procs.run(["--types", "DEBUG_FLOAT_ARRAY,HIL_STATE_QUATERNION", str(veh.v["log"])],
                  120, script=dump)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert sum("DEBUG_FLOAT_ARRAY" in ln for ln in lines) > 500
    assert sum("HIL_STATE_QUATERNION" in ln for ln in lines) > 500
    assert math.isfinite(float(log.t_s[-1]))
