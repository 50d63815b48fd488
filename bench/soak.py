"""An hour-long soak (issue 26, item 4): one vehicle in real time, flown back to back under
churn and faults, sampled once a minute.

    python bench/soak.py [--minutes 60] [--seed 1] [--out DIR] [--table FILE.md]

The vehicle is the one `quad-sitl up` starts (our plant with PX4-Gazebo-like sensors, the
FC on the EKF, telemetry through a Zenoh router), but in the FC's own real-time loop
(``--realtime``, the loop whose jitter the README reports) and with its processes started
here: ``up`` ends when any child exits, and the soak kills the plant on purpose. Between
plant and FC sits the fault proxy (tests/udp_proxy.py: drops, duplicates, delays and so
reorders datagrams both ways); the plant is killed (SIGKILL) and started again on the same
port now and then, once in the air (that flight is the one deliberately faulted one).

Meanwhile: ground stations come and go every few seconds on the FC's client port
(pymavlink, MAVSDK, MAVProxy, each its own process); a fuzzer (tests/netfuzz.py) sends a
steady stream of random and hostile MAVLink at that port; once the state directory's disk
"fills": RLIMIT_FSIZE of the FC process is lowered to one byte, so every write that grows
a file fails (EFBIG, where a full disk says ENOSPC) for that process alone. (The machine is
shared: filling its real filesystem would fill the other users' disk too, and a tmpfs
needs root.) The limit is lifted after FILL_S and the FC rebooted, as a user would after
freeing space; the log stopped at the fill stays as it was written.

Per minute it records missions flown and completed, failsafes (STATUSTEXT at CRITICAL or
worse) and why, worst tilt, RSS / fds / threads of the FC and the plant (/proc), Zenoh
sessions (TCP connections established to the router's port), log bytes, and the control
ticks' overruns and p99 jitter (the FC's tick times, ``--tick-times``). At the end it
checks the done-means of the issue and writes ``summary.json`` and a Markdown table.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import os
import random
import resource
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from common import mavlink as ml  # noqa: E402
from common.errors import QuadError  # noqa: E402
from common.frames import DEFAULT_HOME, enu_to_geodetic  # noqa: E402
from common.mavlink.modes import HOLD, OFFBOARD, RTL  # noqa: E402
from groundstation.gcs.client import MavClient  # noqa: E402
from groundstation.sitl import runner  # noqa: E402
from missions.model import MissionItem  # noqa: E402

PERIOD_S = 1.0 / 500  # CTRL_RATE_HZ's default: the tick the jitter is measured against
FILL_S = 20.0  # how long the disk stays full
ARMABLE_S = 90.0  # the longest wait for the pre-arm bit (EKF alignment after a restart)
FLIGHT_S = 240.0  # the longest a flight may take
VISIT_EVERY_S = 6.0  # a ground station arrives this often
MAVPROXY_EXIT_S = 30.0  # MAVProxy's own time to unload its modules after `exit`
FUZZ_RATE_HZ = 20.0
SOAK_PARAM = "NAV_SETTLE_S"  # set once a minute: the store check's witness
LINK = ("--loss", "0.01", "--dup", "0.01", "--jitter-s", "0.002")  # the fault proxy's faults
TMPFS_MIB = 1536  # the state dir's filesystem: an hour's logs (about 10 MB a minute) and room
# The README's real-time figure (500 Hz, p99 |period - nominal| 0.33-0.59 ms, bench_sitl):
# its upper end is the goal the soak's p99 must meet.
JITTER_GOAL_MS = 0.59
PREARM = int(ml.MAV_SYS_STATUS_PREARM_CHECK)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mount_tmpfs(path: Path) -> bool:
    """The state dir on a tmpfs of its own (TMPFS_MIB), so filling it fills nobody else's
    disk; False where mounting is not permitted (not root)."""
    if os.geteuid() != 0 or not Path("/bin/mount").exists():
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_MIB}m,mode=0755",
                           "soak-state", str(path)], capture_output=True, timeout=30)
    return done.returncode == 0


# --- the processes ------------------------------------------------------------------------

class Rig:
    """Router, plant, fault proxy and FC, started here and stopped by PID."""

    def __init__(self, out: Path, seed: int, driver_port: int) -> None:
        self.out, self.seed = out, seed
        self.vdir = out / "vehicle1"
        self.vdir.mkdir(parents=True, exist_ok=True)
        self.tmpfs = mount_tmpfs(self.vdir)
        self.children: list[runner.Child] = []
        self.dead: list[runner.Child] = []  # stopped plants, kept for their stderr
        self.hub_port = free_tcp_port()
        self.plant_port = free_port()
        self.tick_file = out / "tick-times.f64"
        try:
            self._start_all(driver_port)
        except BaseException:
            self.stop()
            self.unmount()
            raise

    def _start_all(self, driver_port: int) -> None:
        self.hub = self._start("zenoh-hub", ["groundstation.telemetry.router", "--listen",
                                             f"tcp/127.0.0.1:{self.hub_port}"])
        self.plant = self._start_plant()
        self.proxy = self._start("proxy", ["tests.udp_proxy", "--target",
                                           f"127.0.0.1:{self.plant_port}", *LINK,
                                           "--seed", str(self.seed)])
        self.fc = self._start("fc", [
            "fc", "--realtime", "--plant", f"127.0.0.1:{self.proxy.ready['port']}",
            "--sysid", "1", "--gcs-target", f"127.0.0.1:{driver_port}", "--api-target", "none",
            "--listen", "0", "--state-dir", str(self.vdir), "--estimator", "ekf",
            "--tick-times", str(self.tick_file), "--telemetry", "zenoh", "--zenoh-mode",
            "client", "--zenoh-connect", f"tcp/127.0.0.1:{self.hub_port}",
            "--zenoh-listen", "none"])
        self.listen = int(self.fc.ready["listen"])

    def _start(self, name: str, args: list[str]) -> runner.Child:
        child = runner.start(name, args, self.out, timeout_s=120.0)
        self.children.append(child)
        return child

    def _start_plant(self) -> runner.Child:
        # Each plant its own name, so its stderr file is its own (a restart keeps the last).
        self.plants = getattr(self, "plants", 0) + 1
        return self._start(f"plant{self.plants}", [
            "sim_plant", "--port", str(self.plant_port), "--realtime", "--sensors",
            "px4-gazebo", "--sensor-seed", str(self.seed)])

    def restart_plant(self, down_s: float) -> None:
        """SIGKILL the plant (no goodbye), wait ``down_s``, start a new one on its port."""
        old = self.plant
        os.kill(old.pid, signal.SIGKILL)
        old.wait_exit(5.0)
        self.children.remove(old)
        self.dead.append(old)
        time.sleep(down_s)
        self.plant = self._start_plant()

    def disk_full(self, full: bool) -> None:
        """Fill the state dir's filesystem (its own tmpfs) to the last byte, or free it; with
        no tmpfs, the FC's writes that grow a file fail (RLIMIT_FSIZE, EFBIG) instead."""
        if not self.tmpfs:
            hard = resource.prlimit(self.fc.pid, resource.RLIMIT_FSIZE)[1]
            resource.prlimit(self.fc.pid, resource.RLIMIT_FSIZE, (1 if full else hard, hard))
            return
        filler = self.vdir / "filler.bin"
        if not full:
            filler.unlink(missing_ok=True)
            return
        chunk = b"\0" * (1 << 20)
        with open(filler, "wb", buffering=0) as f:
            for _ in range(TMPFS_MIB + 1):  # bounded: the filesystem's size
                try:
                    f.write(chunk)
                except OSError:
                    break
            for _ in range(1 << 20):  # the last partial MiB, in small bites
                try:
                    f.write(chunk[:512])
                except OSError:
                    break

    def keep_state(self) -> None:
        """A copy of the state dir (stores, logs) beside the results, the filler left out."""
        shutil.copytree(self.vdir, self.out / "state", dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("filler.bin"))

    def unmount(self) -> None:
        if self.tmpfs:
            subprocess.run(["umount", str(self.vdir)], timeout=30, check=False)

    def stop(self) -> None:
        for child in reversed(self.children):  # the FC first, the router last
            child.stop()

    def stderr_texts(self) -> dict[str, str]:
        return {f"{c.name}-{c.pid}": c.stderr_now() for c in self.children + self.dead}


