"""Telemetry fan-out end to end (issue 6): real FC, plant, subscriber and router processes,
real Zenoh sessions on 127.0.0.1 only, free ports, every child ended by its PID, every
wait bounded."""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl.launcher import Sitl, _fly_mission, resume_plant, wait_armable
from groundstation.telemetry import report as trp
from missions import mission_path, read_gains
from tests.sitl_helpers import PSO
from tests.telemetry_helpers import Proc, fc_zenoh_args, free_endpoint, recorder

pytestmark = [pytest.mark.timeout(150), pytest.mark.usefixtures("kernels_warm")]


# The recorded flights are paced: unpaced (15-20 k ticks/s), three recorder processes on
# a loaded 2-core machine fell behind and Zenoh dropped samples (the FC's publishers drop
# rather than wait for a subscriber, by design); a test of the fan-out, not of its rate.
PACE = 4.0  # x real time: 2000 ticks/s


def fly_circle(tmp: Path, fc_args: list[str], before_resume: object = None) -> dict:
    """circle_land in lockstep at PACE x real time from a paused start; returns the vehicle
    record."""
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp, ["--speed", str(PACE)], "off", start_paused=True, fc_args=fc_args)
    try:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
        c = MavClient(gcs)
        c.wait_heartbeat(30.0)
        wait_armable(c)
        if callable(before_resume):
            before_resume()
        for name, value in read_gains(PSO).to_params().items():
            c.param_set(name, value)
        _fly_mission(c, mission_path("circle_land"), 90.0,
                     lambda: resume_plant(gcs, v["plant_port"]))
    finally:
        sitl.__exit__(None, None, None)  # the FC publishes what is queued, then closes
        gcs.close()
    return v


def assert_recording_equals_log(rec_path: Path, log_path: Path) -> None:
    log = trp.tlog_rows(log_path)
    df = trp.read_recording(rec_path)
    stats = trp.stream_stats(df, 1)
    for stream in trp.tm.TICK_STREAMS:
        assert stats[stream]["missing"] == 0 and stats[stream]["out_of_order"] == 0, stats
    rec = trp.tick_rows(df, 1)
    # Contiguous from the first tick received to the log's last one: nothing lost.
    np.testing.assert_array_equal(rec.ticks, np.arange(rec.ticks[0], log.ticks[-1] + 1))
    armed = np.nonzero(log.rows[:, 0] > 0.5)[0]
    assert rec.ticks[0] <= armed[0] + 1, "subscribed only after the flight began"
    rows = log.rows[rec.ticks - 1]
    # The tlog stores float32 (DEBUG_FLOAT_ARRAY); the telemetry carries the float64 values.
    np.testing.assert_array_equal(rec.rows.astype(np.float32), rows.astype(np.float32))
    assert np.abs(rec.t_us - log.t_us[rec.ticks - 1]).max() <= 1  # us (log rounds t_s)


def test_three_subscriber_processes_record_the_whole_flight_equal_to_the_fc_log(
        tmp_path: Path) -> None:
    ep = free_endpoint()
    recs = [recorder(tmp_path / f"rec{i}.parquet", ep, "--until-lost") for i in range(3)]
    try:
        for r in recs:
            r.wait_line("READY", 20.0)

        def connected() -> None:
            for r in recs:
                r.wait_line("vehicle 1 up", 20.0)

        v = fly_circle(tmp_path / "sitl", fc_zenoh_args(listen=ep), connected)
        for r in recs:
            code, out = r.finish(20.0)
            assert code == 0, out
            assert "vehicle 1 LOST" in out
    finally:
        for r in recs:
            r.stop()
    for i in range(3):
        assert_recording_equals_log(tmp_path / f"rec{i}.parquet", Path(v["log"]))
    fc_err = (Path(v["dir"]) / "fc1.stderr").read_text()
    assert re.search(r"dropped 0 ticks 0 frames 0 texts", fc_err), fc_err[-800:]


