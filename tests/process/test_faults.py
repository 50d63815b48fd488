"""Faults on the plant link (issue 7): packet loss, delay, reordering and duplication
injected by a UDP proxy between the FC and the plant; the lockstep flight still completes."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner as procs
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import _fly_mission, wait_armable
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
    # Duplicated and reordered: a tenth of the datagrams held back, as every one held back
    # made each lockstep tick wait for its delay (59 s of a loaded host's flight).
    Faults(dup=0.05, delay_s=0.0002, jitter_s=0.002, delayed=0.1, seed=3),
], ids=["loss-1pct", "loss-10pct", "dup-reorder"])
def test_lockstep_flight_completes_through_a_faulty_plant_link(tmp_path: Path,
                                                                faults: Faults) -> None:
    log_path, proxy = fly_through(tmp_path, faults)
    assert proxy.counts.dropped + proxy.counts.duplicated + proxy.counts.delayed > 50
    if faults.dup > 0.0:  # a stale copy really came after a newer datagram
        assert proxy.counts.reordered > 10, proxy.counts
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

    # Paced: the log is drained in wall time (TlogWriter.drain_interval_s, 20 ms), so a kill
    # loses wall time; unpaced at 150 x, 20 ms is 3 s of flight, at speed 2 it is 0.04 s.
    with Vehicle(tmp_path, pacing=["--speed", "2"], paused=False) as veh:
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
        # Unflown, the vehicle fell from its climb: the new FC reports the crash, and arming
        # stays refused (COM_ARM_CRASH) until a reboot, as after any crash.
        c.wait_for(lambda m: any(t.startswith("Vehicle crashed") for t in c.statustexts), 20,
                   "the fall reported as a crash")
        assert c.reboot() == ml.MAV_RESULT_ACCEPTED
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
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.stores import MissionStore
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


RT_SUMMARY = re.compile(r"realtime ticks (\d+) .*\|jitter\| p99 ([\d.]+) ms max ([\d.]+) ms "
                        r"overruns (\d+)")


def realtime_hover(tmp: Path, seconds: float, log_file: Path | None,
                   fc_args: tuple[str, ...] | list[str] = ()) -> dict[str, Any]:
    """A real-time FC (500 Hz) hovering at 1.5 m for ``seconds``; its own tick report and
    the STATUSTEXTs seen."""
    from groundstation.sitl.launcher import Sitl

    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    extra = (["--log-file", str(log_file)] if log_file is not None else []) + list(fc_args)
    sitl = Sitl(tmp, ["--realtime"], "off", fc_args=["--realtime", *extra])
    try:
        # This measures the log's effect on ticks alone: a host that starves the plant for
        # a moment (this VM does) must not end the hover through the stale-state failsafe.
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none",
                             params={"COM_STALE_T": 5.0, "COM_PLNT_LOSS_T": 10.0})
        c = MavClient(gcs)
        c.wait_heartbeat(20.0)
        wait_armable(c)
        c.arm()
        c.takeoff(1.5)
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.2, 30.0,
                   "climb through 1.2 m")
        deadline = time.monotonic() + seconds
        alt = []
        while time.monotonic() < deadline:
            m = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "position")
            alt.append(-float(m.z))
        ss = c.wait_for(lambda m: m.get_type() == "SYS_STATUS", 3.0, "SYS_STATUS")
        assert v["fc"].proc.poll() is None
    finally:
        sitl.__exit__(None, None, None)
        gcs.close()
    err = (Path(v["dir"]) / "fc1.stderr").read_text()
    m = RT_SUMMARY.search(err)
    assert m, err[-1000:]
    return {"ticks": int(m.group(1)), "p99_ms": float(m.group(2)), "overruns": int(m.group(4)),
            "texts": list(c.statustexts), "alt_min_m": min(alt), "alt_max_m": max(alt),
            "log_healthy": bool(ss.onboard_control_sensors_health
                                & int(ml.MAV_SYS_STATUS_LOGGING)),
            "log_line": next(ln for ln in err.splitlines() if "records written" in ln)}


class SlowReader:
    """Reads a FIFO at ``bytes_per_s`` (far below the ~250 kB/s the FC logs at 500 Hz)."""

    def __init__(self, fifo: Path, bytes_per_s: int) -> None:
        self.fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # before the FC opens it
        self.chunk = max(1, bytes_per_s // 20)
        self.total = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            try:
                self.total += len(os.read(self.fd, self.chunk))
            except BlockingIOError:
                pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        os.close(self.fd)


def test_a_slow_log_disk_does_not_change_the_tick_timing(tmp_path: Path) -> None:
    # Real-time jitter on this VM has bursts of its own: each condition runs twice,
    # interleaved, and the better run of each is compared (as the stalled-subscriber test).
    runs: dict[str, list[dict[str, Any]]] = {"file": [], "slow": []}
    for i in range(2):
        runs["file"].append(realtime_hover(tmp_path / f"file{i}", 6.0, None))
        fifo = tmp_path / f"slow{i}.fifo"
        os.mkfifo(fifo)
        reader = SlowReader(fifo, 20_000)
        try:
            runs["slow"].append(realtime_hover(tmp_path / f"slow{i}", 6.0, fifo,
                                               ["--log-queue", "2000"]))
        finally:
            reader.close()
    base = min(runs["file"], key=lambda r: r["p99_ms"])
    slow = min(runs["slow"], key=lambda r: r["p99_ms"])
    for r in runs["slow"]:  # the disk really was too slow: records dropped and told
        assert any("Log: disk too slow" in t for t in r["texts"]), r["texts"]
        assert not r["log_healthy"] and r["alt_min_m"] > 1.0, r
    assert base["log_healthy"] and "0 dropped" in base["log_line"], base["log_line"]
    assert slow["p99_ms"] < max(2.0 * base["p99_ms"], base["p99_ms"] + 0.5), (base, slow)
    rate = {k: r["overruns"] / r["ticks"] for k, r in (("file", base), ("slow", slow))}
    assert rate["slow"] <= max(1.5 * rate["file"], rate["file"] + 0.01), (base, slow)
    dropped = int(slow["log_line"].split(" records written, ")[1].split()[0])
    from tests.figures import record

    record("log_slow_disk", outcome="flew on, reported", reader_bytes_per_s=20_000,
           log_line=slow["log_line"], log_records_dropped=dropped,
           jitter_p99_ms={"file": base["p99_ms"], "slow": slow["p99_ms"]},
           overruns={"file": base["overruns"], "slow": slow["overruns"]},
           ticks={"file": base["ticks"], "slow": slow["ticks"]})


# --- real time: the plant's state goes stale ------------------------------------------------

class BlackoutProxy(FaultProxy):
    """The fault proxy, plus a blackout: while ``time.monotonic() < blackout_until`` every
    datagram from the plant to the FC is dropped (the FC's commands still reach the plant)."""

    def __init__(self, target: tuple[str, int]) -> None:
        super().__init__(target, Faults())
        self.blackout_until = 0.0
        self.blacked_out = 0

    def _route(self, data: bytes, dest: tuple[str, int]) -> None:
        if dest != self.target and time.monotonic() < self.blackout_until:
            self.blacked_out += 1
            return
        super()._route(data, dest)


class HostStarved(Exception):
    """The state went stale before the blackout: this shared VM starved the plant."""


def realtime_through_proxy(tmp: Path, blackout_s: float, alt_m: float,
                           attempts: int = 3) -> dict[str, Any]:
    """:func:`_realtime_through_proxy`, again (up to ``attempts``) when the host starved the
    plant before the blackout (the FC then rightly lands before the test can black it out)."""
    for i in range(attempts):
        try:
            r = _realtime_through_proxy(tmp / f"try{i}", blackout_s, alt_m)
        except HostStarved:
            continue
        r["attempts"] = i + 1
        return r
    pytest.fail(f"the plant's state went stale by itself (host too busy) in {attempts} tries")


def _realtime_through_proxy(tmp: Path, blackout_s: float, alt_m: float) -> dict[str, Any]:
    """Real-time plant and FC with a BlackoutProxy between them: take off to ``alt_m``, hold,
    black the plant->FC direction out for ``blackout_s``, then wait for the disarm."""
    plant = procs.start("plant", ["sim_plant", "--port", "0", "--realtime"], tmp)
    proxy = BlackoutProxy(("127.0.0.1", int(plant.ready["port"])))
    proxy.start()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    fc = None
    out: dict[str, Any] = {}
    try:
        fc = procs.start("fc", ["fc", "--realtime", "--plant", f"127.0.0.1:{proxy.port}",
                                "--gcs-target", f"127.0.0.1:{gcs.port}", "--api-target", "none",
                                "--listen", "none", "--state-dir", str(tmp / "fc")], tmp)
        c = MavClient(gcs)
        c.wait_heartbeat(30)
        wait_armable(c)
        c.arm()
        c.takeoff(alt_m)
        m = c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and (
            "takeoff complete" in m.text or "State stale" in m.text), 40.0, "take-off")
        if "State stale" in m.text or any("State stale" in t for t in c.statustexts):
            raise HostStarved(m.text)
        c.statustexts.clear()
        pos = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "position")
        out["alt_before_m"] = -float(pos.z)
        t0 = time.monotonic()
        proxy.blackout_until = t0 + blackout_s
        wait_text(c, "State stale", 5.0)
        out["detect_s"] = time.monotonic() - t0
        if blackout_s < 0.5:
            wait_text(c, "State back", 5.0)
            out["back_s"] = time.monotonic() - t0
        hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode
                        & ml.MAV_MODE_FLAG_SAFETY_ARMED, 60.0, "the vehicle to disarm")
        out["disarmed_s"] = time.monotonic() - t0
        out["custom_mode"] = int(hb.custom_mode)
        time.sleep(0.2)
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 2.0, "heartbeat")  # texts caught up
        out["texts"] = list(c.statustexts)
        out["blacked_out"] = proxy.blacked_out
        assert fc.proc.poll() is None
        out["log"] = Path(fc.ready["log"])
    finally:
        if fc is not None:
            fc.stop()
        proxy.stop()
        plant.stop()
        gcs.close()
    return out


