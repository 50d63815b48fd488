"""`quad-sitl up`: several vehicles side by side, paced to wall time after an unpaced start
on the ground, told apart by sysid, every child ended by its PID when the launcher gets
SIGTERM."""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.sitl import launcher, runner
from tests.sitl_helpers import ROOT

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0): look at its state.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def start_up(*args: str) -> tuple[runner.Child, list[str]]:
    """`quad-sitl up ARGS` (groundstation.sitl.runner), and what it printed up to its
    "SITL up" line (at most 90 s). Telemetry off unless ARGS say otherwise: its hub takes
    tcp/127.0.0.1:7447, which the tests of the defaults need free
    (tests/process/test_telemetry_up.py)."""
    if "--telemetry" not in args and "--zenoh-hub" not in args:
        args = ("--telemetry", "off", *args)
    proc = runner.spawn("quad-sitl-up", ["groundstation.sitl.launcher", "up", *args],
                        merge_stderr=True)
    try:
        proc.wait_line("SITL up", 90)
    except runner.ProcessFailed:
        pass  # the test's assertions show what it printed
    except BaseException:
        stop_up(proc)
        raise
    return proc, [line + "\n" for line in proc.lines()]


def stop_up(proc: runner.Child) -> None:
    """SIGTERM to the launcher by its PID; it ends its children by theirs."""
    proc.stop(30.0)


def test_up_runs_two_paced_vehicles_and_stops_them_by_pid(tmp_path: Path) -> None:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    api = ml.UdpLink(bind=("127.0.0.1", 0))
    proc, lines = start_up(
        "--vehicles", "2", "--gcs-target", f"127.0.0.1:{gcs.port}", "--api-base",
        str(api.port - 1), "--state-dir", str(tmp_path), "--gains",
        str(ROOT / "missions/gains/paper-pso.parm"))
    pids = [int(p) for line in lines for p in re.findall(r"(?:plant|fc)=(\d+)", line)]
    try:
        assert len(pids) == 4, "".join(lines)
        # --telemetry off (start_up's): no hub started, and each vehicle line says so.
        assert not any("telemetry hub" in line for line in lines), lines
        assert sum("; telemetry off" in line for line in lines) == 2, lines
        # Both vehicles reach the GCS port, told apart by sysid; vehicle 2 also reaches its
        # API port (api-base + 1 = our second socket). Samples: (wall s, sim ms).
        seen: dict[int, list[tuple[float, int]]] = {1: [], 2: []}
        ground_ms = launcher.UP_GROUND_UNPACED_S * 1e3
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end and not all(
                s and s[-1][1] > ground_ms + 200 for s in seen.values()):
            for m, _ in gcs.recv(0.2):
                if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() in seen:
                    seen[m.get_srcSystem()].append((time.monotonic(), m.time_boot_ms))
        assert all(s and s[-1][1] > ground_ms + 200 for s in seen.values()), seen
        assert any(m.get_srcSystem() == 2 for m, _ in api.recv(3.0))
        # On the ground, disarmed, the first seconds of sim time ran unpaced (the EKF
        # aligns in them): faster than wall time, however loaded the machine.
        (w0, s0), (w1, s1) = seen[1][0], next(x for x in seen[1] if x[1] >= ground_ms)
        assert s0 < ground_ms / 2, seen[1][:3]
        assert (s1 - s0) / 1000 > 1.5 * (w1 - w0), (s0, s1, w1 - w0)
        # Then paced lockstep (speed 1): sim time follows wall time.
        t0_sim, t0_wall = seen[1][-1][1], time.monotonic()
        time.sleep(2.0)
        latest = t0_sim
        for m, _ in gcs.recv(0.5):
            if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
                latest = max(latest, m.time_boot_ms)
        rate = (latest - t0_sim) / 1000 / (time.monotonic() - t0_wall)
        assert 0.7 < rate < 1.3, rate
    finally:
        stop_up(proc)
        gcs.close()
        api.close()
    assert proc.returncode == 0
    time.sleep(0.2)
    assert pids and not any(alive(p) for p in pids)


