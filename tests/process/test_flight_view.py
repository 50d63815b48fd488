"""The flight in Rerun and in MCAP (issue 24, items 2 and 3): one real lockstep flight
(plant, FC publishing Zenoh telemetry on 127.0.0.1, ``quad-gcs view --save`` subscribed
before it), then the recording read back with Rerun's own reader (rerun.chunk.RrdReader) and
the FC's log exported to MCAP and read back with the ``mcap`` library's reader; both
compared with the FC's log. Every child is ended by its PID, every wait bounded."""

from __future__ import annotations

import json
import re
import socket
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import DEFAULT_HOME
from fc.core import flightlog
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner
from groundstation.sitl.launcher import Sitl, resume_plant, wait_armable, wait_disarmed
from groundstation.telemetry import scene, view
from missions import mission_path, read_gains, read_mission_file, read_plan_fence
from tests.sitl_helpers import PSO, once_per_run
from tests.telemetry_helpers import PLOTS, Proc, fc_zenoh_args, free_endpoint, read_rrd, recorder

pytestmark = [pytest.mark.timeout(240),
              pytest.mark.usefixtures("kernels_warm")]

FENCE_PLAN = runner.ROOT / "missions" / "fence_example.plan"


def fly_viewed(tmp: Path) -> dict[str, str]:
    """circle_land in lockstep with a fence, watched by ``view --save`` from before the
    upload; returns the FC's log and state directory, the recordings' paths and the viewer's
    output."""
    tmp.mkdir(parents=True, exist_ok=True)
    ep = free_endpoint()
    rrd = tmp / "live.rrd"
    viewer = Proc("groundstation.telemetry.view", "--save", str(rrd), "--zenoh-connect", ep,
                  "--zenoh-listen", "none", "--until-lost")
    rec = recorder(tmp / "rec.parquet", ep, "--until-lost")
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    sitl = Sitl(tmp / "sitl", ["--unpaced"], "off", start_paused=True,
                fc_args=fc_zenoh_args(listen=ep))
    try:
        viewer.wait_line("READY", 30.0)
        rec.wait_line("READY", 30.0)
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
        c = MavClient(gcs)
        c.wait_heartbeat(30.0)
        wait_armable(c)
        viewer.wait_line("vehicle 1 up", 20.0)
        rec.wait_line("vehicle 1 up", 20.0)
        for name, value in read_gains(PSO).to_params().items():
            c.param_set(name, value)
        c.fence_upload(read_plan_fence(FENCE_PLAN)[0])
        c.mission_upload(read_mission_file(mission_path("circle_land"))[0])
        # The viewer asks for the plan every 2 s: the flight starts once it has it.
        viewer.wait_line("vehicle 1 plan: 3 waypoints", 15.0)
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
        c.command_long(ml.MAV_CMD_MISSION_START, (0.0, 0.0), require_accepted=True)
        resume_plant(gcs, v["plant_port"])
        wait_disarmed(c, 120.0)
    finally:
        sitl.__exit__(None, None, None)
        gcs.close()
    code, out = viewer.finish(30.0)
    assert code == 0, out
    rcode, rout = rec.finish(30.0)
    assert rcode == 0, rout
    return {"log": str(v["log"]), "dir": str(v["dir"]), "rrd": str(rrd), "out": out,
            "parquet": str(tmp / "rec.parquet")}


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    return once_per_run(tmp_path_factory, "view", fly_viewed)


def _from_tick(log: scene.Flight, first: int) -> scene.Records:
    r = log.records
    return scene.Records(r.ticks[first - 1:], r.t_us[first - 1:], r.rows[first - 1:])


def _expected_ticks(log: scene.Flight, first: int) -> np.ndarray:
    t = log.records.ticks
    return t[(t >= first) & (t % view.DEFAULT_EVERY == 0)]


def assert_recording_is_the_flight(rrd: dict[str, dict[str, list[Any]]],
                                   log: scene.Flight) -> np.ndarray:
    """Every entity there, one sample per shown tick (nothing lost from the first one to
    the log's end), the pose that of the log; returns the ticks shown."""
    veh = rrd["/world/uav1/vehicle"]
    ticks = np.array(veh["tick"], dtype=np.int64)
    np.testing.assert_array_equal(ticks, _expected_ticks(log, int(ticks[0])))
    armed = log.records.ticks[flightlog.columns(log.records.rows)["armed"][:, 0] > 0.5]
    assert ticks[0] - armed[0] < view.DEFAULT_EVERY, "the view began after the flight"
    for entity in ("/world/uav1/path", "/world/uav1/reference",
                   *(f"/plots/{g}/uav1" for g in PLOTS)):
        np.testing.assert_array_equal(np.array(rrd[entity]["tick"]), ticks, err_msg=entity)
    rows = scene.Records(ticks, log.records.t_us[ticks - 1], log.records.rows[ticks - 1])
    pos, quat = scene.pose(rows)
    got_pos = np.array([p[0] for p in veh["Transform3D:translation"]])
    got_quat = np.array([q[0] for q in veh["Transform3D:quaternion"]])
    # float32 in the log and in the recording: equal to float32 rounding
    np.testing.assert_allclose(got_pos, pos, atol=1e-5)
    np.testing.assert_allclose(got_quat, quat, atol=1e-6)
    sim_s = np.array([t.total_seconds() for t in veh["sim_time"]])
    np.testing.assert_allclose(sim_s, rows.t_us * 1e-6, atol=1e-6)
    err = np.array(rrd["/plots/position_error_m/uav1"]["Scalars:scalars"])
    np.testing.assert_allclose(err, scene.series(rows)["position_error_m"][1], atol=1e-5)
    return ticks