def proc_sample(pid: int) -> dict[str, float]:
    """RSS (MiB), open fds and threads of a process, from /proc."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return {"rss_mib": math.nan, "fds": math.nan, "threads": math.nan}
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {"rss_mib": int(fields["VmRSS"].split()[0]) / 1024.0, "fds": float(fds),
            "threads": float(fields["Threads"].strip())}


def tcp_sessions(port: int) -> int:
    """TCP connections established to 127.0.0.1:``port`` (state 01 in /proc/net/tcp)."""
    n = 0
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        cols = line.split()
        local = cols[1].split(":")
        if int(local[1], 16) == port and cols[3] == "01":
            n += 1
    return n


# --- what the driver hears ----------------------------------------------------------------

@dataclass
class Minute:
    flown: int = 0
    completed: int = 0
    faulted: int = 0
    failsafes: list[str] = field(default_factory=list)
    worst_tilt_deg: float = 0.0
    visitors: int = 0
    events: list[str] = field(default_factory=list)


class Recorder:
    """Every message the driver receives passes here: texts, tilt, the pre-arm bit."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.minute = Minute()
        # (monotonic s, severity, text), the newest; the fuzzer's refusals are most of them
        self.texts: collections.deque[tuple[float, int, str]] = collections.deque(maxlen=5000)
        self._chunk_id = 0
        self.flight_texts: list[tuple[int, str]] = []  # since the flight's arm
        self.armable = False
        self.pos_ned = (math.nan, math.nan, math.nan)
        self.last_mission: tuple[MissionItem, ...] = ()  # the last one uploaded

    def on_message(self, m: Any) -> None:
        t = m.get_type()
        if t == "ATTITUDE":
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(m.roll)
                                                        * math.cos(m.pitch)))))
            with self.lock:
                self.minute.worst_tilt_deg = max(self.minute.worst_tilt_deg, tilt)
        elif t == "STATUSTEXT":
            self._on_text(int(m.severity), str(m.text), int(m.id), int(m.chunk_seq))
        elif t == "SYS_STATUS":
            self.armable = bool(m.onboard_control_sensors_health & PREARM)
        elif t == "LOCAL_POSITION_NED":
            self.pos_ned = (float(m.x), float(m.y), float(m.z))

    def _on_text(self, severity: int, text: str, chunk_id: int, chunk_seq: int) -> None:
        """Keep a text (a long one's later chunks joined to its first)."""
        with self.lock:
            if chunk_id and chunk_id == self._chunk_id and chunk_seq > 0 and self.texts:
                ts, sev, head = self.texts.pop()
                self.texts.append((ts, sev, head + text))
                self.flight_texts[-1:] = [(sev, head + text)]
                if sev <= ml.MAV_SEVERITY_CRITICAL and self.minute.failsafes:
                    self.minute.failsafes[-1] += text
                return
            self._chunk_id = chunk_id
            self.texts.append((time.monotonic(), severity, text))
            self.flight_texts.append((severity, text))
            if severity <= ml.MAV_SEVERITY_CRITICAL:
                self.minute.failsafes.append(text)

    def event(self, what: str) -> None:
        with self.lock:
            self.minute.events.append(what)

    def take_minute(self) -> Minute:
        with self.lock:
            m, self.minute = self.minute, Minute()
        return m

    def count(self, completed: bool, faulted: bool) -> None:
        with self.lock:
            self.minute.flown += 1
            self.minute.completed += int(completed)
            self.minute.faulted += int(faulted)


