"""`quad-fc` / `python -m fc`: the flight-controller process.

A thin shell around the vehicle (fc.vehicle.vehicle, every decision, no sockets, no clock):
the sockets, the loop and its clock, arguments, signals, the log writer and telemetry
wiring. It feeds the vehicle packets and time, and the vehicle answers through the links.

- Plant link: UDP to ``--plant`` (default 127.0.0.1:4560); or, with ``--simulator
  tcp:HOST:PORT``, any simulator behind PX4's simulator interface, as PX4 connects to one
  (:func:`connect_simulator`: TCP client, retried until it listens, HEARTBEAT, home at its
  first fix, one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, reconnected if it drops); lockstep
  (one control tick per state message) or ``--realtime`` (own fixed-rate loop on absolute
  deadlines, overruns counted; stale and lost state: fc.vehicle.failsafes). In lockstep a
  silent plant is lost only once its port refuses datagrams (:class:`PlantProbe`) or its
  connection closes: a slow one is waited for.
- Ground stations, as PX4 SITL: to 127.0.0.1:14550 (GCS) and :14540 (API) from its own
  sockets, answered there; clients also on ``--listen`` (0 = any port).
- Signing (fc.vehicle.security): a key from ``--signing-key FILE`` or the launcher's
  SETUP_SIGNING on ``--setup-port``, kept owner-only in the state dir, never logged.
- State kept in ``--state-dir``: params.json, mission.json and fence.json (atomic writes,
  only on requests), signing.json and signing-key.bin, and logs/fc-<time>-<sysid>.tlog (a
  new file each boot, boot_log_path; or ``--log-file``), every control tick. The log is
  written by a thread (common.mavlink.TlogWriter): the control loop only queues; a slow
  disk drops records (counted, reported), a full or failing disk stops logging with a
  STATUSTEXT and the SYS_STATUS logging-health bit cleared, and the vehicle flies on.
  Records are fsynced every LOG_FLUSH_S; ground stations download logs/*.tlog
  (fc.vehicle.services.log).

Prints one ``READY ...`` line with the ports, then runs until SIGTERM or SIGINT.

Reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, on the ground): the loop ends, our plant is
asked to go back to its start state (the same command, to the plant; a simulator is not
asked: its connection is made again), the FC shuts down as on SIGTERM and starts again in
the same process (:func:`main`) with the same command line, the ports it bound kept
(:func:`reboot_argv`). Its PID stays, so a launcher or a test that started it holds it
still; parameters, mission, fence,
rally points and logs are in the state directory.
"""

from __future__ import annotations

import argparse
import gc
import math
import select
import signal
import socket
import sys
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from common import mavlink as ml
from common.argv import OptionUnused, given_options
from common.clock import (
    FixedRateClock,
    add_loop_arguments,
    check_loop_arguments,
    prepare_realtime,
)
from common.frames import DEFAULT_HOME, Home
from common.hil import StepDecoder
from common.mavlink.transport import MultiLink
from common.memory import release_freed_heap
from common.telemetry import fc_options
from fc import telemetry
from fc.vehicle.burst import FcBurst
from fc.vehicle.failsafes import LockstepLoss
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.security import SET_KEY_FILE, Signing, save_key, start_signing
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import COMPID, Vehicle, build_vehicle

LOG_FLUSH_S = 0.5
LOG_QUEUE = 65_536  # log records held while the disk is busy: ~35 s at 500 Hz, ~10 MB
GCS_POLL_S = 0.005
SPIN_RECENT_S = 0.01  # --spin-us: poll only if the last state came within this (wall, s)
REALTIME_RT_PRIORITY = 50  # real time: no telemetry thread or subscriber costs ticks (RESULTS)
PLANT_HELLO_S = 0.2  # no plant talking to us: tell it we exist this often (wall, s)
PLANT_RESET_WAIT_S = 1.0  # a reboot waits this long (wall) for the plant's reset answer
OLD_BOOT_FREED_S = 3.0  # a reboot waits this long (wall) for the old boot to be freed


MAX_BOOTS_PER_SECOND = 99  # log names fc-TIME-SYSID_02 .. _99 after the first


def boot_log_path(log_dir: Path, sysid: int, now: time.struct_time) -> Path:
    """This boot's log, created here empty so that no other boot takes it:
    logs/fc-TIME-SYSID.tlog, or, when a boot in the same second has that name (an FC
    restarted or rebooted quickly), fc-TIME-SYSID_NN.tlog, which sorts after it (the log
    list is in name order, oldest first). An existing log is never appended to: its stamps
    date another boot. Past MAX_BOOTS_PER_SECOND, _NN_<ns> (it sorts after _NN)."""
    stem = f"fc-{time.strftime('%Y%m%d-%H%M%S', now)}-{sysid}"
    names = [f"{stem}.tlog", *(f"{stem}_{n:02d}.tlog"
                               for n in range(2, MAX_BOOTS_PER_SECOND + 1))]
    names += [f"{stem}_{MAX_BOOTS_PER_SECOND}_{time.time_ns() + k}.tlog" for k in range(100)]
    for name in names:
        try:
            with open(log_dir / name, "xb"):  # exclusive: two FCs never share a name
                return log_dir / name
        except FileExistsError:
            continue
        except OSError:  # a full or read-only disk: the log writer says so when it opens
            return log_dir / name
    return log_dir / names[-1]


