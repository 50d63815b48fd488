"""The vehicle: everything the FC decides, with no sockets and no clock.

The process shell (fc.process) feeds it plant messages (``on_plant``), ground-station
messages with their source address (``on_gcs``) and time (wall seconds, monotonic, passed
in; sim time comes with the plant's state), and it answers through the ports it was given:
``gcs`` (a common.mavlink Link to every ground station), ``plant`` (:class:`PlantPort`,
rotor commands) and ``log`` (:class:`FlightLog`, the on-board log). The fuzzers and the
protocol tests build it with the same function (:func:`build_vehicle`) over a MemoryLink,
:class:`PlantRecorder` and :class:`NoLog`.

Plant messages pair up as docs/architecture.md section 8 says (common.hil.StateAssembler); a state
the decoders refuse is counted, never flown; a resent or reordered one is not flown twice.
"""

from __future__ import annotations

import collections
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from common import mavlink as ml
from common.frames import Home, LocalTangentPlane
from common.hil import (
    DECODE_ERRORS,
    N_ACTUATOR_VALUES,
    PlantStep,
    StateAssembler,
    actuator_fields,
    actuator_packet_into,
    step_state,
    warm_fc_kernels,
)
from common.mavlink.compiled import LAYOUT, PACKET_MAX
from common.mavlink.modes import MISSION
from fc.core.control import O_OMEGA
from fc.vehicle import arming, commands, navigation
from fc.vehicle.estimation import Estimation
from fc.vehicle.failsafes import Failsafes
from fc.vehicle.flight import Events, Flight
from fc.vehicle.params import ParamRegistry
from fc.vehicle.record import RecordFramer, record_fields
from fc.vehicle.services import FcMavlinkServices
from fc.vehicle.services.offboard import (
    AttitudeSetpoint,
    decode_attitude_target,
    decode_global_setpoint,
    decode_setpoint,
    is_offboard_message,
)
from fc.vehicle.services.status import StatusSender
from fc.vehicle.stores import MissionStore
from fc.vehicle.streams import Streams

COMPID = 1
# A ground station heard for the first time, or again after this long (wall s), gets our
# HEARTBEAT at once: its connect waits on one, and the 1 Hz stream made that 0.5 s on
# average. At most one such early heartbeat every GREET_MIN_S; GCS_HEARD_MAX addresses kept.
GREET_AFTER_S = 5.0
GREET_MIN_S = 0.1
GCS_HEARD_MAX = 64


class PlantPort(Protocol):
    """The way to the plant: pack a message from its wire-order fields, send packed bytes
    (common.mavlink.UdpLink is one)."""

    def pack_fields(self, name: str, flat: tuple[Any, ...]) -> bytes: ...

    def pack_compiled(self, frame: Callable[[int, int, int], tuple[bytes, int] | None]
                      ) -> bytes | None: ...

    def send_packets(self, buf: bytes) -> None: ...


class FlightLog(Protocol):
    """The on-board log (common.mavlink.TlogWriter is one): writes never block."""

    error: OSError | None
    dropped: int
    epoch_us: int  # a record stamped t_us (sim) is written stamped epoch_us + t_us

    @property
    def path(self) -> Path | None:
        """The file written (None: none; ground stations may download it)."""

    def write(self, msg: Any, t_us: int | None = None) -> None: ...

    def write_packets(self, bufs: Sequence[bytes | bytearray], t_us: int) -> None: ...

    def write_records(self, blob: bytes, n: int) -> None:
        """``n`` records already stamped and framed (fc.vehicle.burst)."""

    def healthy(self) -> bool: ...


class NoLog:
    """A FlightLog that keeps nothing (fuzzers, protocol tests)."""

    error: OSError | None = None
    dropped = 0
    epoch_us = 0
    path: Path | None = None

    def write(self, msg: Any, t_us: int | None = None) -> None:
        pass

    def write_packets(self, bufs: Sequence[bytes | bytearray], t_us: int) -> None:
        pass

    def write_records(self, blob: bytes, n: int) -> None:
        pass

    def healthy(self) -> bool:
        return True