def test_realtime_stale_state_lands_and_says_why(tmp_path: Path) -> None:
    r = realtime_through_proxy(tmp_path, 0.3, 2.0)
    texts = r["texts"]
    stale = next(t for t in texts if "State stale" in t)
    assert stale.endswith(": landing"), texts
    assert any("State back" in t and "landing" in t for t in texts), texts
    assert any("Landing detected: disarmed" in t for t in texts), texts
    assert not any("Plant link lost" in t for t in texts), texts  # 0.3 s < COM_PLNT_LOSS_T
    assert r["blacked_out"] > 50  # 0.3 s of 500 Hz state really was dropped
    assert r["detect_s"] < 1.0, r  # 0.1 s nominal; bounded loosely for this shared VM
    # The FC's log: the blind spell is a gap in it; after it the landing is closed-loop and
    # soft, and the vehicle comes to rest on the ground.
    log = read_flight_log(r["log"])
    t = log.t_s
    gap = int(np.argmax(np.diff(t)))
    # The blackout is 0.3 s of wall time: a plant slowed by a loaded host steps less sim
    # time in it (0.246 s once), so half of it, against the 2 ms of a tick.
    assert np.diff(t)[gap] > 0.15, "no blackout gap in the FC's log"
    x = log.column("x")
    mode = log.column("sub_mode")[:, 0]
    armed = log.column("armed")[:, 0] > 0.5
    after = slice(gap + 1, None)
    assert np.all(mode[after][armed[after]] == 6), "not in LAND after the blackout"
    sank_m = float(x[gap, 5] - x[gap + 1, 5])
    assert -0.05 < sank_m < 0.5, sank_m  # the blind descent sank a little, no fall
    assert float(np.abs(x[after, 11]).max()) < 1.5  # vertical speed after, m/s
    assert not armed[-1] and float(x[-1, 5]) < 0.1
    from tests.figures import record

    record("plant_state_stale_realtime", blackout_s=0.3, outcome="landed, disarmed",
           detect_s=round(r["detect_s"], 3), fc_text=stale, state_back_text=next(
               t for t in texts if "State back" in t), sank_during_blackout_m=round(sank_m, 3),
           disarmed_after_s=round(r["disarmed_s"], 1), log_gap_s=round(float(np.diff(t)[gap]), 3))