def test_flight_through_two_chained_routers_arrives_whole(tmp_path: Path) -> None:
    ep1, ep2 = free_endpoint(), free_endpoint()
    r1 = Proc("groundstation.telemetry.router", "--listen", ep1)
    r2 = Proc("groundstation.telemetry.router", "--listen", ep2, "--connect", ep1)
    rec = None
    try:
        r1.wait_line("READY", 20.0)
        r2.wait_line("READY", 20.0)
        rec = Proc("groundstation.telemetry.record", str(tmp_path / "rec.parquet"), "--zenoh-mode",
                   "client", "--zenoh-connect", ep2, "--until-lost")
        rec.wait_line("READY", 20.0)
        v = fly_circle(tmp_path / "sitl", fc_zenoh_args(connect=ep1, mode="client"),
                       lambda: rec.wait_line("vehicle 1 up", 20.0))
        code, out = rec.finish(20.0)
        assert code == 0, out
    finally:
        for p in (rec, r2, r1):
            if p is not None:
                p.stop()
    assert_recording_equals_log(tmp_path / "rec.parquet", Path(v["log"]))
    for r in (r1, r2):  # routers exit cleanly on SIGTERM (no hang in zenoh at exit)
        assert r.p.returncode == 0


def test_two_vehicles_one_wildcard_watcher_tells_them_apart_and_sees_one_lost(
        tmp_path: Path) -> None:
    eps = {1: free_endpoint(), 2: free_endpoint()}
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp_path, ["--speed", "1.0"], "off")
    watch = None
    try:
        vs = {i: sitl.add_vehicle(i, f"127.0.0.1:{gcs.port}", "none",
                                  fc_args=fc_zenoh_args(listen=eps[i])) for i in (1, 2)}
        watch = Proc("groundstation.gcs.cli", "watch", "--plain", "--vehicle", "all",
                     "--zenoh-connect", f"{eps[1]},{eps[2]}", "--zenoh-listen", "none",
                     "--interval", "0.1")
        watch.wait_line("READY", 20.0)
        seen: dict[str, str] = {}
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(seen) < 2:
            line, _ = watch.wait_line("status ", 5.0)
            f = dict(kv.split("=", 1) for kv in line.split()[1:])
            if f["link"] == "up" and f["t_s"] != "-" and float(f["rate_hz"]) > 100:
                seen[f["vehicle"]] = line
        assert set(seen) == {"1", "2"}, seen
        # Told apart: each vehicle's own sysid on its own key (the status queryable agrees).
        from common.telemetry import TelemetrySubscriber, ZenohSettings

        with TelemetrySubscriber(ZenohSettings(connect=(eps[1], eps[2]), listen=()), None,
                                 lambda r: None) as sub:
            deadline = time.monotonic() + 10
            status: dict = {}
            while time.monotonic() < deadline and set(status) != {1, 2}:
                status = sub.query("*", "status")
            gains = sub.query(1, "gains")
        assert {k: d["sysid"] for k, d in status.items()} == {1: 1, 2: 2}
        assert gains[1]["CTRL_RATE_HZ"] == 500
        os.kill(vs[2]["fc"].pid, signal.SIGKILL)
        killed = time.monotonic()
        _, t_lost = watch.wait_line("vehicle 2 LOST", 5.0)
        assert t_lost - killed < 1.0
        # Vehicle 1 is still up after that.
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            line, _ = watch.wait_line("status vehicle=1", 3.0)
            if "link=up" in line:
                break
        else:
            raise AssertionError("vehicle 1 not up after vehicle 2 was lost")
    finally:
        if watch is not None:
            code, out = watch.stop()
        sitl.__exit__(None, None, None)
        gcs.close()
    assert code == 0, out  # ends on SIGTERM, no hang in a zenoh callback


RT = re.compile(r"\|jitter\| p99 ([\d.]+) ms max ([\d.]+) ms overruns (\d+)")