class PlantRecorder:
    """A PlantPort without a socket: packs as a link does and keeps the last datagram."""

    def __init__(self, sysid: int = 1) -> None:
        self.mav = ml.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPID)
        self.sent: list[bytes] = []

    def pack_fields(self, name: str, flat: tuple[Any, ...]) -> bytes:
        return bytes(ml.message_from_fields(name, flat).pack(self.mav))

    def pack_compiled(self, frame: Callable[[int, int, int], tuple[bytes, int] | None]
                      ) -> bytes | None:
        got = frame(self.mav.seq, self.mav.srcSystem, self.mav.srcComponent)
        if got is None:
            return None
        self.mav.seq = (self.mav.seq + got[1]) % 256
        return got[0]

    def send_packets(self, buf: bytes) -> None:
        self.sent = self.sent[-15:] + [buf]


class SampleRate:
    """The rate a simulator samples at, from its time stamps: known once STEADY_SAMPLES
    periods in a row agree to 1 us (then reported once; again after it changes)."""

    STEADY_SAMPLES = 10

    def __init__(self) -> None:
        self.last_us = -1
        self.period_us = 0
        self.steady = 0
        self.reported_us = 0

    def take(self, t_us: int) -> float | None:
        """The rate (Hz) when it has just become steady at a new period, else None."""
        period = t_us - self.last_us if self.last_us >= 0 else 0
        self.last_us = t_us
        if period <= 0 or abs(period - self.period_us) > 1:
            self.period_us, self.steady = period, 0
            return None
        self.steady += 1
        if self.steady < self.STEADY_SAMPLES or self.period_us == self.reported_us:
            return None
        self.reported_us = self.period_us
        return 1e6 / self.period_us


