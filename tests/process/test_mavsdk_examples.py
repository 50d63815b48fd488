"""MAVSDK-Python's own examples, unmodified, fly `quad-sitl up --gains paper-pso.parm`
(issue 21's "Done when"): `mission.py` (three waypoints at 25 m and 10 m/s, 90 deg corners,
then RTL) and `offboard_attitude.py` (thrust 0.7, rolls of +-30 deg at 0.6, offboard
stopped, then LAND). Each exits 0, the plant's true tilt (from the FC's log of its state)
never passes 60 deg, no failsafe, crash or attitude-failure text is sent, and the vehicle
ends landed and disarmed (mission.py: near home).

The examples that upload without flying (issue 24): `mission_raw.py` and
`mission_import.py` (a QGC plan's mission and rally points) complete and the FC stores what
they sent; `geofence.py` is refused by its own mavsdk_server before anything is sent (its
test says why).

The examples are vendored in tests/vendor/mavsdk_examples/ (README there: their commit and
licence). They are written for MAVSDK-Python, the gRPC wrapper, which was the `mavsdk`
package up to 3.x and is now `mavsdk-grpc` (imported as `mavsdk_grpc`; the same code); the
`mavsdk` 4.x installed for the other MAVSDK tests is the native binding, another API. So
each example runs as written, with `mavsdk` and its submodules bound to `mavsdk_grpc`'s
(SHIM below) in the example's own process; it starts its own mavsdk_server (gRPC port
50051) on "udpin://0.0.0.0:14540", so the vehicle's API port is `up`'s default, 14540.

Pacing: offboard_attitude.py flies in real time (`--speed 1`), as the issue's reproduction
flew it: it sleeps in wall time (2 s per step) and MAVSDK resends its setpoints in wall
time, so a faster sim would climb further and faster before offboard stops (at 2x: 4 s of
0.7 thrust instead of 2 s). mission.py waits on mission progress and landing only, never on
the wall clock, so it flies at `--speed 3` (as PX4 users run MAVSDK against a sped-up
SITL): the same lockstep flight, a third of the wait. The uploads run at 1x."""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from common.mavlink.modes import LAND, MISSION, OFFBOARD
from common.state_layout import X_DX, X_DY, X_DZ, X_PHI, X_THETA, X_X, X_Y, X_Z
from groundstation.sitl import runner
from groundstation.sitl.compare import read_flight_log
from tests.process.test_sitl_up import start_up, stop_up
from tests.sitl_helpers import ROOT

pytestmark = [pytest.mark.timeout(290), pytest.mark.usefixtures("kernels_warm"),
              pytest.mark.fixed_ports(14540, 50051)]
pytest.importorskip("mavsdk_grpc")

EXAMPLES = ROOT / "tests" / "vendor" / "mavsdk_examples"
GAINS = ROOT / "missions" / "gains" / "paper-pso.parm"
API_PORT = 14540  # both examples: udpin://0.0.0.0:14540
TILT_LIMIT_DEG = 60.0  # issue 21's "Done when"
OBSERVE_LAND_S = 30.0  # wall (= sim) s of LAND watched after offboard_attitude.py exits
# The failsafes' texts are CRITICAL and above (fc/vehicle/failsafes.py); these words catch
# a crash or failure report of any severity.
BAD_WORDS = re.compile(r"crash|failure|failsafe|terminat|lost|stale|geofence", re.IGNORECASE)

# `mavsdk` and every `mavsdk.X` resolve to `mavsdk_grpc` and `mavsdk_grpc.X`, ahead of the
# native binding, then the example runs as __main__ from its own file.
SHIM = """\
import importlib, importlib.abc, importlib.util, runpy, sys

class GrpcAsMavsdk(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path=None, target=None):
        if name == "mavsdk" or name.startswith("mavsdk."):
            real = importlib.import_module("mavsdk_grpc" + name[len("mavsdk"):])
            return importlib.util.spec_from_loader(name, self, is_package=hasattr(real, "__path__"))
        return None

    def create_module(self, spec):
        return importlib.import_module("mavsdk_grpc" + spec.name[len("mavsdk"):])

    def exec_module(self, module):
        pass

sys.meta_path.insert(0, GrpcAsMavsdk())
example = sys.argv[1]
sys.argv = [example]
runpy.run_path(example, run_name="__main__")
"""