def realtime_run(tmp: Path, stall: bool, seconds: float) -> tuple[float, int, dict]:
    """A real-time FC (500 Hz) with one subscriber; stalled (SIGSTOP) or not. Returns the
    FC's |jitter| p99 (ms), overruns and the status document at the end."""
    ep = free_endpoint()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp, ["--realtime"], "off", fc_args=fc_zenoh_args(listen=ep) + ["--realtime"])
    rec = None
    try:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
        rec = recorder(tmp / "rec.parquet", ep)
        rec.wait_line("vehicle 1 up", 20.0)
        c = MavClient(gcs)
        c.wait_heartbeat(20.0)
        wait_armable(c)
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
        c.command_long(ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, float("nan"), float("nan"),
                                                float("nan"), 2.0), require_accepted=True)
        if stall:
            os.kill(rec.pid, signal.SIGSTOP)
        time.sleep(seconds)
        # The subscriber's process state ("T" = stopped) proves the stall happened; whether
        # zenoh also had to drop samples for it depends on socket buffer sizes.
        proc_state = Path(f"/proc/{rec.pid}/stat").read_text().split()[2]
        from common.telemetry import TelemetrySubscriber, ZenohSettings

        with TelemetrySubscriber(ZenohSettings(connect=(ep,), listen=()), 1,
                                 lambda r: None) as sub:
            status = sub.query(1, "status").get(1, {})
    finally:
        if rec is not None:
            rec.stop()
        sitl.__exit__(None, None, None)
        gcs.close()
    err = (Path(v["dir"]) / "fc1.stderr").read_text()
    m = RT.search(err)
    assert m, err[-1000:]
    status["subscriber_state"] = proc_state
    # What the recorder missed, for the report (on a loaded machine a stalled one may have
    # been stopped before its first attitude sample: none recorded).
    recorded = trp.stream_stats(trp.read_recording(tmp / "rec.parquet"), 1)
    status["recorded_missing"] = recorded.get("attitude", {}).get("missing")
    return float(m.group(1)), int(m.group(3)), status


def test_a_stalled_subscriber_does_not_change_the_fc_tick_timing(tmp_path: Path) -> None:
    # Real-time jitter on this VM has bursts that have nothing to do with telemetry (the
    # host deschedules the process now and then): each condition is run twice, interleaved,
    # and the better run of each is compared.
    runs = [realtime_run(tmp_path / f"{kind}{i}", stall=kind == "stalled",
                         seconds=4.0 if kind == "live" else 6.0)
            for i in range(2) for kind in ("live", "stalled")]
    base_p99, base_over, _ = min(runs[0::2], key=lambda r: r[0])
    p99, over, status = min(runs[1::2], key=lambda r: r[0])
    # The stall was real: the subscriber was stopped while the FC flew.
    assert status["subscriber_state"] == "T", status
    # The FC kept publishing (nothing queued up or dropped on the FC's side) ...
    assert status["drops"]["tick"] == 0 and status["queue"] < 100, status
    # ... and ticked as on time as with a live subscriber (2 ms period).
    assert p99 < max(2.0 * base_p99, base_p99 + 0.3), (base_p99, p99)
    assert over <= base_over + 10, (base_over, over)


def free_port_pair() -> int:
    """A TCP port P on 127.0.0.1 with P + 1 free too (two vehicles listen on P, P + 1)."""
    import socket

    for _ in range(50):
        a, b = socket.socket(), socket.socket()
        try:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            if port < 65535:
                b.bind(("127.0.0.1", port + 1))
                return int(port)
        except OSError:
            continue
        finally:
            a.close()
            b.close()
    raise AssertionError("no two consecutive free ports")


def test_quad_sitl_up_passes_the_telemetry_options_to_every_fc(tmp_path: Path) -> None:
    port = free_port_pair()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    api = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    up = Proc("groundstation.sitl.launcher", "up", "--vehicles", "2", "--speed", "1.0",
              "--gcs-target", f"127.0.0.1:{gcs.port}", "--api-base", str(api.port),
              "--state-dir", str(tmp_path / "up"), "--telemetry", "zenoh",
              "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--zenoh-connect", "none",
              "--zenoh-hub", "none", "--telem-decimate", "all=2,mode=0")
    pids: list[int] = []
    try:
        for i in (1, 2):
            line, _ = up.wait_line(f"vehicle {i}:", 60.0)
            assert f"listen=tcp/127.0.0.1:{port + i - 1}" in line, line
            pids += [int(x) for x in re.findall(r"(?:plant|fc)=(\d+)", line)]
        up.wait_line("SITL up", 10.0)
        from common.telemetry import TelemetrySubscriber, ZenohSettings

        got: dict[int, list[int]] = {1: [], 2: []}
        alive: set[int] = set()
        eps = (f"tcp/127.0.0.1:{port}", f"tcp/127.0.0.1:{port + 1}")
        with TelemetrySubscriber(ZenohSettings(connect=eps, listen=()), None,
                                 lambda r: got[r.sysid].append(r.value.tick)
                                 if r.stream == "attitude" else None,
                                 lambda s, u: alive.add(s) if u else alive.discard(s)) as sub:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not (alive == {1, 2} and
                                                       min(map(len, got.values())) >= 50):
                time.sleep(0.05)
            status = sub.query("*", "status")
        assert alive == {1, 2}, (alive, {k: len(v) for k, v in got.items()})
        for sysid in (1, 2):
            ticks = got[sysid]
            assert len(ticks) >= 50 and all(t % 2 == 0 for t in ticks), ticks[:10]
            assert status[sysid]["decimation"]["attitude"] == 2, status
            assert status[sysid]["decimation"]["mode"] == 0, status
            links = status[sysid]["links"]  # link, signing and log counters
            assert links["signing"]["on"] is False and links["log"]["error"] is None, links
            assert links["log"]["written"] > 0 and links["gcs"]["packets_in"] >= 0, links
    finally:
        code, out = up.stop()
        gcs.close()
        api.close()
    assert code == 0, out[-2000:]
    for pid in pids:  # every plant and FC ended with it
        assert not Path(f"/proc/{pid}").exists() or \
            Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z", pid