# --- flights ------------------------------------------------------------------------------

def pump(client: MavClient, seconds: float) -> None:
    """Listen (and say we are here) for ``seconds``."""
    try:
        client.wait_for(lambda m: False, seconds, "nothing")
    except QuadError:
        pass


def wait_ready(client: MavClient, timeout_s: float = ARMABLE_S) -> bool:
    """True once SYS_STATUS's pre-arm bit says the vehicle may arm."""
    try:
        client.wait_for(lambda m: m.get_type() == "SYS_STATUS" and bool(
            m.onboard_control_sensors_health & PREARM), timeout_s, "ready to arm")
    except QuadError:
        return False
    return True


def wait_landed(client: MavClient, timeout_s: float = FLIGHT_S) -> bool:
    try:
        client.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                        and not (m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED), timeout_s,
                        "disarmed")
    except QuadError:
        return False
    return True


def seeded_mission(rng: random.Random) -> tuple[MissionItem, ...]:
    """Take off, two or three waypoints 12-20 m out (beyond NAV_ACC_RAD), land at home."""
    h = DEFAULT_HOME
    alt = rng.uniform(4.0, 8.0)
    items = [MissionItem(ml.MAV_CMD_NAV_TAKEOFF, lat_deg=h.lat_deg, lon_deg=h.lon_deg,
                         alt_m=alt)]
    for _ in range(rng.randint(2, 3)):
        bearing, dist = rng.uniform(0.0, 2 * math.pi), rng.uniform(12.0, 20.0)
        lat, lon, _ = enu_to_geodetic(dist * math.sin(bearing), dist * math.cos(bearing), alt, h)
        items.append(MissionItem(ml.MAV_CMD_NAV_WAYPOINT, lat_deg=lat, lon_deg=lon, alt_m=alt))
    items.append(MissionItem(ml.MAV_CMD_NAV_LAND, lat_deg=h.lat_deg, lon_deg=h.lon_deg,
                             alt_m=0.0))
    return tuple(items)


@dataclass
class Flight:
    kind: str
    completed: bool
    faulted: bool
    why: str
    wall_s: float


def _verdict(rec: Recorder, landed: bool, extra_ok: bool, need: str | None) -> tuple[bool, str]:
    """Completed: landed and disarmed, no CRITICAL text in the flight, ``need`` said."""
    with rec.lock:
        texts = [t for _, t in rec.flight_texts]
        bad = [t for sev, t in rec.flight_texts if sev <= ml.MAV_SEVERITY_CRITICAL]
    if not landed:
        return False, "not disarmed in time"
    if bad:
        return False, "; ".join(bad[:3])
    if need is not None and not any(need in t for t in texts):
        return False, f"no {need!r}"
    return extra_ok, "" if extra_ok else "target not reached"