def test_view_save_records_the_flight_that_rerun_reads_back(flight: dict[str, str]) -> None:
    log = scene.tlog_flight(flight["log"])
    rrd = read_rrd(Path(flight["rrd"]))
    ticks = assert_recording_is_the_flight(rrd, log)
    assert ticks.size > 1000, ticks.size  # circle_land: about 40 s at 100 Hz
    plan = scene.plan_from_file(str(mission_path("circle_land")), DEFAULT_HOME)
    wps = np.array(rrd["/world/uav1/mission/waypoints"]["static:Points3D:positions"][-1])
    np.testing.assert_allclose(wps, plan.waypoints_m, atol=1e-4)
    fence = rrd["/world/uav1/fence"]["static:LineStrips3D:labels"][-1]
    assert fence == ["inclusion polygon 1", "exclusion circle 1"], fence
    modes = [m[0] for m in rrd["/log/uav1/mode"]["TextLog:text"]]
    # every change, on whichever tick (not one in N), as the log has them from the first
    # tick the view received (the FC's first ticks may go before the route is up)
    mode_ticks = [int(t) for t in rrd["/log/uav1/mode"]["tick"]]
    later = _from_tick(log, mode_ticks[0])
    assert list(zip(mode_ticks, modes, strict=True)) == \
        [(int(later.ticks[i]), text) for i, text in scene.mode_changes(later)]
    assert any(m.endswith(" armed") for m in modes) and modes[-1].endswith("disarmed"), modes
    texts = [t[0] for t in rrd["/log/uav1/text"]["TextLog:text"]]
    logged = [t for _, _, t in log.texts]
    assert texts and set(texts) <= set(logged), (texts, logged)
    # it climbed to the mission's altitude (2 m) and came down
    pos = np.array([p[0] for p in rrd["/world/uav1/vehicle"]["Transform3D:translation"]])
    assert 1.8 < pos[:, 2].max() < 2.3 and pos[-1, 2] < 0.1, (pos[:, 2].max(), pos[-1])
    assert "view: " in flight["out"] and "lost 0 tick samples" in flight["out"], flight["out"]
    fc_err = (Path(flight["dir"]) / "fc1.stderr").read_text()
    assert "dropped 0 ticks 0 frames 0 texts" in fc_err, fc_err[-800:]  # the FC kept up


def test_the_log_written_as_a_recording_is_the_same_flight(flight: dict[str, str],
                                                           tmp_path: Path) -> None:
    """What ``quad-sitl fly --rerun`` writes (view.write_tlog), from the same flight."""
    log = scene.tlog_flight(flight["log"])
    out = tmp_path / "fromlog.rrd"
    plan = scene.plan_from_file(str(FENCE_PLAN), DEFAULT_HOME)
    n = view.write_tlog(flight["log"], out, plan)
    rrd = read_rrd(out)
    ticks = assert_recording_is_the_flight(rrd, log)
    assert ticks[0] == view.DEFAULT_EVERY and n == ticks.size
    assert [t[0] for t in rrd["/log/uav1/text"]["TextLog:text"]] == \
        [t for _, _, t in log.texts]
    live = read_rrd(Path(flight["rrd"]))
    shared = np.isin(ticks, np.array(live["/world/uav1/vehicle"]["tick"]))
    a = np.array([p[0] for p in rrd["/world/uav1/vehicle"]["Transform3D:translation"]])
    b = np.array([p[0] for p in live["/world/uav1/vehicle"]["Transform3D:translation"]])
    np.testing.assert_allclose(a[shared], b, atol=1e-5)
    assert a[:, 2].max() > 1.0  # up: it flew