@dataclass
class Run:
    """One example's run: its exit code and output, the FC's log, what it measured."""

    code: int
    output: str
    wall_s: float  # the example's run, wall
    sim_s: float  # and the sim time the vehicle flew meanwhile
    texts: list[tuple[float, int, str]]  # (sim s, severity, text)
    t_s: np.ndarray
    truth: np.ndarray  # (n, 12) the plant's state at each control tick
    armed: np.ndarray
    mode: np.ndarray  # (n, 2) PX4 main and sub mode

    def max_tilt_deg(self) -> float:
        x = self.truth[np.isfinite(self.truth).all(axis=1)]
        c = np.cos(x[:, X_PHI]) * np.cos(x[:, X_THETA])
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))).max())

    def bad_texts(self) -> list[tuple[float, int, str]]:
        return [t for t in self.texts if t[1] <= ml.MAV_SEVERITY_CRITICAL or BAD_WORDS.search(t[2])]

    def summary(self) -> str:
        x = self.truth[np.isfinite(self.truth).all(axis=1)]
        end = "armed" if self.armed[-1] else "disarmed"
        return (f"exit {self.code}; the example ran {self.wall_s:.1f} s wall, "
                f"{self.sim_s:.1f} s sim; the log {self.t_s[-1] - self.t_s[0]:.0f} s sim; "
                f"max tilt {self.max_tilt_deg():.1f} deg, max altitude {x[:, X_Z].max():.1f} m, "
                f"max horizontal speed {np.hypot(x[:, X_DX], x[:, X_DY]).max():.1f} m/s; "
                f"ends {end} at ({x[-1, X_X]:.1f}, {x[-1, X_Y]:.1f}, {x[-1, X_Z]:.1f}) m ENU")


def api_port_free() -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", API_PORT))
        except OSError:
            return False
    return True


def run_example(name: str, tmp_path: Path, deadline_s: float, landed_within_s: float,
                until: str | None = None, speed: float = 1.0) -> Run:
    """`quad-sitl up` at ``speed`` with paper-pso.parm, the example against it (ended with
    its mavsdk_server, by process group, if it outlives ``deadline_s`` or once it printed a
    line holding ``until``), then up to ``landed_within_s`` for the FC to report itself
    disarmed; the FC's log read."""
    assert api_port_free(), f"UDP port {API_PORT} is taken: the examples need it"
    shim = tmp_path / "grpc_as_mavsdk.py"
    shim.write_text(SHIM)
    watch = GcsWatch(ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190))
    proc, lines = start_up("--gains", str(GAINS), "--speed", str(speed), "--api-base",
                           str(API_PORT),
                           "--gcs-target", f"127.0.0.1:{watch.link.port}", "--state-dir",
                           str(tmp_path / "sitl"))
    try:
        logs = [m.group(1) for line in lines if (m := re.search(r"; log (\S+);", line))]
        assert len(logs) == 1 and any("SITL up" in line for line in lines), "".join(lines)
        t0, sim0 = time.monotonic(), watch.sim_now()
        ex = runner.spawn(name, [str(EXAMPLES / name)], script=shim, merge_stderr=True,
                          cwd=tmp_path, new_session=True)
        code = wait_example(ex, deadline_s, until)
        ex.stop(10.0)
        paced = (time.monotonic() - t0, watch.sim_now() - sim0)
        watch.wait_disarmed(landed_within_s)
    finally:
        stop_up(proc)
        watch.close()
        watch.link.close()
    return read_run(Path(logs[0]), code, ex.tail(400), paced, watch.texts)


def wait_example(ex: runner.Child, deadline_s: float, until: str | None) -> int:
    """The example's exit code; -9 once it is killed, with its mavsdk_server (by process
    group), at ``deadline_s`` or after a line holding ``until``."""
    end = time.monotonic() + deadline_s
    while (code := ex.proc.poll()) is None and time.monotonic() < end:
        if until is not None and any(until in line for line in ex.lines()):
            break
        time.sleep(0.1)
    if code is None:
        os.killpg(ex.proc.pid, signal.SIGKILL)  # the example and its mavsdk_server
        ex.proc.wait(10.0)
        code = -9
    return code