def fly_mission(client: MavClient, rec: Recorder, rng: random.Random,
                fault: Callable[[], None] | None = None) -> tuple[bool, str]:
    mission = seeded_mission(rng)
    client.mission_upload(mission)
    rec.last_mission = mission
    if not wait_ready(client):
        return False, "never ready to arm"
    rec.flight_texts.clear()
    client.arm()
    client.mission_start()
    if fault is not None:
        pump(client, 8.0)
        fault()
    return _verdict(rec, wait_landed(client), True, "Mission finished, landed")


def _go_to(client: MavClient, rec: Recorder, target: tuple[float, float, float],
           timeout_s: float) -> bool:
    """Stream the offboard target at 20 Hz until within 1 m (or the deadline)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        client.goto_local_ned(target, 0.0)
        pump(client, 0.05)
        if math.dist(rec.pos_ned, target) < 1.0:
            return True
    return False


def fly_offboard(client: MavClient, rec: Recorder, rng: random.Random) -> tuple[bool, str]:
    if not wait_ready(client):
        return False, "never ready to arm"
    rec.flight_texts.clear()
    start = rec.pos_ned
    first = (start[0], start[1], -rng.uniform(3.0, 6.0))
    for _ in range(10):
        client.goto_local_ned(first, 0.0)
        pump(client, 0.05)
    client.arm()
    client.set_mode(*OFFBOARD)
    reached = _go_to(client, rec, first, 30.0)
    for _ in range(2):
        target = (start[0] + rng.uniform(-8, 8), start[1] + rng.uniform(-8, 8),
                  -rng.uniform(3.0, 6.0))
        reached = _go_to(client, rec, target, 30.0) and reached
    client.land()
    return _verdict(rec, wait_landed(client), reached, None)


def fly_modes(client: MavClient, rec: Recorder, rng: random.Random) -> tuple[bool, str]:
    """Take off, HOLD, RTL: three mode switches and a landing."""
    if not wait_ready(client):
        return False, "never ready to arm"
    rec.flight_texts.clear()
    alt = rng.uniform(3.0, 6.0)
    client.arm()
    client.takeoff(alt)
    deadline = time.monotonic() + 40.0
    while time.monotonic() < deadline and not -rec.pos_ned[2] > alt - 0.7:
        pump(client, 0.1)
    climbed = -rec.pos_ned[2] > alt - 0.7
    client.set_mode(*HOLD)
    pump(client, rng.uniform(2.0, 5.0))
    client.set_mode(*RTL)
    return _verdict(rec, wait_landed(client), climbed, None)


# --- churn: ground stations, the fuzzer ---------------------------------------------------

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
VISITS = ("pymavlink", "mavsdk", "mavproxy")


def visit(kind: str, port: int, seconds: float) -> int:
    """One ground station (its own process) on the FC's client port: hear the vehicle,
    ask something, leave. Prints ``VISIT ok`` once it heard the vehicle."""
    deadline = time.monotonic() + seconds
    if kind == "mavsdk":
        import mavsdk

        cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
        m = mavsdk.Mavsdk(cfg)
        m.add_any_connection(f"udpout://127.0.0.1:{port}")
        while time.monotonic() < deadline:
            if any(s.has_autopilot() for s in m.get_systems()):
                print("VISIT ok", flush=True)
                break
            time.sleep(0.2)
        time.sleep(max(0.0, deadline - time.monotonic()))
        m.destroy()
        return 0
    from pymavlink import mavutil

    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=random.randint(
        200, 250), source_component=190)
    heard = False
    while time.monotonic() < deadline:
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        msg = c.recv_match(blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcSystem() == 1 and not heard:
            heard = True
            print("VISIT ok", flush=True)
            c.mav.param_request_read_send(1, 1, b"SMC_K_Z", -1)
    c.close()
    return 0


class Churn:
    """Ground stations arriving every VISIT_EVERY_S and the fuzzer's stream, in threads."""

    def __init__(self, rig: Rig, rec: Recorder, seed: int) -> None:
        self.rig, self.rec = rig, rec
        self.rng = random.Random(seed)
        self.stop_flag = threading.Event()
        self.visits = {"started": 0, "heard": 0, "hung_on_exit": 0}
        self.tracebacks: list[str] = []
        self.fuzz_sent = 0
        self.threads = [threading.Thread(target=self._visitors, name="visitors", daemon=True),
                        threading.Thread(target=self._fuzz, args=(seed,), name="fuzz",
                                         daemon=True)]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def stop(self) -> None:
        self.stop_flag.set()
        for t in self.threads:
            t.join(30.0)

    def _spawn(self, kind: str, stay_s: float) -> runner.Child:
        port = self.rig.listen
        if kind == "mavproxy":
            wd = self.rig.out / "mavproxy"
            wd.mkdir(exist_ok=True)
            return runner.spawn("mavproxy", [f"--master=udpout:127.0.0.1:{port}",
                                             "--state-basedir", str(wd), "--default-modules",
                                             "cmdlong,param,wp,arm,mode,misc"],
                                script=MAVPROXY, stdin=True, merge_stderr=True, cwd=wd,
                                env={"HOME": str(wd)})
        return runner.spawn(f"visit-{kind}", ["visit", kind, str(port), f"{stay_s:.1f}"],
                            script=Path(__file__))

    def _visitors(self) -> None:
        n = 0
        while not self.stop_flag.wait(VISIT_EVERY_S):
            kind, stay_s = VISITS[n % len(VISITS)], self.rng.uniform(3.0, 8.0)
            n += 1
            child = self._spawn(kind, stay_s)
            self.visits["started"] += 1
            with self.rec.lock:
                self.rec.minute.visitors += 1
            if kind == "mavproxy":  # leaves as a user does: `exit`, then the terminal closes
                self.stop_flag.wait(stay_s)
                child.send_line("exit")
                child.close_stdin()
                if child.wait_exit(MAVPROXY_EXIT_S) is None:
                    # MAVProxy's own second-signal path prints a traceback: a hang is the
                    # finding, said as such.
                    self.visits["hung_on_exit"] += 1
                    child.stop()
            elif child.wait_exit(stay_s + 30.0) is None:
                child.stop()
            out = "\n".join(child.lines()) + child.stderr_now()
            self.visits["heard"] += int("VISIT ok" in out or "Detected vehicle" in out
                                        or "online system 1" in out)
            if "Traceback" in out and len(self.tracebacks) < 20:
                self.tracebacks.append(f"{kind}: {out[out.index('Traceback') - 200:][:1500]}")

    def _fuzz(self, seed: int) -> None:
        sys.path.insert(0, str(ROOT))
        from tests.netfuzz import NetFuzzer

        fz = NetFuzzer(("127.0.0.1", self.rig.listen), seed)
        try:
            while not self.stop_flag.is_set():
                fz.run(int(FUZZ_RATE_HZ * 10), 10.0, self.stop_flag.is_set)
                fz.replies.clear()  # bounded: the replies are not checked here
            self.fuzz_sent = sum(fz.sent.values())
        finally:
            fz.close()