def test_mcap_export_of_the_flight_reads_back_with_the_mcap_reader(
        flight: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    done = runner.run(["groundstation.gcs.cli", "log", "export", str(flight["log"]),
                       "--mcap", str(out), "--plan", str(FENCE_PLAN)], 120.0)
    assert done.returncode == 0, done.stdout + done.stderr
    log = scene.tlog_flight(flight["log"])
    check_mcap(out, log, log)


def test_mcap_export_of_a_zenoh_recording_is_the_same_flight(flight: dict[str, str],
                                                              tmp_path: Path) -> None:
    out = tmp_path / "rec.mcap"
    done = runner.run(["groundstation.gcs.cli", "log", "export", str(flight["parquet"]),
                       "--mcap", str(out)], 120.0)
    assert done.returncode == 0, done.stdout + done.stderr
    rec = scene.recording_flight(flight["parquet"])
    log = scene.tlog_flight(flight["log"])
    # the recording holds every tick from its first one to the log's end
    np.testing.assert_array_equal(rec.records.ticks,
                                  np.arange(rec.records.ticks[0], log.records.ticks[-1] + 1))
    check_mcap(out, rec, log)


def check_mcap(path: Path, flight: scene.Flight, log: scene.Flight) -> None:
    """The MCAP of ``flight`` read back: Foxglove's schema names, one message per shown
    tick, poses those of the FC's ``log`` at the same ticks, log time the flight's stamps."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: summary.schemas[c.schema_id].name
                    for c in summary.channels.values()}
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
        poses, stamps = [], []
        for _, _channel, message in reader.iter_messages(topics=["/uav1/pose"]):
            poses.append(json.loads(message.data))
            stamps.append(message.log_time)
    assert channels["/uav1/pose"] == "foxglove.PoseInFrame"
    assert channels["/tf"] == "foxglove.FrameTransform"
    assert channels["/uav1/scene"] == "foxglove.SceneUpdate"
    assert channels["/uav1/log"] == "foxglove.Log"
    assert channels["/uav1/position_error_m"] == "quad.position_error_m"
    t = flight.records.ticks
    keep = t % view.DEFAULT_EVERY == 0
    shown = t[keep]
    for topic in ("/uav1/pose", "/tf", "/uav1/position_error_m", "/uav1/rotor_speed_radps"):
        assert counts[topic] == shown.size, (topic, counts[topic], shown.size)
    assert counts["/uav1/log"] == len(flight.texts) + len(scene.mode_changes(flight.records))
    rows = scene.Records(shown, log.records.t_us[shown - 1], log.records.rows[shown - 1])
    pos, quat = scene.pose(rows)
    got = np.array([[p["pose"]["position"][k] for k in "xyz"] for p in poses])
    np.testing.assert_allclose(got, pos, atol=1e-5)
    got_q = np.array([[p["pose"]["orientation"][k] for k in "xyzw"] for p in poses])
    np.testing.assert_allclose(got_q, quat, atol=1e-6)
    # log time: the flight's own stamp of each record (ns), whatever its epoch
    np.testing.assert_array_equal(np.array(stamps), flight.stamp_us[keep] * 1000)
    assert np.all(np.diff(stamps) == np.diff(flight.records.t_us[keep]) * 1000)


def test_quad_sitl_fly_rerun_writes_the_flight(tmp_path: Path) -> None:
    out = tmp_path / "fly.rrd"
    done = runner.run(["groundstation.sitl.launcher", "fly", "circle_land", "--gains",
                       str(PSO), "--report", str(tmp_path / "report"), "--rerun", str(out)],
                      300.0)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    m = re.search(r"Rerun recording: \S+ \((\d+) ticks", done.stdout)
    assert m, done.stdout[-2000:]
    log = scene.tlog_flight(next((tmp_path / "report").rglob("*.tlog")))
    rrd = read_rrd(out)
    ticks = assert_recording_is_the_flight(rrd, log)
    assert ticks.size == int(m.group(1)) and ticks[0] == view.DEFAULT_EVERY
    wps = np.array(rrd["/world/uav1/mission/waypoints"]["static:Points3D:positions"][-1])
    plan = scene.plan_from_file(str(mission_path("circle_land")), DEFAULT_HOME)
    np.testing.assert_allclose(wps, plan.waypoints_m, atol=1e-4)


def test_view_web_serves_the_viewer_inside_the_wheel() -> None:
    web, grpc = (int(free_endpoint().rpartition(":")[2]) for _ in range(2))
    p = Proc("groundstation.telemetry.view", "--web", "--web-port", str(web), "--grpc-port",
             str(grpc), "--zenoh-listen", free_endpoint(), "--zenoh-connect", "none",
             "--duration", "30")
    try:
        line, _ = p.wait_line("READY", 30.0)
        url = line.split("web=", 1)[1].strip()
        assert url.startswith(f"http://127.0.0.1:{web}/?url=") and str(grpc) in url, line
        with urllib.request.urlopen(url, timeout=10) as r:
            page = r.read().decode()
        assert r.status == 200 and "re_viewer.js" in page, page[:500]
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/re_viewer.js", timeout=10) as r:
            assert r.status == 200 and len(r.read()) > 10_000
        # the relay the viewer reads from listens on loopback
        socket.create_connection(("127.0.0.1", grpc), timeout=5).close()
    finally:
        code, out = p.stop()
    assert code == 0, out