def _thread_policies(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (thread name, scheduling policy, real-time priority) of every thread of
    ``pid`` (/proc/PID/task/TID/comm, stat fields 41 and 40; policy 1 = SCHED_FIFO)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            f = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # a thread that ended meanwhile
        out[int(tid)] = (name, int(f[38]), int(f[37]))
    return out


def _assert_raised(pid: int, stderr: str, main: tuple[int, int], others: int) -> None:
    """The process's main thread has ``main`` (policy, priority); zenoh's runtime threads
    and every thread the process named as raised that still runs are at FIFO ``others``
    (threads started later by the main thread, e.g. a library's pool, may be ordinary; a
    named thread may have ended since)."""
    m = re.search(r"(\d+) other threads at SCHED_FIFO (\d+) \(tids ([\d ]+)\)", stderr)
    assert m is not None and int(m.group(2)) == others, stderr
    named = [int(t) for t in m.group(3).split()]
    assert len(named) == int(m.group(1)) >= 2, stderr
    got = _thread_policies(pid)
    assert got.pop(pid)[1:] == main
    zenoh = [v for v in got.values() if re.match(r"(app|net|acc|rx|tx)-\d+$", v[0])]
    assert len(zenoh) >= 2 and all(v[1:] == (1, others) for v in zenoh), got
    alive = [t for t in named if t in got]
    assert len(alive) >= 2 and all(got[t][1:] == (1, others) for t in alive), (named, got)


def test_rt_priority_puts_the_fc_telemetry_and_the_receiving_threads_above_ordinary_work(
        tmp_path: Path) -> None:
    # Telemetry latency on a busy machine is scheduling (bench/RESULTS.md): with
    # --rt-priority the FC's loop runs at that SCHED_FIFO priority and every other FC
    # thread (log writer, publisher, zenoh's) one below; a recorder's receiving threads at
    # its own, its writing at normal priority.
    ep = free_endpoint()
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp_path, ["--realtime"], "off",
                fc_args=fc_zenoh_args(listen=ep) + ["--realtime", "--rt-priority", "20"])
    rec = None
    try:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
        rec = recorder(tmp_path / "rec.parquet", ep, "--rt-priority", "10")
        rec.wait_line("READY", 20.0)  # said once its threads are set
        rec.wait_line("vehicle 1 up", 20.0)
        fc = v["fc"]
        # The loop at 20; log writer, publisher and zenoh's threads at 19.
        _assert_raised(fc.pid, fc.stderr_tail(200), (1, 20), 19)
        # Writing the file ordinary; the reader thread and zenoh's at 10.
        _assert_raised(rec.pid, rec.stderr_now(), (0, 0), 10)
    finally:
        if rec is not None:
            rec.stop()
        sitl.__exit__(None, None, None)
        gcs.close()
    router = Proc("groundstation.telemetry.router", "--listen", free_endpoint(),
                  "--rt-priority", "15")
    try:
        router.wait_line("READY", 20.0)
        _assert_raised(router.pid, router.stderr_now(), (0, 0), 15)  # zenoh's: forwarding
    finally:
        router.stop()
    bad = Proc("groundstation.telemetry.record", str(tmp_path / "x.parquet"),
               "--rt-priority", "100", "--zenoh-connect", ep, "--zenoh-listen", "none")
    code, out = bad.finish(10.0)  # exits by itself: refused before subscribing
    assert code == 2 and "--rt-priority 100" in out, (code, out)
    assert not (tmp_path / "x.parquet").exists()