# --- the minute sampler -------------------------------------------------------------------

def json_rows(out: Path) -> list[dict[str, Any]]:
    """The minutes a run wrote (``minutes.jsonl``)."""
    return [json.loads(line) for line in (out / "minutes.jsonl").read_text().splitlines()]


def log_bytes(vdir: Path) -> int:
    return sum(p.stat().st_size for p in (vdir / "logs").glob("*.tlog"))


class Sampler:
    """Once a minute: the recorder's minute and the processes' figures, as a JSON line."""

    def __init__(self, rig: Rig, rec: Recorder, minute_s: float) -> None:
        self.rig, self.rec, self.minute_s = rig, rec, minute_s
        self.rows: list[dict[str, Any]] = []
        self.stop_flag = threading.Event()
        self.thread = threading.Thread(target=self._run, name="sampler", daemon=True)
        self.t0 = time.monotonic()

    def start(self) -> None:
        self.t0 = time.monotonic()
        self.thread.start()

    def stop(self) -> None:
        self.stop_flag.set()
        self.thread.join(10.0)
        self.sample()  # the last, partial minute

    def _run(self) -> None:
        while not self.stop_flag.wait(self.minute_s - (time.monotonic() - self.t0)
                                      % self.minute_s):
            self.sample()

    def sample(self) -> None:
        m = self.rec.take_minute()
        fc, plant = proc_sample(self.rig.fc.pid), proc_sample(self.rig.plant.pid)
        row = {"minute": len(self.rows) + 1, "t_mono_s": time.monotonic(),
               "flown": m.flown, "completed": m.completed, "faulted": m.faulted,
               "failsafes": m.failsafes, "worst_tilt_deg": round(m.worst_tilt_deg, 2),
               "visitors": m.visitors, "events": m.events,
               **{f"fc_{k}": v for k, v in fc.items()},
               **{f"plant_{k}": v for k, v in plant.items()},
               "zenoh_sessions": tcp_sessions(self.rig.hub_port),
               "log_bytes": log_bytes(self.rig.vdir)}
        self.rows.append(row)
        with open(self.rig.out / "minutes.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")


# --- the schedule -------------------------------------------------------------------------