class Observer(Protocol):
    """Something that watches the FC without being on its control path (telemetry, fc.telemetry).

    Each call must return at once (queue and drop, never block): ``on_tick`` after every
    control tick, ``on_text`` for every STATUSTEXT, ``on_mavlink_out`` with the wire bytes of
    every message sent to ground stations, ``close`` at exit."""

    def on_tick(self, proc: FcProcess) -> None: ...

    def on_text(self, severity: int, text: str) -> None: ...

    def on_mavlink_out(self, buf: bytes) -> None: ...

    def close(self) -> None: ...


REALTIME_RECORD_TICKS = 2_000_000  # tick times kept for the jitter report (bounded)


def realtime_summary(tick_s: np.ndarray, period_s: float, overruns: int) -> str:
    """One line: period p50/p99 and |period - nominal| p99 in ms, overruns."""
    if tick_s.size < 3:
        return f"fc: realtime ticks {tick_s.size} overruns {overruns}"
    periods = np.diff(tick_s) * 1e3
    dev = np.abs(periods - period_s * 1e3)
    return (f"fc: realtime ticks {tick_s.size} period p50 {np.percentile(periods, 50):.4f} ms "
            f"p99 {np.percentile(periods, 99):.4f} ms |jitter| p99 "
            f"{np.percentile(dev, 99):.4f} ms max {dev.max():.4f} ms overruns {overruns}")


class PlantProbe:
    """Whether a lockstep plant that has gone silent is gone: an empty datagram to its port
    from a socket connected to it. Loopback answers a closed port at once with ICMP port
    unreachable, which a connected socket reports as ECONNREFUSED; a live plant, however
    slow or stopped, holds its port, and an empty datagram is nothing to it (no MAVLink)."""

    def __init__(self, plant: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(plant)
        self.sock.setblocking(False)

    def _refused(self) -> bool:
        try:
            self.sock.recv(1)
        except ConnectionRefusedError:
            return True
        except OSError:  # nothing waiting, or an error that says nothing of the port
            pass
        return False

    def gone(self) -> bool:
        """True if the plant's port refused the last probe or refuses a new one now; no
        evidence (any other error) is not gone."""
        if self._refused():
            return True
        try:
            self.sock.send(b"")
        except ConnectionRefusedError:
            return True
        except OSError:
            return False
        return self._refused()

    def close(self) -> None:
        self.sock.close()


SIMULATOR_RETRY_S = 0.5  # wall s between connection attempts to a simulator
SIMULATOR_SAY_S = 5.0  # wall s between "waiting for the simulator" lines


def connect_simulator(link: ml.TcpLink, stop: Callable[[], bool]) -> Home | None:
    """Connect to a simulator as PX4 does (retrying until it listens, saying so while it
    waits), send it a HEARTBEAT (RotorPy waits for one before its first step) and take home
    from its first HIL_STATE_QUATERNION fix; None if ``stop`` says so first. A simulator
    that drops the connection before its first fix is waited for again."""
    where = f"tcp:{link.addr[0]}:{link.addr[1]}"
    while not stop():
        if not _connect(link, where, stop):
            return None
        home = _first_fix(link, where, stop)
        if home is not None:
            return home
    return None


def _connect(link: ml.TcpLink, where: str, stop: Callable[[], bool]) -> bool:
    """Retry until connected (True) or told to stop (False)."""
    said = -math.inf
    while not stop():
        if link.reconnect():
            print(f"fc: simulator connected on {where}; waiting for its first state",
                  file=sys.stderr, flush=True)
            link.send(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT))
            return True
        if time.monotonic() - said >= SIMULATOR_SAY_S:
            print(f"fc: waiting for the simulator to accept a connection on {where}",
                  file=sys.stderr, flush=True)
            said = time.monotonic()
        time.sleep(SIMULATOR_RETRY_S)
    return False


def _first_fix(link: ml.TcpLink, where: str, stop: Callable[[], bool]) -> Home | None:
    """Home at the first HIL_STATE_QUATERNION; None if the connection drops or ``stop``."""
    said = time.monotonic()
    while not stop() and link.connected:
        for msg, _ in link.recv(0.1):
            if msg.get_type() == "HIL_STATE_QUATERNION":
                home = Home(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
                print(f"fc: home at the simulator's first fix {home.as_arg()}",
                      file=sys.stderr, flush=True)
                return home
        if time.monotonic() - said >= SIMULATOR_SAY_S:
            link.send(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT))
            print(f"fc: no HIL_STATE_QUATERNION from {where} yet", file=sys.stderr, flush=True)
            said = time.monotonic()
    return None