def test_realtime_state_lost_for_good_disarms_as_the_last_resort(tmp_path: Path) -> None:
    r = realtime_through_proxy(tmp_path, 1.5, 1.0)
    texts = r["texts"]
    i_stale = next(i for i, t in enumerate(texts) if "State stale" in t)
    i_lost = next(i for i, t in enumerate(texts) if "Plant link lost" in t)
    assert i_stale < i_lost, texts  # first the landing, then the disarm
    assert r["detect_s"] < 1.0 and r["disarmed_s"] < 3.0, r
    from tests.figures import record

    record("plant_state_lost_realtime", blackout_s=1.5, outcome="stale: land; then disarmed",
           detect_s=round(r["detect_s"], 3), disarmed_after_s=round(r["disarmed_s"], 3))


def test_a_client_that_never_reads_does_not_stop_the_control_loop(tmp_path: Path) -> None:
    """A ground station that asks for every stream at 500 Hz and then never reads (a tiny
    receive buffer, full at once): the FC's sends to it fail or are dropped by the kernel,
    never block; the lockstep flight is logged tick for tick and another client is served."""
    import socket

    from missions import read_gains
    from tests.sitl_helpers import PSO, Vehicle
    with Vehicle(tmp_path) as veh:
        port = int(veh.v["listen"])
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        sink.bind(("127.0.0.1", 0))
        codec = ml.UdpLink(bind=("127.0.0.1", 0), sysid=250, compid=190)
        try:
            for name in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                         "HIGHRES_IMU", "SYS_STATUS"):
                msg_id = ml.message_id(name)
                for pkt in (codec.pack(ml.gcs_heartbeat()),
                            codec.pack(ml.set_message_interval(1, 1, msg_id, 2000))):
                    sink.sendto(pkt, ("127.0.0.1", port))
            for name, value in read_gains(PSO).to_params().items():
                veh.client.param_set(name, value)
            _fly_mission(veh.client, mission_path("circle_land"), 120.0, veh.resume)
            assert veh.client.param_get("SMC_K_Z") == pytest.approx(
                read_gains(PSO).to_params()["SMC_K_Z"], rel=1e-6)
            sink.setblocking(False)
            assert sink.recv(65535)  # the FC did send to it: its buffer held what fitted
        finally:
            sink.close()
            codec.close()
        log = read_flight_log(Path(veh.v["log"]))
    dt = np.diff(log.t_s)
    assert len(log.t_s) > 9000 and np.allclose(dt, 0.002, atol=1e-9)  # no tick lost or doubled