def schedule(total_s: float) -> list[tuple[float, str]]:
    """When (s from the start) each fault comes: the plant killed on the ground about every
    12 minutes (at least once), once in the air (runs of 20 min or more), the disk full once,
    and a reboot on the ground about every 15 minutes (runs of 15 min or more: whether one
    leaves anything behind shows in the per-minute fds and RSS)."""
    events = [(total_s * 0.4, "disk_full")]
    events += [(total_s * (i + 0.75) / (total_s // 900 + 0.5), "reboot")
               for i in range(int(total_s // 900))]
    n_ground = max(1, int(total_s // 720))
    events += [(total_s * (i + 0.5) / (n_ground + 0.5) * 0.9, "plant_ground")
               for i in range(n_ground)]
    if total_s >= 1200:
        events.append((total_s * 0.6, "plant_air"))
    return sorted(events)


def reboot(client: MavClient, rec: Recorder, what: str) -> None:
    """Reboot the vehicle and wait until it is ready to arm again (or say it is not)."""
    client.reboot()
    pump(client, 3.0)
    if not wait_ready(client):
        rec.event(f"not ready after {what}")


def recover(client: MavClient, rec: Recorder, why: str) -> None:
    """Ready to arm again: wait, then reboot if it does not come (the user's way)."""
    if wait_ready(client, 30.0):
        return
    rec.event(f"reboot ({why})")
    if not wait_landed(client, 1.0):
        client.disarm(force=True)
    reboot(client, rec, "the reboot")


def fill_disk(rig: Rig, client: MavClient, rec: Recorder, out: dict[str, Any]) -> None:
    """The disk full for FILL_S: a parameter set and a mission upload tried meanwhile (their
    answers kept), then space freed and the FC rebooted (its log stopped at the fill)."""
    rig.disk_full(True)
    rec.event("disk full")
    try:
        for what, act in (("param_set", lambda: client.param_set(SOAK_PARAM, 0.25)),
                          ("mission_upload", lambda: client.mission_upload(
                              rec.last_mission or seeded_mission(random.Random(0))))):
            try:
                act()
                out[what] = "accepted"
            except QuadError as exc:
                out[what] = f"refused: {exc}"
        pump(client, FILL_S)
        with rec.lock:  # what the FC said of the disk (not the fuzzer's refusals)
            out["texts"] = [t for ts, _, t in rec.texts if ts > time.monotonic() - FILL_S - 10
                            and any(w in t for w in ("disk", "space", "saved", "Log"))]
    finally:
        rig.disk_full(False)
    rec.event("disk freed, reboot")
    reboot(client, rec, "the disk fill's reboot")


# --- the run ------------------------------------------------------------------------------

FLIGHTS: dict[str, Callable[[MavClient, Recorder, random.Random], tuple[bool, str]]] = {
    "mission": fly_mission, "offboard": fly_offboard, "modes": fly_modes}


@dataclass
class Run:
    rig: Rig
    client: MavClient
    rec: Recorder
    rng: random.Random
    flights: list[Flight] = field(default_factory=list)
    witness: float | None = None  # the soak parameter's last value set outside the fill
    fill: dict[str, Any] = field(default_factory=dict)


def set_witness(run: Run) -> None:
    value = round(run.rng.uniform(0.5, 1.5), 3)
    run.client.param_set(SOAK_PARAM, value)
    run.witness = value


def fly_one(run: Run, kind: str, fault: Callable[[], None] | None = None) -> None:
    t0 = time.monotonic()
    try:
        if fault is not None:
            ok, why = fly_mission(run.client, run.rec, run.rng, fault)
        else:
            ok, why = FLIGHTS[kind](run.client, run.rec, run.rng)
    except QuadError as exc:
        ok, why = False, f"{type(exc).__name__}: {exc}"
    run.flights.append(Flight(kind, ok, fault is not None, why, time.monotonic() - t0))
    run.rec.count(ok, fault is not None)
    if not ok:
        run.rec.event(f"{kind} not completed: {why}")
        recover(run.client, run.rec, why)


def do_event(run: Run, kind: str) -> None:
    rec = run.rec
    if kind == "disk_full":
        fill_disk(run.rig, run.client, rec, run.fill)
        run.fill["param_after_reboot"] = run.client.param_get(SOAK_PARAM)
        set_witness(run)
    elif kind == "reboot":
        rec.event("reboot")
        reboot(run.client, rec, "the reboot")
    elif kind == "plant_ground":
        rec.event("plant killed on the ground")
        run.rig.restart_plant(2.0)
        if not wait_ready(run.client):
            recover(run.client, rec, "plant restarted")
    else:
        rec.event("plant killed in the air")
        fly_one(run, "mission", fault=lambda: run.rig.restart_plant(3.0))


def soak_loop(run: Run, total_s: float) -> None:
    """Flights back to back, faults between them when due, the witness once a minute."""
    t0 = time.monotonic()
    events = schedule(total_s)
    kinds = list(FLIGHTS)
    n, next_witness = 0, 0.0
    while time.monotonic() - t0 < total_s - 30.0:  # a flight's worth left
        now = time.monotonic() - t0
        if events and events[0][0] <= now:
            do_event(run, events.pop(0)[1])
            continue
        if now >= next_witness:
            set_witness(run)
            next_witness = now + 60.0
        fly_one(run, kinds[n % len(kinds)])
        n += 1
    pump(run.client, max(0.0, total_s - (time.monotonic() - t0)))


def soak(out: Path, minutes: float, seed: int, minute_s: float = 60.0) -> dict[str, Any]:
    """Start everything, fly for ``minutes``, stop everything, check; the summary. The state
    dir is copied out of its tmpfs (``state/``) before it is unmounted."""
    out.mkdir(parents=True, exist_ok=True)
    link = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    rec = Recorder()
    rig = Rig(out, seed, link.port)
    try:
        try:
            client = MavClient(link, 1, on_message=rec.on_message)
            client.wait_heartbeat(30.0)
            run = Run(rig, client, rec, random.Random(seed))
            if not wait_ready(client, 120.0):
                raise QuadError("the vehicle never became ready to arm")
            churn, sampler = Churn(rig, rec, seed), Sampler(rig, rec, minute_s)
            sampler.start()
            churn.start()
            try:
                soak_loop(run, minutes * 60.0)
            finally:
                churn.stop()
                sampler.stop()
            stores = check_stores(run)
        finally:
            rig.stop()
            link.close()
        return summarize(run, churn, sampler.rows, stores, rig)
    finally:
        rig.keep_state()
        rig.unmount()


# --- the checks ---------------------------------------------------------------------------

def check_stores(run: Run) -> dict[str, Any]:
    """The stores in the state dir: JSON that parses, the witness parameter's last value, the
    last mission as the FC holds it; every log read to its end."""
    vdir, out = run.rig.vdir, dict[str, Any]()
    for name in ("params.json", "mission.json"):
        try:
            json.loads((vdir / name).read_text())
            out[name] = "ok"
        except (OSError, ValueError) as exc:
            out[name] = f"bad: {exc}"
    params = json.loads((vdir / "params.json").read_text()).get("params", {})
    out["witness"] = {"set": run.witness, "stored": params.get(SOAK_PARAM),
                      "read": run.client.param_get(SOAK_PARAM)}
    held = run.client.mission_download()
    last = run.rec.last_mission
    out["mission_same"] = [i.command for i in held] == [i.command for i in last] and all(
        abs(a.lat_deg - b.lat_deg) < 1e-6 for a, b in zip(held, last, strict=False)
        if not math.isnan(b.lat_deg))
    out["logs"] = {p.name: read_log(p) for p in sorted((vdir / "logs").glob("*.tlog"))}
    return out


def read_log(path: Path) -> dict[str, Any]:
    """A log read to its end: records, bytes, and what the reader warned of (a torn or
    corrupt record, bad packets)."""
    from common.mavlink import tlog

    warned: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: warned.append(record.getMessage())  # type: ignore[method-assign]
    tlog.log.addHandler(handler)
    try:
        n = sum(1 for _ in tlog.read_tlog(path))
    except Exception as exc:  # noqa: BLE001 (any failure to read is the finding)
        return {"error": repr(exc)}
    finally:
        tlog.log.removeHandler(handler)
    return {"records": n, "bytes": path.stat().st_size, "warnings": warned}


def slope_pct_per_h(rows: list[dict[str, Any]], key: str, skip: int = 1) -> float:
    """Least-squares slope of ``key`` over the minutes after the first ``skip``, in % of its
    mean per hour."""
    ys = np.array([r[key] for r in rows[skip:]], dtype=float)
    ys = ys[np.isfinite(ys)]
    if ys.size < 3:
        return math.nan
    slope_per_min = np.polyfit(np.arange(ys.size), ys, 1)[0]
    return float(slope_per_min * 60.0 / ys.mean() * 100.0)


def tick_report(path: Path, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per minute (the sampler's boundaries): ticks, p99 |period - nominal| (ms) and
    overruns (a period over two nominal ones: the clock's late-by-a-period, re-anchored)."""
    if not path.exists():
        return {"error": "no tick times"}
    t = np.fromfile(path, dtype="<f8")
    periods = np.diff(t)
    ok = (periods > 0) & (periods < 1.0)  # not the gap across a reboot
    mid, periods = t[1:][ok], periods[ok]
    dev_ms = np.abs(periods - PERIOD_S) * 1e3
    edges = [-math.inf] + [r["t_mono_s"] for r in rows]
    for row, lo, hi in zip(rows, edges[:-1], edges[1:], strict=True):
        sel = (mid > lo) & (mid <= hi)
        row["ticks"] = int(sel.sum())
        row["jitter_p99_ms"] = round(float(np.percentile(dev_ms[sel], 99)), 3) if sel.any() \
            else math.nan
        row["overruns"] = int((periods[sel] > 2 * PERIOD_S).sum())
    return {"ticks": int(t.size), "jitter_p99_ms": round(float(np.percentile(dev_ms, 99)), 3),
            "jitter_max_ms": round(float(dev_ms.max()), 3),
            "overruns": int((periods > 2 * PERIOD_S).sum())}


def summarize(run: Run, churn: Churn, rows: list[dict[str, Any]], stores: dict[str, Any],
              rig: Rig) -> dict[str, Any]:
    ticks = tick_report(rig.tick_file, rows)
    tracebacks = [k for k, text in rig.stderr_texts().items() if "Traceback" in text]
    unfaulted = [f for f in run.flights if not f.faulted]
    summary = {
        "flights": len(run.flights), "unfaulted": len(unfaulted),
        "unfaulted_completed": sum(f.completed for f in unfaulted),
        "missions": sum(f.kind == "mission" for f in run.flights),
        "failed": [f.__dict__ for f in run.flights if not f.completed],
        "failsafes": [t for r in rows for t in r["failsafes"]],
        "worst_tilt_deg": max((r["worst_tilt_deg"] for r in rows), default=math.nan),
        "fc_rss_slope_pct_h": slope_pct_per_h(rows, "fc_rss_mib"),
        "fc_fds_slope_pct_h": slope_pct_per_h(rows, "fc_fds"),
        "fc_threads_slope_pct_h": slope_pct_per_h(rows, "fc_threads"),
        "ticks": ticks, "stores": stores, "disk_fill": run.fill,
        "visits": churn.visits, "fuzz_packets": churn.fuzz_sent,
        "tracebacks": tracebacks + churn.tracebacks[:5]}
    summary["done"] = done_means(summary)
    (rig.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    (rig.out / "table.md").write_text(markdown_table(rows))
    return summary


def done_means(s: dict[str, Any]) -> dict[str, bool]:
    """The issue's done-means, each judged on the run's figures."""
    st = s["stores"]
    w = st["witness"]
    return {
        "unfaulted_flights_all_completed": s["unfaulted"] > 0
        and s["unfaulted_completed"] == s["unfaulted"],
        "stores_intact": st["params.json"] == "ok" and st["mission.json"] == "ok"
        and w["set"] is not None and w["stored"] == w["read"]
        and abs(float(w["read"]) - w["set"]) < 1e-6 and bool(st["mission_same"])
        and bool(st["logs"]) and all("error" not in v and not v["warnings"]
                                     for v in st["logs"].values()),
        "fc_rss_flat": abs(s["fc_rss_slope_pct_h"]) < 1.0,
        "fc_fds_flat": abs(s["fc_fds_slope_pct_h"]) < 1.0,
        "no_traceback": not s["tracebacks"],
        "jitter_p99_within_goal": s["ticks"].get("jitter_p99_ms", math.inf) <= JITTER_GOAL_MS,
    }


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = ("| min | flown | done | faulted | failsafes (why) | tilt deg | FC RSS MiB | FC fds "
            "| FC thr | plant RSS | plant fds | plant thr | zenoh | log MB | ticks | overruns "
            "| p99 jitter ms | visitors | events |")
    lines = [head, "|" + "---|" * 19]
    for r in rows:
        why = "; ".join(sorted(set(r["failsafes"])))[:120] or "-"
        lines.append(
            f"| {r['minute']} | {r['flown']} | {r['completed']} | {r['faulted']} | "
            f"{len(r['failsafes'])} {why} | {r['worst_tilt_deg']:.1f} | "
            f"{r['fc_rss_mib']:.1f} | {r['fc_fds']:.0f} | {r['fc_threads']:.0f} | "
            f"{r['plant_rss_mib']:.1f} | {r['plant_fds']:.0f} | {r['plant_threads']:.0f} | "
            f"{r['zenoh_sessions']} | {r['log_bytes'] / 1e6:.1f} | {r.get('ticks', 0)} | "
            f"{r.get('overruns', '?')} | {r.get('jitter_p99_ms', '?')} | {r['visitors']} | "
            f"{'; '.join(r['events']) or '-'} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["visit"]:
        return visit(argv[1], int(argv[2]), float(argv[3]))
    ap = argparse.ArgumentParser(prog="soak", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="bench/out/soak")
    ap.add_argument("--minute-s", type=float, default=60.0, help="the sampling period, s")
    a = ap.parse_args(argv)
    # SIGTERM (timeout, a user) unwinds like Ctrl-C: the children are stopped by PID.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    summary = soak(Path(a.out).resolve(), a.minutes, a.seed, a.minute_s)
    print(json.dumps({k: v for k, v in summary.items() if k != "stores"}, indent=1,
                     default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
