"""`quad-fc` / `python -m fc`: the flight-controller process.

A thin shell: receive plant state, call the pure flight logic and controller (fc.vehicle.flight),
send rotor commands, answer ground stations (fc.vehicle.services), stream telemetry, log.

- Plant link: UDP to ``--plant`` (default 127.0.0.1:4560); lockstep (one control tick per
  state message) or ``--realtime`` (own fixed-rate loop on absolute deadlines, overruns
  counted). In lockstep a silent plant is paused, never stale. In real time, armed, state
  older than COM_STALE_T (0.1 s) is stale: the FC says so, switches to LAND and, until state
  comes back, commands a blind descent (fc.vehicle.flight.Flight.blind_descent: no controller, equal
  rotors at 90 % of hover thrust); fresh state again continues the landing closed-loop, from
  where the vehicle is (the operator may then change mode). No state for COM_PLNT_LOSS_T
  (0.5 s): disarmed, motors stopped, the last resort.
- Ground stations, as PX4 SITL: sends to 127.0.0.1:14550 (GCS) and 127.0.0.1:14540 (API)
  from its own sockets and answers there, and serves clients on ``--listen`` (0 = any port).
- Signing (MAVLink 2, fc.vehicle.security): a key from ``--signing-key FILE``, or handed over by
  the launcher in SETUP_SIGNING on ``--setup-port`` (its own loopback link, learnt from the
  READY line; the key is kept owner-only in the state dir for the next start, never logged
  or forwarded; an all-zero key switches signing off).
- State kept in ``--state-dir``: params.json, mission.json and fence.json (atomic writes,
  only on requests), signing.json and signing-key.bin, and logs/fc-<time>-<sysid>.tlog (or
  ``--log-file``), every control tick. The log is written by a thread
  (common.mavlink.TlogWriter): the control loop only queues; a slow disk drops records
  (counted, reported), a full or failing disk stops logging with a STATUSTEXT and the
  SYS_STATUS logging-health bit cleared, and the vehicle flies on. A killed FC loses at
  most the last 0.02 s (wall) queued; records are fsynced every 0.5 s.

Prints one ``READY ...`` line with the ports, then runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import errno
import math
import select
import signal
import sys
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from common import mavlink as ml
from common.clock import (
    FixedRateClock,
    add_loop_arguments,
    check_loop_arguments,
    prepare_realtime,
)
from common.frames import Home, yaw_ned_to_enu
from common.hil import STATE64_NAME, actuator_fields, exact_state, state_from_messages
from fc import telemetry
from fc.core import flightlog
from fc.core.control import O_OMEGA
from fc.vehicle import commands
from fc.vehicle.failsafes import Failsafes
from fc.vehicle.flight import MAIN_AUTO, SUB_LAND, SUB_MISSION, Events, Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.security import Signing, key_from_file, save_key
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.streams import CAPABILITIES, DEFAULT_STREAMS, Streams  # noqa: F401 (re-exported)

COMPID = 1
LOG_FLUSH_S = 0.5
LOG_QUEUE = 65_536  # log records held while the disk is busy: ~35 s at 500 Hz, ~10 MB
GCS_POLL_S = 0.005
SPIN_RECENT_S = 0.01  # --spin-us: poll only if the last state came within this (wall, s)
SET_KEY_FILE = "signing-key.bin"  # a key SETUP_SIGNING set, kept for the next start
# The per-tick controller record as DEBUG_FLOAT_ARRAY fields (name, then 58 floats).
_RECORD_NAME = flightlog.RECORD_NAME.encode("ascii")
_RECORD_PAD = (0.0,) * (58 - flightlog.WIDTH)
FORCE_DISARM_MAGIC = commands.FORCE_DISARM_MAGIC
# SET_POSITION_TARGET_LOCAL_NED type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_POS_IGNORE, _VEL_IGNORE, _ACC_IGNORE = 0b111, 0b111 << 3, 0b111 << 6


class Observer(Protocol):
    """Something that watches the FC without being on its control path (telemetry, fc.telemetry).

    Each call must return at once (queue and drop, never block): ``on_tick`` after every
    control tick, ``on_text`` for every STATUSTEXT, ``on_mavlink_out`` with the wire bytes of
    every message sent to ground stations, ``close`` at exit."""

    def on_tick(self, proc: FcProcess) -> None: ...

    def on_text(self, severity: int, text: str) -> None: ...

    def on_mavlink_out(self, buf: bytes) -> None: ...

    def close(self) -> None: ...


class MultiLink:
    """Several UDP links seen as one by the services: a reply goes out on every link."""

    def __init__(self, links: list[ml.UdpLink]) -> None:
        self.links = links
        self.src_system = links[0].src_system if links else 1
        self.src_component = COMPID
        self.observers: list[Observer] = []

    def send(self, msg: Any) -> None:
        for lk in self.links:
            lk.send(msg)
        if self.observers and self.links:
            buf = bytes(msg.get_msgbuf())
            for ob in self.observers:
                ob.on_mavlink_out(buf)

    def send_to(self, msg: Any, addr: Any) -> None:
        """To one client only (a reply of a transfer it runs): by the link that knows it.

        Two clients may share MAVLink ids (quad-gcs and MAVProxy are both 255/190); a
        MISSION_ACK meant for one must not reach the other."""
        for lk in self.links:
            if addr == lk.remote or addr in lk.peers:
                lk.send_to(msg, addr)
                if self.observers:
                    buf = bytes(msg.get_msgbuf())
                    for ob in self.observers:
                        ob.on_mavlink_out(buf)
                return
        self.send(msg)

    def recv(self, timeout_s: float) -> list[tuple[Any, Any]]:
        out: list[tuple[Any, Any]] = []
        for lk in self.links:
            out.extend(lk.recv(0.0))
        return out

    def close(self) -> None:
        for lk in self.links:
            lk.close()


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


def _addr(text: str) -> tuple[str, int] | None:
    if text in ("", "none"):
        return None
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1", int(port))


class FcProcess:
    def __init__(self, a: argparse.Namespace) -> None:
        self.a = a
        self.sysid = a.sysid
        lat, lon, alt = (float(v) for v in a.home.split(","))
        self.home = Home(lat, lon, alt)
        state = Path(a.state_dir)
        (state / "logs").mkdir(parents=True, exist_ok=True)
        self.registry = ParamRegistry(state / "params.json")
        for w in getattr(self.registry, "warnings", []):
            print(f"fc: {w}", file=sys.stderr, flush=True)
        self.store = MissionStore(state / "mission.json")
        self.flight = Flight(self.registry, self.home)
        self.registry.add_listener(lambda name, value: self.flight.reload_params())
        self.failsafes = Failsafes(self.registry, self.flight)
        self.registry.add_listener(lambda name, value: self.failsafes.reload())
        self.plant = ml.UdpLink(bind=("127.0.0.1", 0), remote=_addr(a.plant), sysid=a.sysid,
                                compid=COMPID)
        gcs_links = []
        for target in (a.gcs_target, a.api_target):
            t = _addr(target)
            if t is not None:
                gcs_links.append(ml.UdpLink(bind=("127.0.0.1", 0), remote=t, sysid=a.sysid,
                                            compid=COMPID))
        self.listen = None
        if a.listen != "none":
            self.listen = ml.UdpLink(bind=("127.0.0.1", int(a.listen)), sysid=a.sysid,
                                     compid=COMPID)
            gcs_links.append(self.listen)
        self.state_dir = state
        self.gcs_links = gcs_links
        self.signing: Signing | None = None
        if getattr(a, "signing_key", None):
            self.signing = Signing.from_file(a.signing_key, state / "signing.json", gcs_links)
        elif (state / SET_KEY_FILE).exists():  # set by a launcher's SETUP_SIGNING before
            self.signing = Signing(key_from_file(state / SET_KEY_FILE), state / "signing.json",
                                   gcs_links)
        # The launcher's own link (SETUP_SIGNING only): a loopback port it learns from our
        # READY line; nothing it carries is logged, forwarded or answered on the GCS links.
        self.setup = None
        if getattr(a, "setup_port", "none") != "none":
            self.setup = ml.UdpLink(bind=("127.0.0.1", int(a.setup_port)), sysid=a.sysid,
                                    compid=COMPID)
        self.setup_refused = 0
        self.gcs = MultiLink(gcs_links)
        self.services = FcMavlinkServices(self.gcs, self.registry, self.store, a.sysid, COMPID,
                                          self._handlers(), home_alt_m=self.home.alt_m)
        self.services.mission.on_set_current = self.set_current
        self.observers: list[Observer] = telemetry.observers(a, self)
        self.gcs.observers = self.observers
        self.log_path = Path(a.log_file) if getattr(a, "log_file", None) else \
            state / "logs" / f"fc-{time.strftime('%Y%m%d-%H%M%S')}-{a.sysid}.tlog"
        self.tlog = ml.TlogWriter(self.log_path, flush_interval_s=LOG_FLUSH_S,
                                  max_queued=getattr(a, "log_queue", LOG_QUEUE))
        self.log_error_reported = False
        self.log_drops_reported = 0
        self.log_text_due = 0.0
        self.streams = Streams(self)
        self.reported_state: tuple[bool, tuple[int, int]] | None = None
        self.busy_frac = 0.0
        self.lpos: Any = None
        self.last_state_wall = -math.inf
        self.plant_lost_reported = False
        self.stale_since_wall: float | None = None  # real time: state stale since (last state)
        self.stale_events = 0
        self.ticks = 0
        self.bad_states = 0
        self.stale_states = 0
        self.text_id = 0
        self.stop = False
        self.state_t_us = 0
        self.state_bufs: tuple[Any, ...] = ()
        self.state64: Any = None

    # --- commands (fc.vehicle.commands) ---------------------------------------------------------
    def _handlers(self) -> dict[int, Any]:
        return commands.handlers(self)

    def mission_start(self, first: int | None = None) -> str | None:
        """Fly the stored mission from item ``first``, by default from the current item
        (0, or what MISSION_SET_CURRENT chose)."""
        if first is None:
            first = self.services.mission.current_seq
        return self.flight.start_mission(self.store.get(), first)

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: flying the mission, go to item ``seq`` now; otherwise it is
        where the next start begins. False (refused) if the jump cannot be flown."""
        f = self.flight
        if f.armed and f.mode == (MAIN_AUTO, SUB_MISSION):
            why = f.start_mission(self.store.get(), seq)
            if why is not None:
                self.text(4, why)
                return False
        return True

    def text(self, severity: int, text: str) -> None:
        print(f"fc: {text}", file=sys.stderr, flush=True)
        # Longer than the 50-character field: MAVLink 2 chunks (id, chunk_seq).
        parts = [text[i:i + 50] for i in range(0, len(text), 50)] or [""]
        self.text_id = self.text_id % 65535 + 1 if len(parts) > 1 else self.text_id
        for seq, part in enumerate(parts):
            msg = ml.statustext(severity, part)
            if len(parts) > 1:
                msg.id, msg.chunk_seq = self.text_id, seq
            self.gcs.send(msg)
            self.tlog.write(msg, self.state_t_us)
        for ob in self.observers:
            ob.on_text(severity, text)

    # --- streams (fc.vehicle.streams) -----------------------------------------------------------
    def load_permille(self) -> int:
        """Share of wall time spent working (not waiting), 0..1000, over the last second."""
        return int(min(1000, self.busy_frac * 1000))

    def plant_alive(self) -> bool:
        return time.monotonic() - self.last_state_wall < self.registry.get("COM_PLNT_LOSS_T")

    def comm_dropped(self) -> int:
        """Packets from ground stations dropped on reception: garbage and bad CRCs, refused
        signatures (unsigned, wrong key, replayed), and messages whose handler failed
        (SYS_STATUS.errors_comm, and the telemetry status)."""
        bad = sum(lk.stats.bad_packets for lk in self.gcs_links)
        refused = self.signing.dropped() if self.signing is not None else 0
        return bad + refused + self.services.errors

    def link_status(self) -> dict[str, Any]:
        """Link, signing and log counters for the telemetry status queryable."""
        counts = [lk.signing_counts() for lk in self.gcs_links]
        return {
            "gcs": {"packets_in": sum(lk.stats.packets_in for lk in self.gcs_links),
                    "bad_packets": sum(lk.stats.bad_packets for lk in self.gcs_links),
                    "handler_errors": self.services.errors},
            "signing": {"on": self.signing is not None,
                        **{k: sum(c[k] for c in counts) for k in ("good", "bad", "unsigned",
                                                                   "rejected")}},
            "log": {"written": self.tlog.packets, "dropped": self.tlog.dropped,
                    "error": None if self.tlog.error is None else str(self.tlog.error)},
            "plant": {"bad_states": self.bad_states, "stale_states": self.stale_states,
                      "stale_spells": self.stale_events},
        }

    def base_mode(self) -> int:
        mode = int(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.flight.armed:
            mode |= int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
        return mode

    # --- plant ---------------------------------------------------------------------------
    def on_plant(self, msg: Any) -> bool:
        """Take one plant message; True if it was a state sample (a tick is due)."""
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.lpos = msg
            return False
        if kind == "DEBUG_FLOAT_ARRAY" and msg.name == STATE64_NAME:
            self.state64 = msg
            return False
        if kind != "HIL_STATE_QUATERNION":
            return False
        if self.ticks and msg.time_usec == self.state_t_us:
            # The same state again (a resend, or a paused plant): answer as before, do not
            # tick twice, so the flight does not depend on how often it was resent.
            self.plant.send_packets(self.last_actuator)
            self.lpos = self.state64 = None
            self.last_state_wall = time.monotonic()  # the plant is alive, only paused
            return False
        if self.ticks and msg.time_usec < self.state_t_us and self.plant_alive():
            # Older than the state last flown: a delayed or reordered duplicate (lockstep
            # time never goes back). Dropped and counted. A plant that was lost and comes
            # back starts again from 0: that one is taken (plant_alive() is then False).
            self.stale_states += 1
            self.lpos = self.state64 = None
            return False
        lpos = self.lpos if (self.lpos is not None
                             and self.lpos.time_boot_ms == msg.time_usec // 1000) else None
        exact = self.state64 if (self.state64 is not None
                                 and self.state64.time_usec == msg.time_usec) else None
        self.lpos = None
        self.state64 = None
        try:
            x12 = exact_state(exact) if exact is not None else \
                state_from_messages(msg, lpos, self.home)
        except (ValueError, ZeroDivisionError):
            self.bad_states += 1
            return False
        self.flight.set_state(x12, msg.time_usec * 1e-6)
        self.state_t_us = int(msg.time_usec)
        now = time.monotonic()
        if self.stale_since_wall is not None:
            self.state_back(now)
        self.last_state_wall = now
        self.plant_lost_reported = False
        self.state_bufs = (exact, lpos, msg)
        return True

    def stale_tick(self, now: float) -> None:
        """Real time, armed, a clock tick without new state: past COM_STALE_T the state is
        stale. The first such tick reports it and switches to LAND (PX4's answer to an
        estimator failure: descend, do not wait for it); every stale tick commands the blind
        descent, since the plant holds the last command it got."""
        age_s = now - self.last_state_wall
        if age_s < self.registry.get("COM_STALE_T"):
            return
        f = self.flight
        if self.stale_since_wall is None:
            self.stale_since_wall = self.last_state_wall
            self.stale_events += 1
            why = f.land()
            self.text(2, f"State stale for {age_s * 1e3:.0f} ms: "
                         + ("landing" if why is None else why))
        f.blind_descent()
        self.send_actuator(False)

    def state_back(self, now: float) -> None:
        """Fresh state after a stale spell: the landing goes on closed-loop, re-planned from
        where the vehicle is now (it sank during the blind descent)."""
        gap_ms = (now - (self.stale_since_wall or now)) * 1e3
        self.stale_since_wall = None
        landing = self.flight.armed and self.flight.mode == (MAIN_AUTO, SUB_LAND)
        if landing:
            self.flight.land()
        self.text(4, f"State back after {gap_ms:.0f} ms" + (": landing" if landing else ""))

    def send_actuator(self, lockstep: bool) -> None:
        f = self.flight
        self.last_actuator = self.plant.pack_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(
            self.state_t_us, f.out[O_OMEGA:O_OMEGA + 4], f.omega_max, f.armed, lockstep))
        self.plant.send_packets(self.last_actuator)

    def control_tick(self) -> None:
        f = self.flight
        ev = f.tick(time.monotonic())
        for sev, text in self.failsafes.check_fence():
            ev.texts.append((sev, text))
        self.send_actuator(not self.a.realtime)
        self.ticks += 1
        self.log_tick()
        self.report(ev)
        for ob in self.observers:
            ob.on_tick(self)

    def log_tick(self) -> None:
        f = self.flight
        t_us = self.state_t_us  # exact: the plant counts time in whole microseconds
        bufs = [m.get_msgbuf() for m in self.state_bufs if m is not None]
        bufs.append(self.plant.pack_fields("DEBUG_FLOAT_ARRAY", (
            t_us, 0, _RECORD_NAME, *flightlog.record(f.armed, f.mode, f.x, f.ref, f.out),
            *_RECORD_PAD)))
        self.tlog.write_packets(bufs, t_us)

    def report(self, ev: Events) -> None:
        for sev, text in ev.texts:
            self.text(sev, text)
        for seq in ev.reached:
            self.services.mission.send_item_reached(seq)
        if ev.current is not None:
            self.services.mission.current_seq = ev.current
            self.services.mission.send_current()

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
        self.setup.send_to(ml.statustext(6, answer), addr)

    # --- GCS -----------------------------------------------------------------------------
    def on_gcs(self, msg: Any, addr: Any, now: float) -> None:
        try:
            if msg.get_type() == "HEARTBEAT" and msg.type == ml.MAV_TYPE_GCS:
                for sev, text in self.failsafes.gcs_heartbeat(now):
                    self.text(sev, text)
            if self.services.handle(msg, addr, now):
                return
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.on_setpoint(msg, now)
        except Exception as exc:  # the FC never dies of what arrives from the network
            self.services.errors += 1
            print(f"fc: error handling {msg.get_type()}: {exc!r}", file=sys.stderr, flush=True)

    def on_setpoint(self, msg: Any, now: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) as MAVSDK's Offboard sends it:
        a position (+ yaw), or a velocity (+ yaw or yaw rate), chosen by type_mask.
        Accelerations are not flown. A setpoint refreshes the loss-of-setpoint timer
        (COM_OF_LOSS_T) only when it is one we can fly."""
        if msg.target_system not in (0, self.sysid):
            return
        mask = int(msg.type_mask)
        if int(msg.coordinate_frame) != int(ml.MAV_FRAME_LOCAL_NED):
            self._setpoint_refused(f"Offboard: frame {msg.coordinate_frame} not supported "
                                   f"(only LOCAL_NED {int(ml.MAV_FRAME_LOCAL_NED)})")
            return
        use_pos = (mask & _POS_IGNORE) == 0
        use_vel = (mask & _VEL_IGNORE) == 0
        if not use_pos and not use_vel:
            self._setpoint_refused("Offboard: need a position or a velocity setpoint "
                                   f"(type_mask {mask:#x})")
            return
        pos = vel = None
        if use_pos:
            if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.z)):
                return
            pos = np.array([msg.y, msg.x, -msg.z])
        if use_vel:
            if not all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.vz)):
                return
            vel = np.array([msg.vy, msg.vx, -msg.vz])
        yaw = math.nan
        if not mask & ml.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(msg.yaw):
            yaw = yaw_ned_to_enu(msg.yaw)
        elif pos is not None:
            yaw = self.flight.yaw
        rate = 0.0
        if not mask & ml.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and \
                math.isfinite(msg.yaw_rate):
            rate = -float(msg.yaw_rate)  # NED yaw rate (clockwise) -> ENU (counter-clockwise)
        self.flight.set_offboard_target(pos, yaw, now, vel, rate)

    def _setpoint_refused(self, text: str) -> None:
        now = time.monotonic()
        if now >= getattr(self, "_setpoint_text_due", 0.0):  # at most one text a second
            self._setpoint_text_due = now + 1.0
            self.text(4, text)

    def poll_gcs(self, now: float) -> None:
        for msg, addr in self.gcs.recv(0.0):
            self.on_gcs(msg, addr, now)
        if self.setup is not None:
            for msg, addr in self.setup.recv(0.0):
                try:
                    self.on_setup(msg, addr)
                except Exception as exc:  # nothing from a socket may stop the FC
                    print(f"fc: error handling {msg.get_type()} on the setup link: {exc!r}",
                          file=sys.stderr, flush=True)
        self.services.tick(now)
        state = (self.flight.armed, self.flight.mode)
        if state != self.reported_state:
            # A mode or arming change is told at once, not at the next 1 Hz heartbeat: a
            # take-off paced at 3x can be over before then, and clients show the mode.
            mission = self.services.mission
            if self.reported_state is not None and self.reported_state[0] and not state[0] \
                    and mission.current_seq >= len(self.store.get()) - 1:
                # Disarmed after the last item: the next start is from the beginning (PX4).
                mission.current_seq = 0
                mission.send_current()
            self.reported_state = state
            self.streams.next_due["HEARTBEAT"] = 0.0
        self.streams.tick(now)
        for sev, text in self.failsafes.check_link(now):
            self.text(sev, text)
        if self.signing is not None:
            for sev, text in self.signing.tick(now):
                self.text(sev, text)
        if self.flight.armed and not self.plant_alive() and not self.plant_lost_reported:
            self.plant_lost_reported = True
            self.flight.disarm(force=True)
            if self.a.realtime:  # the plant holds the last command: tell it to stop
                self.flight.out[O_OMEGA:O_OMEGA + 4] = 0.0
                self.send_actuator(False)
            self.text(2, f"Plant link lost: no state for {self.registry.get('COM_PLNT_LOSS_T'):g}"
                         " s; motors stopped")
        self.check_log(now)

    def check_log(self, now: float) -> None:
        """Tell the operator once when the on-board log stops (disk full or failing), and at
        most every 10 s when a slow disk made it drop records."""
        t = self.tlog
        if t.error is not None:
            if not self.log_error_reported:
                self.log_error_reported = True
                what = "disk full" if t.error.errno == errno.ENOSPC else \
                    f"disk error ({t.error.strerror or t.error})"
                self.text(2, f"Log: {what}, logging stopped ({t.dropped} records lost)")
            return
        if t.dropped > self.log_drops_reported and now >= self.log_text_due:
            self.text(4, f"Log: disk too slow, {t.dropped - self.log_drops_reported} "
                         f"records dropped ({t.dropped} in all)")
            self.log_drops_reported = t.dropped
            self.log_text_due = now + 10.0

    # --- main loop -------------------------------------------------------------------------
    def run(self) -> int:
        self.started_wall = time.monotonic()
        hello_due = 0.0
        next_poll = 0.0
        self.plant_fd = self.plant.fileno()
        self.fds = [self.plant_fd] + [lk.fileno() for lk in self.gcs.links]
        clock = FixedRateClock(1.0 / self.registry.get("CTRL_RATE_HZ")) if self.a.realtime \
            else None
        if clock is not None:
            clock.start()
        have_new = False
        spin_s = self.a.spin_us * 1e-6
        load_due, idle_s = time.monotonic() + 1.0, 0.0
        rt_times = np.empty(REALTIME_RECORD_TICKS if clock is not None else 0)
        n_rt = 0
        while not self.stop:
            now = time.monotonic()
            if not self.plant_alive() and now >= hello_due:
                self.plant.send(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT))  # tell the plant we exist
                hello_due = now + 0.2
            if clock is None:
                # Lockstep: poll the plant first if asked (an FC with a CPU of its own), then
                # sleep in select until the plant or a ground station speaks. Ground
                # stations are served at least every GCS_POLL_S either way.
                ready: list[Any] = []
                polled: list[Any] = []
                if spin_s > 0 and now < next_poll and \
                        now - self.last_state_wall < SPIN_RECENT_S:
                    # Poll only while the plant is answering: a paused or silent one is
                    # waited for in select, not at the cost of a busy CPU.
                    polled = self.plant.recv(min(spin_s, next_poll - now), limit=1,
                                             spin_s=spin_s)
                if polled:
                    idle_s += time.monotonic() - now
                    for msg, _ in polled:
                        if self.on_plant(msg):
                            self.control_tick()
                else:
                    ready, _, _ = select.select(self.fds, [], [], max(0.0, next_poll
                                                                      - time.monotonic()))
                    idle_s += time.monotonic() - now
                if self.plant_fd in ready:
                    # One datagram (the plant's state step); more wait for the next select.
                    for msg, _ in self.plant.recv(0.0, limit=1):
                        if self.on_plant(msg):
                            self.control_tick()
                if len(ready) > (self.plant_fd in ready):
                    next_poll = 0.0  # a ground station spoke: serve it now
            else:
                tick_s = clock.wait()
                idle_s += time.monotonic() - now
                if n_rt < rt_times.size:
                    rt_times[n_rt] = tick_s
                    n_rt += 1
                for msg, _ in self.plant.recv(0.0):
                    have_new = self.on_plant(msg) or have_new
                if have_new:
                    self.control_tick()
                    have_new = False
                elif self.flight.armed:
                    self.stale_tick(tick_s)
            now = time.monotonic()
            if now >= load_due:  # SYS_STATUS.load: the busy share of the last second
                self.busy_frac = max(0.0, 1.0 - idle_s / max(1e-9, now - load_due + 1.0))
                load_due, idle_s = now + 1.0, 0.0
            if now >= next_poll:
                next_poll = now + GCS_POLL_S
                self.poll_gcs(now)
        wall = time.monotonic() - self.started_wall
        print(f"fc: {self.ticks} control ticks in {wall:.2f} s wall ({self.ticks / wall:.0f}/s), "
              f"sim time {self.flight.t_s:.2f} s, bad state samples {self.bad_states}, "
              f"stale (reordered) {self.stale_states}, state-stale spells {self.stale_events}",
              file=sys.stderr, flush=True)
        if clock is not None:
            print(realtime_summary(rt_times[:n_rt], clock.period_s, clock.overruns),
                  file=sys.stderr, flush=True)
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
        return 0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="quad-fc", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plant", default="127.0.0.1:4560", help="plant HOST:PORT")
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--gcs-target", default="127.0.0.1:14550", help="HOST:PORT or none")
    ap.add_argument("--api-target", default="127.0.0.1:14540", help="HOST:PORT or none")
    ap.add_argument("--listen", default="0", help="client listen port; 0 = any, none = off")
    ap.add_argument("--state-dir", default="fc-state", help="params, mission and logs")
    ap.add_argument("--log-file", help="the on-board .tlog (default: STATE_DIR/logs/"
                    "fc-TIME-SYSID.tlog)")
    ap.add_argument("--log-queue", type=int, default=LOG_QUEUE, help="log records held in "
                    "memory while the disk is busy; more are dropped (counted, reported)")
    ap.add_argument("--home", default="47.397742,8.545594,488.0", help="lat,lon,alt")
    ap.add_argument("--realtime", action="store_true", help="own fixed-rate loop")
    add_loop_arguments(ap, "SCHED_FIFO priority 1..99 for the control loop; in real time its "
                           "other threads (log, telemetry, zenoh) one below, at 1 also at 1 "
                           "(0 = normal)",
                       "lockstep: poll for the plant's next state this long before sleeping, "
                       "for an FC with a CPU of its own")
    ap.add_argument("--setup-port", default="none",
                    help="loopback port for the launcher's SETUP_SIGNING (0 = any free; "
                    "none = off)")
    ap.add_argument("--signing-key", help="MAVLink 2 signing key file (32 bytes, 64 hex digits "
                    "or 'passphrase:TEXT'): then only signed packets may change anything")
    telemetry.add_arguments(ap)
    a = ap.parse_args(argv)
    check_loop_arguments(ap, a)
    return a


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    proc = FcProcess(a)
    proc.flight.warm_up()
    # --rt-priority N: the control loop at N, the FC's other threads (log writer, telemetry
    # publisher, zenoh's) at N - 1: above ordinary work, below the loop. Only in real time,
    # where the loop sleeps to its clock: a lockstep loop hardly sleeps, and real-time
    # threads below it on its CPU would never run (ordinary ones still get the 5 % the
    # kernel keeps from real-time work).
    others = max(1, a.rt_priority - 1) if a.rt_priority and a.realtime else 0
    print(f"fc: {prepare_realtime(a.rt_priority, others)}", file=sys.stderr, flush=True)

    def on_signal(signum: int, frame: object) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    listen = proc.listen.port if proc.listen is not None else "none"
    setup = proc.setup.port if proc.setup is not None else "none"
    print(f"READY sysid={a.sysid} listen={listen} gcs={a.gcs_target} api={a.api_target} "
          f"setup={setup} log={proc.log_path}", flush=True)
    return proc.run()


if __name__ == "__main__":
    sys.exit(main())