@pytest.mark.fresh_processes  # reads the FC's command line
def test_up_hands_the_signing_key_over_in_setup_signing(tmp_path: Path) -> None:
    """`up --signing-key`: the key reaches each FC in SETUP_SIGNING on its setup port (not
    on its command line); unsigned writes are then refused, signed ones taken."""
    from common.errors import LinkTimeout, QuadError
    from fc.vehicle.security import key_from_passphrase
    from groundstation.gcs.client import MavClient

    keyfile = tmp_path / "key"
    keyfile.write_text("passphrase:up and signed\n")
    key = key_from_passphrase("up and signed")
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    api = ml.UdpLink(bind=("127.0.0.1", 0))
    proc, lines = start_up("--gcs-target", f"127.0.0.1:{gcs.port}", "--api-base",
                           str(api.port), "--state-dir", str(tmp_path / "s"),
                           "--signing-key", str(keyfile))
    listen, fc_pid = None, None
    for line in lines:
        if m := re.search(r"listens on udpout:127\.0\.0\.1:(\d+).*fc=(\d+)", line):
            listen, fc_pid = int(m.group(1)), int(m.group(2))
    try:
        assert listen is not None and fc_pid is not None, "".join(lines)
        cmdline = Path(f"/proc/{fc_pid}/cmdline").read_bytes()
        assert b"--signing-key" not in cmdline and str(keyfile).encode() not in cmdline
        assert b"--plant" in cmdline  # the FC's own
        for signed, value in ((False, 0.9), (True, 0.8)):
            lk = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", listen), sysid=201,
                            compid=190)
            if signed:
                lk.enable_signing(key)
            c = MavClient(lk)
            lk.send(ml.gcs_heartbeat())
            if signed:
                assert c.param_set("SMC_K_Z", value) == pytest.approx(value)
            else:
                with pytest.raises((LinkTimeout, QuadError)):
                    c.param_set("SMC_K_Z", value, timeout_s=0.5, retries=1)
            lk.close()
    finally:
        stop_up(proc)
        gcs.close()
        api.close()
    assert proc.returncode == 0


def test_up_loads_every_parameter_of_the_gain_file_over_mavlink(tmp_path: Path) -> None:
    """`up --gains F.parm` sets every parameter of the file in the FC over MAVLink (here on a
    signed link, as the FC takes only signed writes once it has its key), not just the
    twelve gains: a ground station reads them back."""
    from fc.vehicle.security import key_from_passphrase
    from groundstation.gcs.client import MavClient
    from missions import PAPER_PSO, write_parm

    keyfile = tmp_path / "key"
    keyfile.write_text("passphrase:loaded and signed\n")
    parm = tmp_path / "sat.parm"
    write_parm(parm, {**PAPER_PSO.to_params(), "SMC_SW_MODE": 1.0, "SMC_BL_PHI": 0.2,
                      "NAV_CRUISE_SPD": 1.5})
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    proc, lines = start_up("--gcs-target", f"127.0.0.1:{gcs.port}", "--state-dir",
                           str(tmp_path / "s"), "--gains", str(parm), "--signing-key",
                           str(keyfile))
    try:
        text = "".join(lines)
        m = re.search(r"listens on udpout:127\.0\.0\.1:(\d+)", text)
        assert m is not None and f"15 parameters of {parm} loaded" in text, text
        lk = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", int(m.group(1))),
                        sysid=201, compid=190)
        lk.enable_signing(key_from_passphrase("loaded and signed"))
        c = MavClient(lk)
        assert c.param_get("SMC_SW_MODE") == 1.0
        assert c.param_get("SMC_BL_PHI") == pytest.approx(0.2, rel=1e-6)
        assert c.param_get("NAV_CRUISE_SPD") == 1.5
        assert c.param_get("SMC_K_Z") == pytest.approx(PAPER_PSO.k[5], rel=1e-6)
        lk.close()
    finally:
        stop_up(proc)
        gcs.close()
    assert proc.returncode == 0