class GcsWatch:
    """What the FC sends to the GCS port, read on a thread: its STATUSTEXTs (sim s,
    severity, text), whether it is armed, and (wall, sim) pairs from its LOCAL_POSITION_NED
    (the pacing actually flown)."""

    def __init__(self, link: ml.UdpLink) -> None:
        self.link, self.texts, self.armed = link, [], None
        self.clock: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sim_s = 0.0
        while not self._stop.is_set():
            for m, _ in self.link.recv(0.1):
                if m.get_srcSystem() != 1:
                    continue
                kind = m.get_type()
                if kind == "LOCAL_POSITION_NED":
                    sim_s = m.time_boot_ms * 1e-3
                    self.clock.append((time.monotonic(), sim_s))
                elif kind == "STATUSTEXT":
                    self.texts.append((sim_s, int(m.severity), str(m.text)))
                elif kind == "HEARTBEAT":
                    self.armed = bool(m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)

    def sim_now(self) -> float:
        return self.clock[-1][1] if self.clock else math.nan

    def wait_disarmed(self, within_s: float) -> None:
        """Until a HEARTBEAT says disarmed, or ``within_s`` passed: the caller's assertions
        on the log say which."""
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline and self.armed is not False:
            time.sleep(0.2)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def read_run(log_path: Path, code: int, output: str, paced: tuple[float, float],
             texts: list[tuple[float, int, str]]) -> Run:
    log = read_flight_log(log_path)
    assert log.truth is not None
    mode = np.column_stack([log.column("main_mode")[:, 0], log.column("sub_mode")[:, 0]])
    return Run(code, output, paced[0], paced[1], texts, log.t_s, log.truth,
               log.column("armed")[:, 0] > 0.5, mode)


def check_common(run: Run) -> np.ndarray:
    """What both examples must show; the plant's states (n, 12) where the log has them."""
    print(f"\n{run.summary()}\ntexts: {[t[2] for t in run.texts]}")
    assert run.code == 0, f"the example exited {run.code}:\n{run.output}"
    assert run.armed.any(), "never armed"
    tilt = run.max_tilt_deg()
    assert tilt <= TILT_LIMIT_DEG, f"tilt reached {tilt:.1f} deg; {run.summary()}"
    assert not run.bad_texts(), f"failsafe or crash texts: {run.bad_texts()}"
    return run.truth[np.isfinite(run.truth).all(axis=1)]


def in_mode(run: Run, mode: tuple[int, int]) -> np.ndarray:
    return (run.mode[:, 0] == mode[0]) & (run.mode[:, 1] == mode[1])


def test_mission_py_flies_its_corners_and_returns_home(tmp_path: Path) -> None:
    run = run_example("mission.py", tmp_path, deadline_s=200.0, landed_within_s=20.0,
                      speed=3.0)
    x = check_common(run)
    out = run.output
    assert "-- Starting mission" in out and "Mission progress: 3/3" in out, out
    assert in_mode(run, MISSION).any(), "never flew in MISSION"
    home = x[np.argmax(run.armed)]
    assert x[:, X_Z].max() > 20.0, "never reached the mission's 25 m"
    # The example ends when MAVSDK reports the vehicle on the ground; the FC then disarms.
    assert not run.armed[-1], f"still armed at the end: {run.summary()}"
    assert any("Landing detected" in t[2] for t in run.texts), run.texts
    off_m = math.hypot(x[-1, X_X] - home[X_X], x[-1, X_Y] - home[X_Y])
    assert off_m < 2.0, f"landed {off_m:.1f} m from home"
    assert x[-1, X_Z] < 0.3, f"ended at {x[-1, X_Z]:.2f} m"


def test_offboard_attitude_py_climbs_rolls_and_lands(tmp_path: Path) -> None:
    """The example ends by asking for LAND from its climb; a LAND from there takes minutes
    (MPC_LAND_SPEED), so the run watches OBSERVE_LAND_S of it: by then the vehicle has
    braked, is level and descends in LAND, or has landed and disarmed."""
    run = run_example("offboard_attitude.py", tmp_path, deadline_s=90.0,
                      landed_within_s=OBSERVE_LAND_S)
    x = check_common(run)
    out = run.output
    assert "-- Stopping offboard" in out and "failed" not in out, out
    assert in_mode(run, OFFBOARD).any(), "never flew in offboard"
    assert x[:, X_Z].max() > 5.0, "the thrust steps did not climb"
    if run.armed[-1]:
        tilt_end = np.degrees(np.arccos(np.cos(x[-1, X_PHI]) * np.cos(x[-1, X_THETA])))
        assert in_mode(run, LAND)[-1], f"armed, not in LAND: {run.mode[-1]}"
        assert tilt_end < 10.0 and abs(x[-1, X_DZ]) < 3.0, run.summary()
    else:
        assert any("Landing detected" in t[2] for t in run.texts), run.texts
        assert x[-1, X_Z] < 0.3, f"disarmed at {x[-1, X_Z]:.2f} m"



