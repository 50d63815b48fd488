"""Log download from a real FC (issue 15): after a short flight, `quad-gcs log list` lists the
FC's logs, `quad-gcs log download` fetches each byte for byte equal to its file (the one being
written, with the plant paused so that it stops growing, and a finished one), `log erase`
keeps the one being written; and real MAVProxy's `log list` / `log download ID FILE` do the
same. Every child is ended by its PID (tests.sitl_helpers, groundstation.sitl.runner)."""

from __future__ import annotations

import random
import re
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl.launcher import Sitl, resume_plant, wait_armable
from tests.process.test_mavproxy import MavProxy
from tests.sitl_helpers import Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]
OLD_LOG = "fc-20200101-000000-1.tlog"  # a finished log from an earlier run (sorts first)


def seed_old_log(vdir: Path) -> bytes:
    (vdir / "logs").mkdir(parents=True, exist_ok=True)
    data = random.Random(3).randbytes(200_003)
    (vdir / "logs" / OLD_LOG).write_bytes(data)
    return data


def pause_plant(link: ml.UdpLink, port: int, timeout_s: float = 5.0) -> None:
    """Hold the lockstep plant's clock (DO_PAUSE_CONTINUE 0): the FC stops ticking, its log
    stops growing."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.send_to(ml.command_long(1, 0, ml.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,)),
                     ("127.0.0.1", port))
        for m, addr in link.recv(0.2):
            if addr == ("127.0.0.1", port) and m.get_type() == "COMMAND_ACK" and \
                    m.command == ml.MAV_CMD_DO_PAUSE_CONTINUE:
                return
    raise AssertionError("plant did not pause")


def settled(path: Path, timeout_s: float = 10.0) -> bytes:
    """The file once its size has stopped changing (the log writer flushes every 0.5 s)."""
    deadline = time.monotonic() + timeout_s
    last = -1
    while time.monotonic() < deadline:
        time.sleep(1.2)
        size = path.stat().st_size
        if size == last:
            return path.read_bytes()
        last = size
    raise AssertionError(f"{path} still growing")


def listed(out: str) -> dict[int, int]:
    return {int(m[1]): int(m[2]) for m in re.finditer(r"^\s*(\d+)\s+(\d+)\s", out, re.M)}


def test_quad_gcs_lists_and_downloads_the_fc_logs_after_a_flight(tmp_path: Path) -> None:
    old = seed_old_log(tmp_path / "vehicle1")
    with Vehicle(tmp_path) as veh:
        veh.resume()
        c = veh.client
        c.arm()
        c.takeoff(1.5)
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.0, 60,
                   "the vehicle above 1 m")
        c.land()
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & 128, 60,
                   "landed and disarmed")
        pause_plant(veh.gcs, veh.v["plant_port"])
        current = Path(veh.v["log"])
        assert current.parent == tmp_path / "vehicle1" / "logs"
        written = settled(current)
        assert len(written) > 100_000  # the flight is in it

        r = quad_gcs("--connect", veh.listen, "log", "list")
        assert r.returncode == 0, r.stderr
        assert listed(r.stdout) == {1: len(old), 2: len(written)}, r.stdout
        for log_id, want in ((2, written), (1, old)):
            out = tmp_path / f"got{log_id}.tlog"
            t0 = time.monotonic()
            r = quad_gcs("--connect", veh.listen, "--timeout", "60", "log", "download",
                         str(log_id), str(out))
            assert r.returncode == 0, r.stderr
            print(f"log {log_id}: {len(want)} bytes in {time.monotonic() - t0:.2f} s "
                  f"(quad-gcs, its start included): {r.stdout.strip()}")
            assert out.read_bytes() == want
        from common.mavlink import read_tlog  # the download is a log pymavlink reads

        assert any(m.get_type() == "DEBUG_FLOAT_ARRAY"
                   for _, m in read_tlog(tmp_path / "got2.tlog"))

        r = quad_gcs("--connect", veh.listen, "log", "erase")
        assert r.returncode == 0, r.stderr
        assert "1 log(s) removed" in r.stdout and current.name in r.stdout, r.stdout
        assert sorted(p.name for p in current.parent.glob("*.tlog")) == [current.name]
        r = quad_gcs("--connect", veh.listen, "log", "download", "7", str(tmp_path / "x"))
        assert r.returncode == 1 and "no such log" in r.stderr, r.stderr
        c.wait_heartbeat(5)  # the FC is still up and serving


def test_mavproxy_log_list_and_download(tmp_path: Path) -> None:
    """MAVProxy's log module (whole-file request, gap re-requests, the count-0 end)."""
    old = seed_old_log(tmp_path / "vehicle1")
    with ml.UdpLink(bind=("127.0.0.1", 0)) as probe:
        port = probe.port
    obs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=254, compid=190)
    try:
        with Sitl(tmp_path, ["--unpaced"], "off", start_paused=True) as sitl:
            v = sitl.add_vehicle(1, f"127.0.0.1:{port}", "none")
            obs.remote = ("127.0.0.1", int(v["listen"]))
            observer = MavClient(obs)
            observer.wait_heartbeat(30)
            resume_plant(obs, v["plant_port"])
            wait_armable(observer)
            time.sleep(0.25)  # some seconds of ticks in the log (unpaced: ~5 s of sim)
            pause_plant(obs, v["plant_port"])
            current = Path(v["log"])
            written = settled(current)
            mp = MavProxy(port, tmp_path / "mavproxy", modules="log")
            try:
                mp.wait_line(lambda ln: "Detected vehicle" in ln or "online system" in ln,
                             30, "the vehicle seen")
                n = len(mp.lines)
                mp.send("log list")
                for log_id, size in ((1, len(old)), (2, len(written))):
                    mp.wait_line(lambda ln, i=log_id, s=size:
                                 f"Log {i}  numLogs 2 lastLog 2 size {s}" in ln, 15,
                                 f"log {log_id} listed", n)
                for log_id, want in ((2, written), (1, old)):
                    out = tmp_path / f"mavproxy{log_id}.bin"
                    n = len(mp.lines)
                    mp.send(f"log download {log_id} {out}")
                    done = mp.wait_line(lambda ln, o=str(out): f"Finished downloading {o}" in ln,
                                        90, f"log {log_id} downloaded", n)
                    print(f"MAVProxy: {done}")
                    assert out.read_bytes() == want
            finally:
                mp.stop()
            observer.wait_heartbeat(5)
    finally:
        obs.close()