def _addr(text: str) -> tuple[str, int] | None:
    if text in ("", "none"):
        return None
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1", int(port))


def _open_registry(a: argparse.Namespace, state: Path) -> ParamRegistry:
    """The parameters kept in the state directory (made if new), its warnings told, and
    ``--estimator`` taken into EKF2_EN."""
    (state / "logs").mkdir(parents=True, exist_ok=True)
    registry = ParamRegistry(state / "params.json")
    for w in registry.warnings:
        print(f"fc: {w}", file=sys.stderr, flush=True)
    if a.estimator is not None:  # truth or EKF: what the FC flies on, saved as EKF2_EN
        registry.set("EKF2_EN", 1.0 if a.estimator == "ekf" else 0.0)
    return registry


def _gcs_links(a: argparse.Namespace) -> tuple[list[ml.UdpLink], ml.UdpLink | None]:
    """The ground-station links: to the GCS and API targets, and the listen port (also
    returned alone; None when off)."""
    links = [ml.UdpLink(bind=("127.0.0.1", 0), remote=t, sysid=a.sysid, compid=COMPID)
             for t in (_addr(a.gcs_target), _addr(a.api_target)) if t is not None]
    listen = None
    if a.listen != "none":
        listen = ml.UdpLink(bind=("127.0.0.1", int(a.listen)), sysid=a.sysid, compid=COMPID)
        links.append(listen)
    return links, listen