def test_geofence_py_is_refused_by_mavsdk_server_itself(tmp_path: Path) -> None:
    """geofence.py uploads an inclusion square of +-0.0001 deg around home together with
    Circle(Point(0, 0), 0), which its comment calls the way to send no circle. The FC takes
    that (tests/protocol/test_fence_protocol.py replays the items as MAVSDK puts them on the
    wire), but the mavsdk_server that mavsdk-grpc 4.0.5 ships refuses a zero radius itself,
    with INVALID_ARGUMENT, before any MAVLink is sent: measured with a bare listener in
    place of the vehicle, this GeofenceData sends no MISSION_COUNT, the same with radius 10
    sends MISSION_COUNT 5 and its five items. So the unmodified example cannot complete
    against any vehicle with this MAVSDK; this test pins that the refusal is MAVSDK's (the FC
    never saw an upload), and fails once a MAVSDK sends the upload: then it must pass with
    the circle stored as none."""
    # After the refusal the example's process does not exit (its mavsdk_server lives on):
    # it is ended once it has printed the error.
    run = run_example("geofence.py", tmp_path, deadline_s=30.0, landed_within_s=0.0,
                      until="GeofenceError")
    print(f"\n{run.summary()}\ntexts: {[t[2] for t in run.texts]}")
    assert "Geofence uploaded!" not in run.output
    assert "GeofenceError: INVALID_ARGUMENT" in run.output, run.output
    fence_texts = [t for t in run.texts if "eofence" in t[2] or "fence" in t[2]]
    assert fence_texts == [], fence_texts  # the FC got no upload, so said nothing
    assert not list((tmp_path / "sitl").rglob("fence.json"))  # and stored none
    assert not run.armed.any()


def _stored(tmp_path: Path, name: str) -> Path:
    found = list((tmp_path / "sitl").rglob(name))
    assert len(found) == 1, found
    return found[0]


def test_mission_raw_py_uploads_its_mission(tmp_path: Path) -> None:
    """mission_raw.py uploads two MAV_FRAME_GLOBAL_RELATIVE_ALT waypoints at 30 m through
    MissionRaw: the FC takes them as given."""
    from fc.vehicle.stores import MissionStore

    run = run_example("mission_raw.py", tmp_path, deadline_s=60.0, landed_within_s=0.0)
    print(f"\n{run.summary()}\ntexts: {[t[2] for t in run.texts]}")
    assert run.code == 0, f"the example exited {run.code}:\n{run.output}"
    assert "-- Uploading mission" in run.output and "-- Done" in run.output, run.output
    mission = MissionStore(_stored(tmp_path, "mission.json")).get()
    assert [i.command for i in mission] == [16] * 2
    assert all(i.alt_m == pytest.approx(30.0) for i in mission)


def test_mission_import_py_uploads_the_plans_mission_and_rally_points(tmp_path: Path) -> None:
    """mission_import.py imports MAVSDK-Python's example-mission.plan (a QGC plan: take-off,
    waypoints, two rally points) with import_qgroundcontrol_mission and uploads its mission
    and its rally points: both are taken (run from a directory holding the plan, as the
    example expects)."""
    from fc.vehicle.stores import MissionStore, RallyStore

    shutil.copy(EXAMPLES / "example-mission.plan", tmp_path / "example-mission.plan")
    run = run_example("mission_import.py", tmp_path, deadline_s=60.0, landed_within_s=0.0)
    print(f"\n{run.summary()}\ntexts: {[t[2] for t in run.texts]}")
    assert run.code == 0, f"the example exited {run.code}:\n{run.output}"
    assert "Mission uploaded" in run.output, run.output
    m = re.search(r"(\d+) mission items and\s*(\d+) rally items imported", run.output)
    assert m is not None, run.output
    mission = MissionStore(_stored(tmp_path, "mission.json")).get()
    assert len(mission) == int(m.group(1)) and mission[0].command == 22  # take-off first
    rally = RallyStore(_stored(tmp_path, "rally.json")).get()
    assert len(rally) == int(m.group(2)) == 2
    assert rally[0][:2] == pytest.approx((47.3975777095593, 8.545262530782963), abs=1e-6)