class Vehicle:
    """One vehicle's flight, failsafes, services and streams, wired to its ports."""

    def __init__(self, registry: ParamRegistry, store: MissionStore, home: Home, sysid: int,
                 gcs: ml.Link, plant: PlantPort, log: FlightLog, realtime: bool = False,
                 link_errors: Callable[[], int] = lambda: 0,
                 log_dir: Path | None = None, simulator: bool = False) -> None:
        self.registry = registry
        self.store = store
        self.home = home
        self.sysid = sysid
        self.gcs = gcs
        self.plant = plant
        self.log = log
        self.realtime = realtime
        self.link_errors = link_errors  # packets dropped by the links (CRC, signature)
        self.state_t_us = 0  # sim time of the state last flown (the log's time stamps)
        self.flight = Flight(registry, home)
        registry.add_listener(lambda name, value: self.flight.reload_params())
        self.failsafes = Failsafes(registry, self.flight, store.fence)
        registry.add_listener(lambda name, value: self.failsafes.reload())
        self.estimation = Estimation(registry, LocalTangentPlane(home))
        registry.add_listener(lambda name, value: self.estimation.reload(self.flight.armed))
        self.status = StatusSender(gcs, log=lambda msg: self.log.write(msg, self.state_t_us))
        self.services = FcMavlinkServices(gcs, registry, store, sysid, COMPID,
                                          commands.handlers(self), home_alt_m=home.alt_m,
                                          status=self.status, log_dir=log_dir,
                                          log_current=lambda: self.log.path)
        self.services.mission.on_set_current = self.set_current
        self.services.mission.on_rally_changed = self.rally_changed
        self.rally_changed()
        self.streams = Streams(self)
        self.wall_s = 0.0  # the wall time last passed in (monotonic s)
        self.busy_frac = 0.0  # the process's busy share of the last second (SYS_STATUS)
        self.ticks = 0
        self.bad_states = 0
        self.stale_states = 0
        self.skipped_samples = 0  # a simulator's samples left unanswered (fc.process)
        self.state_bufs: Iterable[Any] = ()  # the step's packets, for the log
        # Flying the truth, a step's sample waits here for the filter until the tick has
        # sent its rotor commands (on_step): nothing before the send reads the filter then.
        self.sample_after_send: PlantStep | None = None
        self.last_actuator = b""
        self.actuator_buf = np.zeros(PACKET_MAX, dtype=np.uint8)  # the compiled packet's
        self.actuator_values = np.empty(N_ACTUATOR_VALUES)
        self.record_framer = RecordFramer()
        self.actuator_lockstep = False
        # simulator: a foreign one behind PX4's interface (fc.process --simulator): it steps on
        # HIL_SENSOR and every sample is answered, once.
        self.simulator = simulator
        self.assembler = StateAssembler(sensor_closes=simulator)
        self.rate = SampleRate()
        self.truth_x12 = np.zeros(12)  # the plant's true state of the step last taken
        self.reported_state: tuple[bool, tuple[int, int]] | None = None
        self._setpoint_text_due = 0.0
        self._gcs_heard: collections.OrderedDict[Any, float] = collections.OrderedDict()
        self._greet_due = 0.0
        # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN accepted: the process restarts the FC (fc.process).
        self.reboot_requested = False
        self.home_valid = False  # home_set's latch

    # --- what the services and streams read (commands.CommandContext, StreamSource) -------
    def text(self, severity: int, text: str) -> None:
        self.status.send(severity, text)

    def send(self, msg: Any) -> None:
        self.gcs.send(msg)

    def send_mission_current(self) -> None:
        self.services.mission.send_current(self.mission_state())

    def mission_state(self) -> int:
        """MISSION_CURRENT's mission_state (MISSION_STATE_*), as PX4 reports it."""
        f = self.flight
        if not self.store.get():
            return int(ml.MISSION_STATE_NO_MISSION)
        if f.mission_finished:
            return int(ml.MISSION_STATE_COMPLETE)
        if f.mode == MISSION and f.armed:
            return int(ml.MISSION_STATE_ACTIVE)
        return int(ml.MISSION_STATE_PAUSED if f.armed and f.mission else
                   ml.MISSION_STATE_NOT_STARTED)

    def plant_alive(self) -> bool:
        return self.failsafes.plant_alive(self.wall_s)

    def fence_status(self) -> tuple[bool, bool]:
        return self.failsafes.fence_status()

    def crashed(self) -> bool:
        return self.failsafes.crashed()

    def arming_checks(self) -> arming.Evaluation:
        """The arming checks now (fc.vehicle.arming): the one evaluation SYS_STATUS and the
        ARM command both read."""
        if not self.flight.armed:
            self.estimation.reload(False)  # EKF2_EN as set now: it is taken at the arm
        return arming.evaluate(self)

    def arm_problem(self) -> str | None:
        return self.arming_checks().refusal()

    def arm(self, force: bool = False) -> str | None:
        """Arm if the checks pass (``force``: PX4's force arm skips those a pilot may
        override, and clears a crash); else ``Preflight Fail: <reason>``."""
        if self.flight.armed:
            return None
        ev = self.arming_checks()
        why = ev.refusal(force)
        if why is not None:
            return arming.PREFLIGHT_FAIL + why
        for warning in ev.warnings():
            self.text(ml.MAV_SEVERITY_WARNING, "Preflight: " + warning)
        why = self.flight.arm(self.plant_alive())
        if why is None and force:
            self.failsafes.crashed_since_boot = False
        return why

    def request_reboot(self) -> str | None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: on the ground, the FC restarts (fc.process)
        once the answer is sent; refused armed."""
        if self.flight.armed:
            return "Reboot denied: armed"
        self.reboot_requested = True
        self.text(ml.MAV_SEVERITY_INFO, "Rebooting")
        return None

    def log_healthy(self) -> bool:
        return self.log.healthy()

    def load_permille(self) -> int:
        """Share of wall time spent working (not waiting), 0..1000, over the last second."""
        return int(min(1000, self.busy_frac * 1000))

    def comm_dropped(self) -> int:
        """Packets from ground stations dropped on reception: garbage and bad CRCs, refused
        signatures (the links count those), and messages whose handler failed
        (SYS_STATUS.errors_comm, and the telemetry status)."""
        return self.link_errors() + self.services.errors

    def home_set(self) -> bool:
        """Home is set (and HOME_POSITION sent) once the estimate has a valid global position,
        as PX4's commander sets it, and stays set: a ground station that waits for home (as
        MAVSDK's health does) then finds the vehicle ready to arm. On the truth path the
        state is valid from the start."""
        if not self.home_valid:
            self.home_valid = not self.estimation.use_ekf or \
                arming.estimate_not_aligned(self) is None
        return self.home_valid

    def sensor_health(self) -> tuple[int, int]:
        return self.estimation.health(self.flight.t_s)

    def estimator_status(self) -> dict[str, Any]:
        return self.estimation.status_fields(self.state_t_us)

    def gps_fix(self) -> tuple[int, int, float, float]:
        return self.estimation.gps_fix()

    def base_mode(self) -> int:
        mode = int(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.flight.armed:
            mode |= int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
        return mode

    def mission_start(self, first: int | None = None) -> str | None:
        """Fly the stored mission from item ``first``, by default from the current item
        (0, or what MISSION_SET_CURRENT chose)."""
        if first is None:
            first = self.services.mission.current_seq
        return self.flight.start_mission(self.store.get(), first)

    def rally_changed(self) -> None:
        """The rally points RTL may return to (fc.vehicle.navigation), from the store."""
        self.flight.rally_enu_m = navigation.rally_enu(self.services.mission.rally.get(),
                                                       self.home)

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: flying the mission, go to item ``seq`` now; otherwise it is
        where the next start begins. False (refused) if the jump cannot be flown."""
        f = self.flight
        if f.armed and f.mode == MISSION:
            why = f.start_mission(self.store.get(), seq)
            if why is not None:
                self.text(ml.MAV_SEVERITY_WARNING, why)
                return False
        return True

    def texts(self, lines: list[tuple[int, str]]) -> None:
        for sev, text in lines:
            self.text(sev, text)

    def warm_up(self) -> None:
        """Load (or compile) every kernel of the tick before the first one: the controller's,
        the filter's, the compiled step's (a first-call pause would look like a dead FC)."""
        self.flight.warm_up()
        self.estimation.warm_up()
        warm_fc_kernels()
        self.record_framer.warm_up()

    # --- plant -------------------------------------------------------------------------
    def on_plant(self, msg: Any, now_wall_s: float) -> bool:
        """Take one plant message; True if it closed a state step (a tick is due)."""
        if self.sample_after_send is not None:  # its tick did not run (fc.process)
            self.take_sample_after_send()
        if type(msg) is PlantStep:
            return self.on_step(msg, now_wall_s)
        hil = self.assembler.take(msg)
        if hil is None or not self._fresh(int(hil.time_usec), now_wall_s):
            return False
        exact, lpos = self.assembler.parts(hil)
        sensor, gps = self.assembler.sensors(hil)
        crash = self.assembler.take_crash()  # the plant's crash report with this step
        x12 = self._truth_of(hil, exact, lpos, sensor)
        if x12 is None:
            if self.simulator and self.last_actuator:
                # A simulator in lockstep waits for an answer to every sample: the last
                # command again, as a flight controller that skipped a bad sample would.
                self.plant.send_packets(self.last_actuator)
            return False
        if self.simulator:
            self.follow_rate(int(hil.time_usec))
        self.estimation.take(sensor, gps)
        msgs = (exact, lpos, sensor, *gps) + ((hil,) if hil is not sensor else ())
        # The plant's own state with its report, unless the step had none (a sample only)
        crash_truth = None if hil.get_type() == "HIL_SENSOR" else x12
        self._fly(x12, int(hil.time_usec), now_wall_s, crash, crash_truth,
                  tuple(m.get_msgbuf() for m in msgs if m is not None))
        return True

    def on_step(self, step: PlantStep, now_wall_s: float) -> bool:
        """Our plant's step without a crash report, decoded by one compiled call
        (common.hil.PlantStep): what :meth:`on_plant` does with its messages. Behind a part
        of a step kept from before, its messages go that way."""
        if not self.assembler.empty():
            closed = False
            for msg in step.messages():
                closed = self.on_plant(msg, now_wall_s) or closed
            return closed
        if not self._fresh(step.t_us, now_wall_s):
            return False
        if self.estimation.use_ekf or self.failsafes.crash.active:
            self.estimation.take_step(step.values, step.sensor_at, step.gps_at)
        else:  # the filter is not flown, nor (no crash) read by a failsafe before the send
            self.sample_after_send = step
        self._fly(step.x12, step.t_us, now_wall_s, None, step.x12, step.packets)
        return True

    def fly_sampled_step(self, step: PlantStep, now_wall_s: float) -> None:
        """A step the filter has taken (flying the EKF, fc.vehicle.burst): the rest of
        :meth:`on_step`."""
        self.wall_s = now_wall_s
        self._fly(step.x12, step.t_us, now_wall_s, None, step.x12, step.packets)

    def _fresh(self, t_us: int, now_wall_s: float) -> bool:
        """A step of time ``t_us`` closed: True if it is to be flown; a resend of the last
        one is answered again, an older one dropped (both forgotten)."""
        self.wall_s = now_wall_s
        pm = self.failsafes.plant
        if self.ticks and t_us == self.state_t_us:
            # The same state again (a resend, or a paused plant): answer as before, do not
            # tick twice, so the flight does not depend on how often it was resent.
            self.plant.send_packets(self.last_actuator)
            self.assembler.forget()
            pm.last_state_wall_s = now_wall_s  # the plant is alive, only paused
            return False
        if self.ticks and t_us < self.state_t_us and self.plant_alive():
            # Older than the state last flown: a delayed or reordered duplicate (lockstep
            # time never goes back). Dropped and counted. A plant that was lost and comes
            # back starts again from 0: that one is taken (plant_alive() is then False).
            self.stale_states += 1
            self.assembler.forget()
            return False
        return True

    def _fly(self, x12: Any, t_us: int, now_wall_s: float, crash: str | None,
             crash_truth: Any, packets: Iterable[Any]) -> None:
        """The step's state taken (the estimator has had its sensors): the state flown, the
        failsafes told, and the step's packets kept for the log."""
        est = self.estimation
        # The state flown: the estimate (EKF2_EN 1; it coasts on the last good IMU sample
        # when none came, fc.vehicle.failsafes acting on a lost IMU) or the true state.
        self.flight.set_state(est.x12 if est.use_ekf else x12, t_us * 1e-6)
        self.truth_x12 = x12
        self.state_t_us = t_us
        texts = self.failsafes.state_arrived(now_wall_s)
        if crash is not None:
            texts = texts + self.failsafes.plant_crashed(crash, crash_truth)
        if texts:
            self.texts(texts)
        self.state_bufs = packets

    def _truth_of(self, hil: Any, exact: Any, lpos: Any, sensor: Any) -> Any:
        """The step's true state (12), or None for a step the FC cannot fly (counted): one
        that does not decode, or a simulator's sample without its state when the FC flies
        on the truth (EKF2_EN 0). Flying the EKF, a sample without a state is flown, and
        the last truth stands in for the log."""
        if hil.get_type() == "HIL_SENSOR":
            if not self.estimation.use_ekf:
                self.bad_states += 1
                return None
            return self.truth_x12
        try:
            return step_state(hil, exact, lpos, self.home, sensor if self.simulator else None)
        except DECODE_ERRORS:
            self.bad_states += 1
            return None

    def follow_rate(self, t_us: int) -> None:
        """A simulator steps at its own rate and each sample is one tick (PX4's lockstep): once
        its period is steady, CTRL_RATE_HZ follows it (disarmed only), and says so."""
        hz = self.rate.take(t_us)
        if hz is None or self.flight.armed:
            return
        if abs(hz - self.registry.get("CTRL_RATE_HZ")) > 0.01 * hz:
            try:
                self.registry.set("CTRL_RATE_HZ", float(round(hz)))
            except ValueError as exc:
                self.text(ml.MAV_SEVERITY_CRITICAL, f"Simulator rate {hz:.0f} Hz: {exc}"[:50])
                return
            self.text(ml.MAV_SEVERITY_INFO, f"Simulator steps at {hz:.0f} Hz: CTRL_RATE_HZ set")

    def send_actuator(self, lockstep: bool) -> None:
        """The rotor commands to the plant: one compiled call frames the packet
        (common.hil.actuator_packet_into); a signed link, or a value the kernel declines,
        packs it field by field. The same bytes either way."""
        self.actuator_lockstep = lockstep
        buf = self.plant.pack_compiled(self.frame_actuator)
        if buf is None:
            f = self.flight
            buf = self.plant.pack_fields("HIL_ACTUATOR_CONTROLS", actuator_fields(
                self.state_t_us, f.out[O_OMEGA:O_OMEGA + 4], f.omega_max, f.armed, lockstep))
        self.last_actuator = buf
        self.plant.send_packets(buf)

    def frame_actuator(self, seq: int, sysid: int, compid: int) -> tuple[bytes, int] | None:
        f = self.flight
        end = actuator_packet_into(self.actuator_buf, LAYOUT, self.state_t_us,
                                   f.out[O_OMEGA:O_OMEGA + 4], f.omega_max, f.armed,
                                   self.actuator_lockstep, seq, sysid, compid,
                                   self.actuator_values)
        return None if end < 0 else (self.actuator_buf[:end].tobytes(), 1)

    def control_tick(self, now_wall_s: float) -> None:
        """One control tick on the state just taken: failsafes, controller, rotor commands
        to the plant, the log record, and what the tick has to report."""
        self.wall_s = now_wall_s
        texts = self.failsafes.check_offboard(now_wall_s) + self.failsafes.check_attitude()
        if self.sample_after_send is not None and self.failsafes.crash.active:
            self.take_sample_after_send()  # a crash just now: the rest check reads the filter
        texts += self.failsafes.check_crash_rest(self.estimation, self.flight.t_s)
        blind, est_texts = self.failsafes.check_estimate(self.estimation, self.flight.t_s)
        texts += est_texts
        if blind:  # no attitude estimate: the controller is not run (flight.py, failsafes)
            ev = Events()
        else:
            ev = self.flight.tick()
        if texts:
            ev.texts[:0] = texts
        fence = self.failsafes.check_fence()
        if fence:
            ev.texts.extend(fence)
        self.finish_tick(ev)

    def finish_tick(self, ev: Events) -> None:
        """A control tick after its controller: the rotor commands to the plant, the
        sample kept for after the send, the log record, what the tick has to report."""
        self.send_actuator(not self.realtime)
        if self.sample_after_send is not None:
            self.take_sample_after_send()
        self.ticks += 1
        self.log_tick()
        self.report(ev)

    def take_sample_after_send(self) -> None:
        """The filter on the sample :meth:`on_step` kept for after the send."""
        step, self.sample_after_send = self.sample_after_send, None
        assert step is not None
        self.estimation.take_step(step.values, step.sensor_at, step.gps_at)

    def stale_tick(self, now_wall_s: float) -> None:
        """Real time, armed, a clock tick without new state (fc.vehicle.failsafes)."""
        self.wall_s = now_wall_s
        send, texts = self.failsafes.stale_tick(now_wall_s)
        self.texts(texts)
        if send:
            self.send_actuator(False)

    def log_tick(self) -> None:
        """The step's packets and the tick's record (fc.vehicle.record: one compiled call; a
        signed link, or a value the kernel declines, packs it field by field) to the log."""
        f = self.flight
        t_us = self.state_t_us  # exact: the plant counts time in whole microseconds
        bufs = list(self.state_bufs)
        buf = self.plant.pack_compiled(self.frame_record)
        if buf is None:
            buf = self.plant.pack_fields("DEBUG_FLOAT_ARRAY", record_fields(
                t_us, f.armed, f.mode, f.x, f.ref, f.out))
        bufs.append(buf)
        self.log.write_packets(bufs, t_us)

    def frame_record(self, seq: int, sysid: int, compid: int) -> tuple[bytes, int] | None:
        f = self.flight
        return self.record_framer.frame(self.state_t_us, f.armed, f.mode, f.x, f.ref, f.out,
                                        seq, sysid, compid)

    def report(self, ev: Events) -> None:
        if ev.texts:
            self.texts(ev.texts)
        for seq in ev.reached:
            self.services.mission.send_item_reached(seq)
        if ev.current is not None:
            self.services.mission.current_seq = ev.current
            self.services.mission.send_current()

    # --- ground stations ---------------------------------------------------------------
    def on_gcs(self, msg: Any, addr: Any, now_wall_s: float) -> None:
        self.wall_s = now_wall_s
        try:
            if msg.get_type() == "HEARTBEAT" and msg.type == ml.MAV_TYPE_GCS:
                self.texts(self.failsafes.gcs_heartbeat(now_wall_s))
                self._greet(addr, now_wall_s)
            if self.services.handle(msg, addr, now_wall_s):
                return
            if is_offboard_message(msg.get_type()):
                self.on_setpoint(msg, now_wall_s)
        except Exception as exc:  # the FC never dies of what arrives from the network
            self.services.errors += 1
            print(f"fc: error handling {msg.get_type()}: {exc!r}", file=sys.stderr, flush=True)

    def _greet(self, addr: Any, now_wall_s: float) -> None:
        """A ground station new to us (or back after GREET_AFTER_S): our HEARTBEAT now."""
        last = self._gcs_heard.pop(addr, None)
        self._gcs_heard[addr] = now_wall_s
        if len(self._gcs_heard) > GCS_HEARD_MAX:
            self._gcs_heard.popitem(last=False)
        if (last is None or now_wall_s - last > GREET_AFTER_S) and \
                now_wall_s >= self._greet_due:
            self._greet_due = now_wall_s + GREET_MIN_S
            self.streams.next_due["HEARTBEAT"] = 0.0

    def on_setpoint(self, msg: Any, now_wall_s: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, _GLOBAL_INT, SET_ATTITUDE_TARGET
        (fc.vehicle.services.offboard). A setpoint refreshes the loss-of-setpoint timer
        (COM_OF_LOSS_T) only when it can be flown."""
        if msg.target_system not in (0, self.sysid):
            return
        kind = msg.get_type()
        f = self.flight
        sp = decode_attitude_target(msg) if kind == "SET_ATTITUDE_TARGET" else \
            decode_global_setpoint(msg, f.yaw, f.home) if kind.endswith("GLOBAL_INT") else \
            decode_setpoint(msg, f.yaw, f.pos.copy())
        if isinstance(sp, str):
            if now_wall_s >= self._setpoint_text_due:  # at most one text a second
                self._setpoint_text_due = now_wall_s + 1.0
                self.text(ml.MAV_SEVERITY_WARNING, sp)
            return
        if isinstance(sp, AttitudeSetpoint):
            f.set_attitude_target(sp.euler_enu_rad, sp.rates_flu_radps, sp.thrust, now_wall_s)
        elif sp is not None:
            f.set_offboard_target(sp.pos_enu_m, sp.yaw_rad, now_wall_s, sp.vel_enu_mps,
                                  sp.yaw_rate_radps, sp.acc_enu_mps2)

    def poll(self, now_wall_s: float) -> None:
        """The time-driven work between ground-station messages: upload retries, a mode
        or arming change told at once, the streams, and the time-driven failsafes."""
        self.wall_s = now_wall_s
        self.services.tick(now_wall_s)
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
            self.streams.next_due["CURRENT_MODE"] = 0.0  # the spec: emitted on a change
        self.streams.tick(now_wall_s)
        self.texts(self.failsafes.check_link(now_wall_s))

    def check_plant(self, now_wall_s: float) -> None:
        """The plant lost, armed: disarmed (fc.vehicle.failsafes.PlantMonitor: in real time
        no state for COM_PLNT_LOSS_T; in lockstep that and its port closed); in real time
        the plant holds the last command, so it is told to stop."""
        self.wall_s = now_wall_s
        texts = self.failsafes.check_plant_lost(now_wall_s)
        if texts and self.realtime:
            self.flight.out[O_OMEGA:O_OMEGA + 4] = 0.0
            self.send_actuator(False)
        self.texts(texts)

    def check_log(self, now_wall_s: float) -> None:
        self.texts(self.failsafes.check_log(self.log.error, self.log.dropped, now_wall_s))


def build_vehicle(registry: ParamRegistry, store: MissionStore, home: Home, sysid: int,
                  gcs: ml.Link, plant: PlantPort | None = None, log: FlightLog | None = None,
                  realtime: bool = False,
                  link_errors: Callable[[], int] = lambda: 0,
                  log_dir: Path | None = None, simulator: bool = False) -> Vehicle:
    """The FC's one wiring, used by the process, the fuzzers and the protocol tests;
    ``log_dir``: the directory whose .tlog files ground stations may download;
    ``simulator``: the plant is a simulator behind PX4's interface (Vehicle)."""
    return Vehicle(registry, store, home, sysid, gcs,
                   plant if plant is not None else PlantRecorder(sysid),
                   log if log is not None else NoLog(), realtime, link_errors, log_dir,
                   simulator)