class FcProcess:
    """The FC's process around its vehicle; ``stop_requested`` says a signal came while it
    was starting (waiting for a simulator)."""

    def __init__(self, a: argparse.Namespace,
                 stop_requested: Callable[[], bool] = lambda: False) -> None:
        self.a = a
        self.stop_requested = stop_requested
        self.sysid = a.sysid
        self.stop = False
        state = Path(a.state_dir)
        registry = _open_registry(a, state)
        store = MissionStore(state / "mission.json")
        self.plant, home = self._plant_link(a)
        gcs_links, self.listen = _gcs_links(a)
        self.state_dir = state
        self.gcs_links = gcs_links
        self.signing: Signing | None
        self.signing, self.signing_from, said = start_signing(
            a.signing_key, state, gcs_links)  # option, state (earlier run), off
        print(f"fc: sysid {a.sysid}: {said}", file=sys.stderr, flush=True)
        # The launcher's own link (SETUP_SIGNING only): a loopback port it learns from our
        # READY line; nothing it carries is logged, forwarded or answered on the GCS links.
        self.setup = None
        if a.setup_port != "none":
            self.setup = ml.UdpLink(bind=("127.0.0.1", int(a.setup_port)), sysid=a.sysid,
                                    compid=COMPID)
        self.setup_refused = 0
        self.gcs = MultiLink(gcs_links, compid=COMPID)
        self.log_path = Path(a.log_file) if a.log_file else \
            boot_log_path(state / "logs", a.sysid, time.localtime())
        # Records are stamped with sim time; epoch_us dates them (tlog readers want Unix us).
        self.tlog = ml.TlogWriter(self.log_path, flush_interval_s=LOG_FLUSH_S,
                                  max_queued=a.log_queue, epoch_us=int(time.time() * 1e6))
        self.vehicle: Vehicle = build_vehicle(registry, store, home, a.sysid, self.gcs,
                                              self.plant, self.tlog, bool(a.realtime),
                                              self.link_errors, log_dir=state / "logs",
                                              simulator=a.simulator is not None)
        self.observers: list[Observer] = telemetry.observers(a, self)
        self.gcs.observers.extend(self.observers)
        self.vehicle.status.listeners.extend([
            lambda sev, text: print(f"fc: {text}", file=sys.stderr, flush=True),
            *(ob.on_text for ob in self.observers)])
        self.plant_probe = self._watch_plant_loss(a)
        self.rebooting = False  # a reboot was accepted: main() restarts the process
        # The loop: what it waits on, its clock (real time), and its accounting.
        self.plant_fd = -1
        self.fds: list[int] = []
        self.watch_plant()
        self.plant_read_limit = 0 if isinstance(self.plant, ml.TcpLink) else 1
        self.clock = FixedRateClock(1.0 / registry.get("CTRL_RATE_HZ")) if a.realtime \
            else None
        self.spin_s = a.spin_us * 1e-6
        self.burst, self.burst_ticks = self._burst(a), 0  # ticks of the compiled loop
        # Filled now, so its pages are resident from the start: a memory watch over a long
        # run sees the FC's own growth, not this record paging in as it fills.
        self.rt_times = np.full(REALTIME_RECORD_TICKS if a.realtime else 0, np.nan)
        self.tick_times_path = a.tick_times  # appended to at shutdown (None: not kept)
        self.n_rt = 0  # tick times recorded in rt_times
        self.started_wall = time.monotonic()
        self.hello_due = 0.0  # wall s
        self.next_poll = 0.0  # wall s: the next GCS poll
        self.load_due = 0.0  # wall s: the next SYS_STATUS.load update
        self.idle_s = 0.0  # wall s asleep since the last load update

    def _burst(self, a: argparse.Namespace) -> FcBurst | None:
        """The compiled loop of plain lockstep ticks on our plant, loaded before READY as
        the vehicle's kernels are (fc.vehicle.burst); None: every tick in Python."""
        if a.lockstep_loop != "compiled" or a.realtime or not isinstance(self.plant, ml.UdpLink):
            return None
        burst = FcBurst()
        burst.warm_up(self.vehicle)
        return burst

    def _watch_plant_loss(self, a: argparse.Namespace) -> PlantProbe | None:
        """How a lockstep plant is known lost: a simulator's connection closed, or our plant's
        port refusing datagrams (the probe, returned)."""
        if isinstance(self.plant, ml.TcpLink):
            link = self.plant
            self.vehicle.failsafes.plant.loss = LockstepLoss(lambda: not link.connected)
            return None
        if a.realtime or self.plant.remote is None:
            return None
        probe = PlantProbe(self.plant.remote)
        self.vehicle.failsafes.plant.loss = LockstepLoss(probe.gone)
        return probe

    def _plant_link(self, a: argparse.Namespace) -> tuple[ml.UdpLink | ml.TcpLink, Home]:
        """The link to our plant (UDP, home from --home) or to a simulator (TCP, connected
        before anything else, home its first fix)."""
        if a.simulator is None:
            plant = ml.UdpLink(bind=("127.0.0.1", 0), remote=_addr(a.plant), sysid=a.sysid,
                               compid=COMPID)
            plant.decode_datagrams_with(StepDecoder())  # a whole step in one compiled call
            return plant, Home.parse(a.home)
        # Compiled first: a simulator that does not wait for its answers (RotorPy waits
        # 10 ms) runs on while the kernels load.
        Flight(ParamRegistry(), DEFAULT_HOME).warm_up()
        link = ml.TcpLink(a.simulator, listen=False, sysid=a.sysid, compid=COMPID)
        home = connect_simulator(link, lambda: self.stop or self.stop_requested())
        if home is None:
            raise SystemExit(0)
        return link, home

    # --- what the telemetry observers read (fc.telemetry) -------------------------------
    @property
    def flight(self) -> Any:
        return self.vehicle.flight

    @property
    def registry(self) -> ParamRegistry:
        return self.vehicle.registry

    @property
    def store(self) -> MissionStore:
        return self.vehicle.store

    @property
    def services(self) -> Any:
        return self.vehicle.services

    @property
    def ticks(self) -> int:
        return self.vehicle.ticks

    @property
    def state_t_us(self) -> int:
        return self.vehicle.state_t_us

    def link_errors(self) -> int:
        """Packets from ground stations the links dropped: garbage and bad CRCs, refused
        signatures (unsigned, wrong key, replayed)."""
        bad = sum(lk.stats.bad_packets for lk in self.gcs_links)
        refused = self.signing.dropped() if self.signing is not None else 0
        return bad + refused

    def link_status(self) -> dict[str, Any]:
        """Link, signing and log counters for the telemetry status queryable."""
        counts = [lk.signing_counts() for lk in self.gcs_links]
        v = self.vehicle
        return {
            "gcs": {"packets_in": sum(lk.stats.packets_in for lk in self.gcs_links),
                    "bad_packets": sum(lk.stats.bad_packets for lk in self.gcs_links),
                    "handler_errors": v.services.errors},
            "signing": {"on": self.signing is not None,
                        **{k: sum(c[k] for c in counts) for k in ("good", "bad", "unsigned",
                                                                   "rejected")}},
            "log": {"written": self.tlog.packets, "dropped": self.tlog.dropped,
                    "error": None if self.tlog.error is None else str(self.tlog.error)},
            "plant": {"bad_states": v.bad_states, "stale_states": v.stale_states,
                      "stale_spells": v.failsafes.plant.stale_spells},
        }

    def on_plant(self, msg: Any) -> bool:
        return self.vehicle.on_plant(msg, time.monotonic())

    def control_tick(self) -> None:
        self.vehicle.control_tick(time.monotonic())
        for ob in self.observers:
            ob.on_tick(self)

    # --- the launcher's link -----------------------------------------------------------------
    def on_setup(self, msg: Any, addr: Any) -> None:
        """SETUP_SIGNING from the launcher: a key switches signing on (or to the new key) on
        every GCS link and is kept for the next start; an all-zero key and timestamp 0
        switch it off. The key is never logged; the answer (a STATUSTEXT) goes back to the
        launcher only."""
        if msg.get_type() != "SETUP_SIGNING" or msg.target_system not in (0, self.sysid):
            self.setup_refused += 1
            return
        key = bytes(msg.secret_key)
        try:
            if self.signing is not None:
                self.signing.disable()
                self.signing = None
            if not any(key) and msg.initial_timestamp == 0:
                (self.state_dir / SET_KEY_FILE).unlink(missing_ok=True)
                answer = "Signing: off (set by the launcher)"
            else:
                self.signing = Signing(key, self.state_dir / "signing.json", self.gcs_links,
                                       initial_timestamp=int(msg.initial_timestamp))
                save_key(self.state_dir / SET_KEY_FILE, key)
                answer = "Signing: key set by the launcher"
        except (OSError, ValueError) as exc:
            answer = f"Signing: setup failed: {exc}"
        print(f"fc: {answer}", file=sys.stderr, flush=True)
        assert self.setup is not None
        self.setup.send_to(ml.statustext(ml.MAV_SEVERITY_INFO, answer), addr)

    # --- GCS -----------------------------------------------------------------------------
    def poll_gcs(self, now: float) -> None:
        v = self.vehicle
        for msg, addr in self.gcs.recv(0.0):
            v.on_gcs(msg, addr, now)
        if self.setup is not None:
            for msg, addr in self.setup.recv(0.0):
                try:
                    self.on_setup(msg, addr)
                except Exception as exc:  # nothing from a socket may stop the FC
                    print(f"fc: error handling {msg.get_type()} on the setup link: {exc!r}",
                          file=sys.stderr, flush=True)
        v.poll(now)
        if v.reboot_requested:  # answered: the loop ends, main() restarts the FC
            self.stop = self.rebooting = True
        if self.signing is not None:
            v.texts(self.signing.tick(now))
        v.check_plant(now)
        v.check_log(now)

    # --- main loop -------------------------------------------------------------------------
    def run(self) -> int:
        self.started_wall = time.monotonic()
        self.load_due, self.idle_s = time.monotonic() + 1.0, 0.0
        if self.clock is None:
            self.run_lockstep()
        else:
            self.clock.start()
            self.run_realtime(self.clock)
        if self.rebooting and not isinstance(self.plant, ml.TcpLink):
            self.reset_plant()
        self.shutdown()
        return 0

    def reset_plant(self) -> bool:
        """Ask our plant to go back to its start state (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
        param1 1, as sim_plant takes it); True once it has answered, within
        PLANT_RESET_WAIT_S."""
        cmd = ml.command_long(1, 0, ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1.0,))
        deadline = time.monotonic() + PLANT_RESET_WAIT_S
        sent = -math.inf
        while time.monotonic() < deadline:
            if time.monotonic() - sent > 0.2:
                self.plant.send(cmd)
                sent = time.monotonic()
            for msg, _ in self.plant.recv(0.05):
                if msg.get_type() == "COMMAND_ACK" and \
                        msg.command == ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
                    print("fc: reboot: the plant is back at its start state",
                          file=sys.stderr, flush=True)
                    return True
        print("fc: reboot: the plant did not answer the reset", file=sys.stderr, flush=True)
        return False

    def run_lockstep(self) -> None:
        """One control tick per plant state: poll the plant first if asked (an FC with a CPU
        of its own), then sleep in select until the plant or a ground station speaks.
        Ground stations are served at least every GCS_POLL_S either way."""
        while not self.stop:
            now = time.monotonic()
            self.hello_plant(now)
            if self.burst_ran(now):
                self.between_ticks()
                continue
            ready = self.wait_lockstep(now)
            if self.plant_fd in ready:
                # One datagram (the plant's state step); more wait for the next select. A
                # simulator's stream: all that has come (take_plant answers the newest).
                self.take_plant(self.plant.recv(0.0, limit=self.plant_read_limit))
            if len(ready) > (self.plant_fd in ready):
                self.next_poll = 0.0  # a ground station spoke: serve it now
            self.between_ticks()

    def burst_ran(self, now: float) -> bool:
        """Plain ticks in one compiled call while they are plain (fc.vehicle.burst), up to
        the next GCS poll or load figure: True if it ran (and waited), else the loop waits
        and ticks in Python."""
        v = self.vehicle
        if self.burst is None or now >= self.next_poll or \
                not FcBurst.plain(v, bool(self.observers)):
            return False
        recent = now - v.failsafes.plant.last_state_wall_s < SPIN_RECENT_S
        end = self.burst.run(v, min(self.next_poll, self.load_due),
                             self.spin_s if recent else 0.0, self.fds)
        if end is None:
            return False
        self.idle_s += self.burst.idle_s
        self.burst_ticks += end.ticks
        if end.foreign:
            self.take_plant(end.foreign)
        if end.gcs_ready:
            self.next_poll = 0.0  # a ground station spoke: serve it now
        return True

    def wait_lockstep(self, now: float) -> list[Any]:
        """Wait for the plant or a ground station until the next GCS poll; the sockets
        ready (none when a spin poll took the plant's state, ticked at once)."""
        if self.spin_s > 0 and now < self.next_poll and \
                now - self.vehicle.failsafes.plant.last_state_wall_s < SPIN_RECENT_S:
            # Poll only while the plant is answering: a paused or silent one is waited for
            # in select, not at the cost of a busy CPU.
            polled = self.plant.recv(min(self.spin_s, self.next_poll - now), limit=1,
                                     spin_s=self.spin_s)
            if polled:
                self.idle_s += time.monotonic() - now
                self.take_plant(polled)
                return []
        ready, _, _ = select.select(self.fds, [], [], max(0.0, self.next_poll
                                                          - time.monotonic()))
        self.idle_s += time.monotonic() - now
        return ready

    def run_realtime(self, clock: FixedRateClock) -> None:
        """Own fixed-rate loop: a control tick on each clock tick with new state, else (armed)
        a stale tick (fc.vehicle.failsafes)."""
        while not self.stop:
            now = time.monotonic()
            self.hello_plant(now)
            tick_s = clock.wait()
            self.idle_s += time.monotonic() - now
            if self.n_rt < self.rt_times.size:
                self.rt_times[self.n_rt] = tick_s
                self.n_rt += 1
            have_new = False
            for msg, _ in self.plant.recv(0.0):
                have_new = self.on_plant(msg) or have_new
            if have_new:
                self.control_tick()
            elif self.flight.armed:
                self.vehicle.stale_tick(tick_s)
            self.between_ticks()

    def take_plant(self, msgs: list[tuple[Any, Any]]) -> None:
        """Every message to the vehicle; a control tick for each state step closed. From a
        simulator, only its newest sample is answered: one that did not wait for us (the
        FC was busy) has stepped on, and an answer to an older sample would be flown a step
        late from then on. The estimator still takes every sample."""
        newest_us = -1  # the newest sample's time: an older step is not answered
        if isinstance(self.plant, ml.TcpLink):
            newest_us = max((m.time_usec for m, _ in msgs if m.get_type() == "HIL_SENSOR"),
                            default=-1)
        for msg, _ in msgs:
            if self.on_plant(msg):
                # A resend of the newest (same time) is not newer: it is answered once.
                if self.vehicle.state_t_us < newest_us:
                    self.vehicle.skipped_samples += 1
                    continue
                self.control_tick()

    def watch_plant(self) -> None:
        """What the loop waits on: the plant link (while it has a socket) and the GCS links."""
        self.plant_fd = self.plant.fileno()
        self.fds = ([self.plant_fd] if self.plant_fd >= 0 else []) + \
            [lk.fileno() for lk in self.gcs.links]

    def hello_plant(self, now: float) -> None:
        """No plant talking to us: tell it we exist (it sends its state to who says hello);
        a simulator whose connection dropped: connect again, and say so."""
        if isinstance(self.plant, ml.TcpLink) and self.plant.fileno() != self.plant_fd:
            self.on_simulator_link(now)
        if not self.vehicle.failsafes.plant_alive(now) and now >= self.hello_due:
            if isinstance(self.plant, ml.TcpLink) and not self.plant.connected:
                self.plant.reconnect()
                self.on_simulator_link(now)
            self.plant.send(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT))
            self.hello_due = now + PLANT_HELLO_S

    def on_simulator_link(self, now: float) -> None:
        """The simulator's connection came or went: wait on what is there now, and say it."""
        assert isinstance(self.plant, ml.TcpLink)
        before = self.plant_fd >= 0
        self.watch_plant()
        if self.plant.connected != before:
            where = f"tcp:{self.plant.addr[0]}:{self.plant.addr[1]}"
            text = (f"Simulator reconnected ({where})" if self.plant.connected
                    else f"Simulator connection lost ({where})")
            self.vehicle.text(ml.MAV_SEVERITY_WARNING if self.plant.connected
                              else ml.MAV_SEVERITY_CRITICAL, text)
            self.hello_due = now

    def between_ticks(self) -> None:
        """The load figure once a second, and the GCS poll when it is due."""
        now = time.monotonic()
        if now >= self.load_due:  # SYS_STATUS.load: the busy share of the last second
            self.vehicle.busy_frac = max(0.0, 1.0 - self.idle_s / max(1e-9, now - self.load_due
                                                                     + 1.0))
            self.load_due, self.idle_s = now + 1.0, 0.0
        if now >= self.next_poll:
            self.next_poll = now + GCS_POLL_S
            self.poll_gcs(now)

    def _save_tick_times(self, path: Path) -> None:
        """Append this boot's tick times (little-endian float64, monotonic s)."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "ab") as f:
                f.write(self.rt_times[:self.n_rt].astype("<f8").tobytes())
        except OSError as exc:
            print(f"fc: tick times not saved to {path}: {exc}", file=sys.stderr, flush=True)

    def shutdown(self) -> None:
        """The run's summary, then the observers, signing state, log and sockets closed."""
        wall = time.monotonic() - self.started_wall
        v = self.vehicle
        print(f"fc: {self.ticks} control ticks in {wall:.2f} s wall ({self.ticks / wall:.0f}/s), "
              f"sim time {self.flight.t_s:.2f} s, bad state samples {v.bad_states}, "
              f"stale (reordered) {v.stale_states}, state-stale spells "
              f"{v.failsafes.plant.stale_spells}"
              + (f", simulator samples not answered (newer ones waiting) {v.skipped_samples}"
                 if isinstance(self.plant, ml.TcpLink) else ""), file=sys.stderr, flush=True)
        if self.clock is None:
            print(f"fc: lockstep ticks: {self.burst_ticks} in the compiled loop, "
                  f"{self.ticks - self.burst_ticks} in Python", file=sys.stderr, flush=True)
        else:
            print(realtime_summary(self.rt_times[:self.n_rt], self.clock.period_s,
                                   self.clock.overruns), file=sys.stderr, flush=True)
            if self.tick_times_path:  # after the loop: the file costs no tick
                self._save_tick_times(Path(self.tick_times_path))
        for ob in self.observers:
            ob.close()
        if self.signing is not None:
            self.signing.close()
        self.tlog.close()
        print(f"fc: log {self.log_path}: {self.tlog.packets} records written, "
              f"{self.tlog.dropped} dropped, {self.tlog.queued} left queued"
              + (f", stopped by {self.tlog.error}" if self.tlog.error else ""),
              file=sys.stderr, flush=True)
        self.plant.close()
        self.gcs.close()
        if self.setup is not None:
            self.setup.close()
        if self.plant_probe is not None:
            self.plant_probe.close()


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="quad-fc", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant", default="127.0.0.1:4560", help="our plant: UDP HOST:PORT")
    ap.add_argument("--simulator", metavar="tcp:HOST:PORT", type=_simulator_addr,
                    help="a simulator behind PX4's simulator interface (RotorPy, Gazebo, "
                         "jMAVSim, our plant's --listen): connect to it as PX4 does, "
                         "instead of --plant; home is its first fix")
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--gcs-target", default="127.0.0.1:14550", help="HOST:PORT or none")
    ap.add_argument("--api-target", default="127.0.0.1:14540", help="HOST:PORT or none")
    ap.add_argument("--listen", default="0", help="client listen port; 0 = any, none = off")
    ap.add_argument("--state-dir", default="fc-state", help="params, mission and logs")
    ap.add_argument("--log-file", help="the on-board .tlog, appended to by every boot "
                    "(default: a new STATE_DIR/logs/fc-TIME-SYSID.tlog each boot)")
    ap.add_argument("--log-queue", type=int, default=LOG_QUEUE, help="log records held in "
                    "memory while the disk is busy; more are dropped (counted, reported)")
    ap.add_argument("--home", default=None, help=f"lat,lon,alt (default "
                    f"{DEFAULT_HOME.as_arg()}; with --simulator the simulator's first fix)")
    ap.add_argument("--realtime", action="store_true", help="own fixed-rate loop")
    ap.add_argument("--tick-times", help="real time: append each boot's control-tick times "
                    "(monotonic s, float64) to this file at shutdown, for a jitter report "
                    "per minute (bench/soak.py)")
    add_loop_arguments(ap, "SCHED_FIFO priority 1..99 for the loop; in real time its other "
                           "threads (log, telemetry, zenoh) one below (0 = normal; default "
                           f"{REALTIME_RT_PRIORITY} with --realtime where permitted, else 0)",
                       "lockstep: poll for the plant's next state this long before sleeping, "
                       "for an FC with a CPU of its own")
    ap.add_argument("--setup-port", default="none",
                    help="loopback port for the launcher's SETUP_SIGNING (0 = any free; "
                    "none = off)")
    ap.add_argument("--signing-key", help="MAVLink 2 signing key file (32 bytes, 64 hex digits "
                    "or 'passphrase:TEXT'): then only signed packets may change anything")
    ap.add_argument("--estimator", choices=("truth", "ekf"), help="what to fly on (EKF2_EN)")
    fc_options.add_arguments(ap)
    ap.set_defaults(rt_priority=-1)  # not given: REALTIME_RT_PRIORITY in real time, else 0
    a = ap.parse_args(argv)
    asked = given_options(ap, argv)
    try:
        fc_options.refuse_unused(a, asked)  # no option given and unused
    except OptionUnused as exc:
        ap.error(str(exc))
    if a.tick_times and not a.realtime:
        ap.error("--tick-times: only with --realtime (a lockstep loop keeps no tick times)")
    if a.realtime and "spin_us" in asked:
        ap.error("--spin-us: with --realtime the loop keeps its own clock and never polls "
                 "for the plant's next state; drop it, or run lockstep")
    if (a.realtime or a.simulator is not None) and "lockstep_loop" in asked:
        ap.error("--lockstep-loop: the compiled loop is lockstep on our plant's UDP link; "
                 "with --realtime or --simulator every tick is Python's")
    a.rt_priority = a.rt_priority if a.rt_priority >= 0 else REALTIME_RT_PRIORITY * a.realtime
    check_loop_arguments(ap, a)
    if a.simulator is not None:
        for given, option in ((a.home is not None, "--home"), (a.realtime, "--realtime"),
                              (a.plant != ap.get_default("plant"), "--plant")):
            if given:
                ap.error(f"{option} with --simulator: the simulator sets home (its first "
                         "fix), steps the FC in lockstep, and is the plant")
    a.home = a.home if a.home is not None else DEFAULT_HOME.as_arg()
    return a


def _simulator_addr(text: str) -> tuple[str, int]:
    try:
        return ml.parse_tcp_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _with_option(argv: list[str], option: str, value: str) -> list[str]:
    """``argv`` with ``option`` set to ``value`` (as ``--opt V`` or ``--opt=V``, or added)."""
    out: list[str] = []
    i, found = 0, False
    while i < len(argv):
        arg = argv[i]
        if arg == option and i + 1 < len(argv):
            out += [option, value]
            i, found = i + 2, True
            continue
        if arg.startswith(option + "="):
            arg, found = f"{option}={value}", True
        out.append(arg)
        i += 1
    return out if found else out + [option, value]


def reboot_argv(argv: list[str], listen: int | None, setup: int | None) -> list[str]:
    """The command line of the rebooted FC: the same, with the ports it bound (asked for as
    0, any free port) written in, so ground stations find it where it was."""
    for option, port in (("--listen", listen), ("--setup-port", setup)):
        if port is not None:
            argv = _with_option(argv, option, str(port))
    return argv


def main(argv: list[str] | None = None) -> int:
    """Run the FC; after an accepted reboot, run it again in this process (the kernels and
    imports stay loaded, so it is back in well under a second) with :func:`reboot_argv`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    while True:
        proc, code = _run_once(parse_args(argv))
        if not proc.rebooting:
            return code
        argv = reboot_argv(argv, proc.listen.port if proc.listen is not None else None,
                           proc.setup.port if proc.setup is not None else None)
        old = weakref.ref(proc)
        del proc
        for sig in (signal.SIGTERM, signal.SIGINT):  # the old boot's handlers hold it
            signal.signal(sig, signal.SIG_DFL)
        gc.unfreeze()  # the old FC's objects were frozen (prepare_realtime): let them go
        free_old_boot(old)
        # The freed boot's chunks stay in glibc's arenas unless given back (common/memory).
        print(f"fc: rebooting: {release_freed_heap()}", file=sys.stderr, flush=True)


def free_old_boot(old: weakref.ref[FcProcess]) -> None:
    """Wait (bounded) until the old boot's objects are gone: its threads ended and its
    cycles collected. The next boot freezes whatever exists (prepare_realtime), so an old
    boot still held then (a thread not yet ended, zenoh not yet done with a callback) was
    kept for good: 16 MB of tick record a reboot, in the soak."""
    deadline = time.monotonic() + OLD_BOOT_FREED_S
    while True:
        gc.collect()
        if old() is None:
            return
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    print(f"fc: reboot: the previous boot still held after {OLD_BOOT_FREED_S:g} s: its memory "
          "stays", file=sys.stderr, flush=True)


def _run_once(a: argparse.Namespace) -> tuple[FcProcess, int]:
    """One boot of the FC: built, READY said, run until a signal or a reboot."""
    stopping = {"flag": False}  # a signal before the process exists (waiting for a simulator)
    signal.signal(signal.SIGTERM, lambda *_: stopping.update(flag=True))
    signal.signal(signal.SIGINT, lambda *_: stopping.update(flag=True))
    proc = FcProcess(a, lambda: stopping["flag"])
    proc.vehicle.warm_up()
    # --rt-priority N: the control loop at N, the FC's other threads (log writer, telemetry
    # publisher, zenoh's) at N - 1: above ordinary work, below the loop. Only in real time,
    # where the loop sleeps to its clock: a lockstep loop hardly sleeps, and real-time
    # threads below it on its CPU would never run (ordinary ones still get the 5 % the
    # kernel keeps from real-time work).
    others = max(1, a.rt_priority - 1) if a.rt_priority and a.realtime else 0
    print(f"fc: {prepare_realtime(a.rt_priority, others)}", file=sys.stderr, flush=True)

    def on_signal(signum: int, frame: object) -> None:
        proc.stop = True

    proc.stop = stopping["flag"]
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    listen = proc.listen.port if proc.listen is not None else "none"
    setup = proc.setup.port if proc.setup is not None else "none"
    print(f"READY sysid={a.sysid} listen={listen} gcs={a.gcs_target} api={a.api_target} "
          f"setup={setup} signing={proc.signing_from} log={proc.log_path}", flush=True)
    return proc, proc.run()


if __name__ == "__main__":
    sys.exit(main())
