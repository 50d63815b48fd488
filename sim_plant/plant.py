"""`quad-plant` / `python -m sim_plant`: the simulated quadrotor as a MAVLink process.

Binds UDP (default 127.0.0.1:4560), prints one ``READY port=N`` line, then waits for the
FC's first packet to learn its address. Each state step it sends LOCAL_POSITION_NED +
HIL_STATE_QUATERNION (common.hil) and takes HIL_ACTUATOR_CONTROLS.

- Lockstep (default): the plant advances only when the actuator message for its last
  state has arrived, so a flight is deterministic. ``--speed F`` paces it to F x wall time;
  ``--unpaced`` runs as fast as the two processes can go.
- ``--realtime``: physics steps on the wall clock; the latest command is held.

A state that leaves the model's validity ends the flight as a crash (sim_plant.crash):
the plant says so on stderr and to the FC (common.hil, the crash report), holds the vehicle
at rest on the ground and lives on; once the FC has disarmed and armed again the vehicle
flies from where it lies. ``--inject-nan-at-s T`` (tests only) makes the first state at or
after sim time T non-finite, to force one.

The vehicle's parameters (``--param ID=VALUE``, one per parameter of the FC's set, as a
launcher passes them) give the airframe through ``common.airframe.airframe_from_params``,
the same mapping the FC's model uses, and the state rate (CTRL_RATE_HZ: in lockstep the FC
runs its controller once per state).

Ends cleanly on SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
import time
from typing import Any

import numpy as np

from common import mavlink as link
from common.airframe import QuadParams, airframe_from_params
from common.clock import add_loop_arguments, check_loop_arguments, prepare_realtime
from common.frames import DEFAULT_HOME, Home, LocalTangentPlane
from common.hil import (
    ARMED_MODE_FLAG,
    N_STEP_VALUES,
    NO_FIX,
    PLANT_COMPID,
    STEP_BUF_BYTES,
    ActuatorDecoder,
    crash_report,
    rotor_commands,
    state_fields,
    step_packet_count,
    step_packets_into,
    warm_plant_kernels,
)
from common.hil_sensors import N_GPS_VALUES, gps_due, gps_wire, sensor_fields
from common.mavlink.compiled import LAYOUT
from common.measurements import new_measurement
from common.parameters import SPEC_BY_NAME
from common.state_layout import X_X, X_Y
from sim_plant.burst import STOP_FRAMED, STOP_STEP, BurstEnd, LockstepBurst
from sim_plant.crash import (
    CRASH_NONE,
    CRASH_NONFINITE,
    advance_checked,
    crash_reason,
    crashed_state,
)
from sim_plant.dynamics import new_work
from sim_plant.faults import KINDS as FAULT_KINDS
from sim_plant.faults import Fault, faulted_copy, parse_fault
from sim_plant.params import D_WIND, DISTURBANCE_KINDS, Disturbance, initial_state
from sim_plant.sensors import (
    PROFILES,
    SensorProfile,
    load_profile,
    new_accel_scratch,
    new_sensor_state,
    sensors_sample,
    true_acceleration,
)
from sim_plant.step import CRASHED, rotor_commands_into, step_and_frame
from sim_plant.wind import WindProfile, new_wind_state, wind_step

RESEND_S = 0.005
"""Lockstep: resend the last state after this long without its answer (several times what
an FC's answer takes, bench/RESULTS.md); a lost datagram (either way) costs this much, and a
resend the FC has already answered is answered again without a second tick."""
PAUSED_RESEND_S = 0.05
FC_SILENT_S = 0.5
"""A hello from another address is taken only after the FC has been silent this long."""


class Plant:
    """The simulation state and its stepping; the socket loop is in :func:`run`."""

    def __init__(self, params: QuadParams, dist: Disturbance, phys_rate_hz: float,
                 state_rate_hz: float, home: Home, exact: bool = True,
                 sensors: SensorProfile | None = None, wind: WindProfile | None = None,
                 seed: int = 0, faults: tuple[Fault, ...] = ()) -> None:
        # What it was made with: a reset (the FC's reboot) starts it again from these.
        self._start = (params, dist, phys_rate_hz, state_rate_hz, home, exact, sensors,
                       wind, seed, faults)
        self.p = params.as_array()
        self.dist = dist.as_array()
        self.sensor_last = False  # PX4's interface (--listen tcp:): HIL_SENSOR closes a step
        self.dt_us = int(round(1e6 / phys_rate_hz))
        if abs(self.dt_us - 1e6 / phys_rate_hz) > 1e-9:
            raise ValueError(f"physics rate {phys_rate_hz} Hz is not a whole number of us")
        self.dt = self.dt_us * 1e-6
        ratio = phys_rate_hz / state_rate_hz
        self.steps = int(round(ratio))
        if self.steps < 1 or abs(ratio - self.steps) > 1e-9:
            raise ValueError(f"physics rate {phys_rate_hz} Hz is not a multiple of the state "
                             f"rate {state_rate_hz} Hz")
        self.x = initial_state()
        self.x_prev = self.x.copy()  # the state before the last step (sim_plant.crash)
        self.work = new_work()
        self.omega = np.zeros(4)
        self.k = 0  # physics steps done
        self.plane = LocalTangentPlane(home)
        self.exact = exact
        self.omega_max = params.omega_max_radps
        self.paused = False
        self.crash: str | None = None  # why the flight ended; None while the vehicle flies
        self.report_crash = False  # send the crash report with each state (until disarmed)
        self.disarmed_since_crash = False
        self.crashes = 0
        self.inject_nan_at_us: int | None = None  # tests: a non-finite state at this time
        self.hold_at_us: int | None = None  # lockstep: pause once sim time reaches this
        # Sensors (what a real FC sees): sampled once per state step from the true state, sent as
        # HIL_SENSOR/HIL_GPS; the wind of each step goes into the disturbance's D_WIND slots.
        self.home_alt_m = home.alt_m
        prof = (sensors or PROFILES["ideal"]).as_array(state_rate_hz, params.g_mps2)
        self.prof = prof
        self.sstate, self.srng = new_sensor_state(prof, seed)
        self.meas = new_measurement()
        self.accel = np.zeros(3)
        self.accel_scratch = new_accel_scratch()
        self.faults = faults
        wind = wind or WindProfile()
        self.wind = wind.as_array(self.dt * self.steps)
        self.wstate, self.wrng = new_wind_state(self.wind, seed)
        self.windy = wind != WindProfile()
        self.step_buf = np.zeros(STEP_BUF_BYTES, dtype=np.uint8)  # the compiled step's bytes
        self.step_values = np.empty(N_STEP_VALUES)
        self.fix_values = np.zeros(N_GPS_VALUES)  # the step's HIL_GPS, framed with it
        self._sample()

    def reset(self) -> None:
        """Back to the start state (sim time 0, at rest at home, no crash, sensor and wind
        streams from their seeds), as the FC's reboot asks; paused stays as it was."""
        paused, sensor_last, crashes = self.paused, self.sensor_last, self.crashes
        self.__init__(*self._start)  # type: ignore[misc]
        self.paused, self.sensor_last, self.crashes = paused, sensor_last, crashes
        print("plant: reset to the start state (the FC rebooted)", file=sys.stderr, flush=True)

    def warm_up(self) -> None:
        """Load (or compile) the kernels now, so READY means ready: a first-call JIT pause
        in the loop would look like a dead plant to the FC."""
        x, x_prev = self.x.copy(), self.x.copy()
        advance_checked(x, x_prev, self.omega, 0.0, self.steps, self.dt, self.p, self.dist,
                        self.work)
        state_fields(x, 0, self.plane, self.exact)
        sensor_fields(self.meas, 0, self.plane)
        self._frame_step(0, 1, PLANT_COMPID)
        rotor_commands_into(0.0, 0.0, 0.0, 0.0, False, self.omega_max, np.zeros(4))
        step_and_frame(x, x_prev, np.zeros(4), 0.0, self.steps, self.dt, self.p, self.dist,
                       self.work.copy(), 0.0, self.accel_scratch.copy(), np.zeros(3),
                       self.home_alt_m, self.prof, self.sstate.copy(), self.srng.copy(),
                       self.meas.copy(), self.step_buf.copy(), LAYOUT, 0, self.plane.geo,
                       self.fix_values.copy(), self.exact, self.sensor_last, 0, 1, PLANT_COMPID,
                       self.step_values.copy())
        warm_plant_kernels()
        LockstepBurst(0.0, 0.0).warm_up(self)

    def _sample(self) -> None:
        """The sensors' sample of the state now (once per step: a resent state is the same)."""
        t_s = self.t_us * 1e-6
        true_acceleration(self.x, self.omega, t_s, self.p, self.dist, self.accel_scratch,
                          self.accel)
        sensors_sample(self.x, self.accel, t_s, self.home_alt_m, self.prof, self.sstate,
                       self.srng, self.meas)
        self.sent_meas = faulted_copy(self.faults, t_s, self.meas) if self.faults else \
            self.meas

    @property
    def t_us(self) -> int:
        return self.k * self.dt_us  # exact: sim time is counted in whole microseconds

    def command(self, msg: Any) -> None:
        """Take a HIL_ACTUATOR_CONTROLS: the rotor commands from now on. After a crash they
        are ignored; the FC's first disarmed command ends the crash report, its next armed
        one the crash (the vehicle flies again from where it lies)."""
        if self.crash is None:  # rotor_commands by one compiled call, to the bit
            c = msg.controls
            rotor_commands_into(c[0], c[1], c[2], c[3], bool(msg.mode & ARMED_MODE_FLAG),
                                self.omega_max, self.omega)
            return
        self.omega = rotor_commands(msg, self.omega_max)
        if not msg.mode & ARMED_MODE_FLAG:
            self.report_crash = False
            self.disarmed_since_crash = True
        elif self.disarmed_since_crash:
            print(f"plant: armed again at t={self.t_us * 1e-6:.3f} s: flying from "
                  f"({self.x[X_X]:.2f}, {self.x[X_Y]:.2f}) m ENU", file=sys.stderr, flush=True)
            self.crash = None

    def advance(self) -> None:
        """One state period: ``steps`` physics steps with the command held; after a crash,
        time only (the vehicle lies still, whatever the rotors are told)."""
        self._physics(self._start_step())

    def advance_framed(self, sock: link.UdpLink | link.TcpLink) -> bytes | None:
        """:meth:`advance`, and the next state's datagram framed in the same compiled call
        (sim_plant.step) where it can be: the bytes :meth:`packets` would give now (the
        caller sends them before it packs anything else), or None (it packs them at the
        send, as :meth:`packets`)."""
        if self.crash is not None or self.faults or self.inject_nan_at_us is not None:
            self.advance()
            return None
        t0_s = self._start_step()
        stepped = False

        def frame(seq: int, sysid: int, compid: int) -> tuple[bytes, int] | None:
            nonlocal stepped
            stepped = True
            return self._step_and_frame(t0_s, seq, sysid, compid)

        buf = sock.pack_compiled(frame)
        if not stepped:  # a signed link: the codec framed nothing, nothing ran
            self._physics(t0_s)
        return buf

    def _step_and_frame(self, t0_s: float, seq: int, sysid: int, compid: int
                        ) -> tuple[bytes, int] | None:
        end = step_and_frame(self.x, self.x_prev, self.omega, t0_s, self.steps,
                             self.dt, self.p, self.dist, self.work, self.t_us * 1e-6,
                             self.accel_scratch, self.accel, self.home_alt_m, self.prof,
                             self.sstate, self.srng, self.meas, self.step_buf, LAYOUT,
                             self.t_us, self.plane.geo, self.fix_values, self.exact,
                             self.sensor_last,
                             seq, sysid, compid, self.step_values)
        buf = self.finish_step(end)
        return None if buf is None else (buf, step_packet_count(self.exact, gps_due(self.meas)))

    def finish_step(self, end: int) -> bytes | None:
        """After the compiled step (sim_plant.step's end code): the datagram it framed, or
        None (then :meth:`packets` frames it at the send)."""
        if end >= 0:
            return self.step_buf[:end].tobytes()
        if end <= CRASHED:  # as advance: the crash, then the sample of where it lies
            self._crashed(CRASHED - end)
            self._sample()
        return None  # DECLINED: sampled

    def _start_step(self) -> float:
        """Sim time moves on a state period (the wind with it); the period's start (s)."""
        t0_s = self.k * self.dt
        self.k += self.steps
        if self.windy:
            wind_step(self.wind, self.wstate, self.wrng, self.dist[D_WIND:D_WIND + 3])
        return t0_s

    def _physics(self, t0_s: float) -> None:
        if self.crash is not None:
            self._sample()
            return
        code = advance_checked(self.x, self.x_prev, self.omega, t0_s, self.steps, self.dt,
                               self.p, self.dist, self.work)
        if self.inject_nan_at_us is not None and self.t_us >= self.inject_nan_at_us:
            self.inject_nan_at_us = None
            self.x[:] = math.nan
            code = CRASH_NONFINITE
        if code != CRASH_NONE:
            self._crashed(int(code))
        self._sample()

    def _crashed(self, code: int) -> None:
        self.crash = crash_reason(code, self.x_prev, self.x)
        self.x[:] = crashed_state(self.x_prev)
        self.omega = np.zeros(4)
        self.report_crash = True
        self.disarmed_since_crash = False
        self.crashes += 1
        print(f"plant: CRASH at t={self.t_us * 1e-6:.3f} s: {self.crash}; the vehicle lies "
              f"at ({self.x[X_X]:.2f}, {self.x[X_Y]:.2f}) m ENU until the FC disarms and arms "
              "again", file=sys.stderr, flush=True)

    def packets(self, sock: link.UdpLink | link.TcpLink) -> bytes:
        """This step's state messages, packed by ``sock`` into one datagram by one compiled
        call (common.hil.step_packets_into); after a crash, the crash report first
        (common.hil). A step the kernel declines, or a signed link, packs field by field:
        the same bytes."""
        buf = sock.pack_compiled(self._frame_step)
        if buf is None:
            buf = self._packets_by_fields(sock)
        if self.report_crash and self.crash is not None:
            return sock.pack(crash_report(self.crash)) + buf
        return buf

    def _frame_step(self, seq: int, sysid: int, compid: int) -> tuple[bytes, int] | None:
        with_gps = gps_due(self.sent_meas)
        fix = np.array(gps_wire(self.sent_meas, self.plane), dtype=np.float64) \
            if with_gps else NO_FIX
        end = step_packets_into(self.step_buf, LAYOUT, self.x, self.t_us, self.plane.geo,
                                self.sent_meas, fix, with_gps, self.exact, self.sensor_last,
                                seq, sysid, compid, self.step_values)
        if end < 0:
            return None
        return self.step_buf[:end].tobytes(), step_packet_count(self.exact, with_gps)

    def _packets_by_fields(self, sock: link.UdpLink | link.TcpLink) -> bytes:
        t_us, pack = self.t_us, sock.pack_fields
        sensors = sensor_fields(self.sent_meas, t_us, self.plane)
        state = state_fields(self.x, t_us, self.plane, self.exact)
        # Our FC's UDP step ends with HIL_STATE_QUATERNION; PX4's simulator interface steps
        # on HIL_SENSOR, sent last (as RotorPy and Gazebo do).
        order = (*state, *sensors) if self.sensor_last else (*sensors, *state)
        return b"".join([pack(name, flat) for name, flat in order])


LISTEN_HELP = ("serve PX4's simulator interface instead: listen on TCP (PORT 0: any free one) "
               "for an autopilot, PX4 or ours (quad-fc --simulator), and step in lockstep with "
               "it")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="quad-plant", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=4560, help="UDP port; 0 = any free port")
    ap.add_argument("--listen", metavar="tcp:HOST:PORT", default=None, help=LISTEN_HELP)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="step on the wall clock")
    mode.add_argument("--unpaced", action="store_true", help="lockstep as fast as possible")
    ap.add_argument("--speed", type=float, default=1.0, help="lockstep pacing factor")
    ap.add_argument("--disturbance", default="off", choices=DISTURBANCE_KINDS)
    ap.add_argument("--dist-amp", type=float, default=1.0, help="disturbance amplitude A")
    ap.add_argument("--param", action="append", default=[], metavar="ID=VALUE",
                    help="a vehicle parameter (common.parameters; repeat): the plant reads "
                         "MOT_OMEGA_MAX (rotor limit) and CTRL_RATE_HZ (state rate)")
    ap.add_argument("--motor-tau", type=float, default=None,
                    help="motor lag, s (0 = none; default: the airframe's AF_MOT_TAU)")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="mass multiplier")
    ap.add_argument("--phys-rate-hz", type=float, default=1000.0)
    ap.add_argument("--state-rate-hz", type=float, default=None,
                    help="default: CTRL_RATE_HZ of the parameters")
    ap.add_argument("--home", default=DEFAULT_HOME.as_arg(), help="lat,lon,alt (deg, deg, m)")
    ap.add_argument("--start-paused", action="store_true",
                    help="lockstep: hold sim time at 0 until MAV_CMD_DO_PAUSE_CONTINUE")
    ap.add_argument("--hold-at-s", type=float, default=None, metavar="T",
                    help="lockstep: pause once sim time reaches T s, as "
                         "MAV_CMD_DO_PAUSE_CONTINUE would there (continue with it): a "
                         "launcher holds the flight at a known instant, not at whenever "
                         "its pause arrived")
    ap.add_argument("--ground-unpaced-s", type=float, default=0.0, metavar="T",
                    help="lockstep at --speed: run unpaced while the rotors are stopped (the "
                         "FC disarmed on the ground) until sim time T s, then paced: the "
                         "FC's estimator aligns in a fraction of T in wall time (0: paced "
                         "from the start)")
    ap.add_argument("--float32-state", action="store_true",
                    help="send only the standard float32 HIL messages, not STATE64")
    ap.add_argument("--max-sim-s", type=float, default=math.inf, help="stop after this sim time")
    ap.add_argument("--inject-nan-at-s", type=float, default=None, metavar="T",
                    help="tests only: the first state at or after sim time T (s) is made "
                         "non-finite, which the plant takes as a crash")
    ap.add_argument("--sensors", default="ideal", metavar="PROFILE",
                    help="sensor profile: ideal (the truth), px4-gazebo, consumer, or a JSON/"
                         "TOML file over one (sim_plant.sensor_profile)")
    ap.add_argument("--sensor-seed", type=int, default=0, help="seed of the sensor noise "
                    "and the turbulence (the offline rollouts' candidate 0 with this seed)")
    ap.add_argument("--wind", default="0,0,0", metavar="E,N,U", help="mean wind, m/s ENU")
    ap.add_argument("--turbulence", default="off",
                    help="Dryden turbulence: off, light, moderate, severe or sigma_w (m/s)")
    ap.add_argument("--fault", action="append", default=[], metavar="KIND@T[:D]",
                    help="inject a sensor fault (sim_plant.faults): " + ", ".join(FAULT_KINDS))
    add_loop_arguments(ap, "SCHED_FIFO priority 1..99 for the loop (0 = normal scheduling)",
                       "lockstep: poll for the FC's answer this long before sleeping, for a "
                       "plant with a CPU of its own")
    a = ap.parse_args(argv)
    check_loop_arguments(ap, a)
    return _checked(ap, a)


def _checked(ap: argparse.ArgumentParser, a: argparse.Namespace) -> argparse.Namespace:
    """The parsed options checked and turned into what the plant takes (exits on a bad one)."""
    for option, t in (("--inject-nan-at-s", a.inject_nan_at_s), ("--hold-at-s", a.hold_at_s),
                      ("--ground-unpaced-s", a.ground_unpaced_s)):
        if t is not None and not (math.isfinite(t) and t >= 0):
            ap.error(f"{option} {t!r}: a sim time >= 0 s is needed")
    try:
        a.params = parse_params(a.param)
        a.faults = tuple(parse_fault(f) for f in a.fault)
        wind = tuple(float(v) for v in a.wind.split(","))
        turb: str | float = a.turbulence
        if turb not in ("off", "light", "moderate", "severe"):
            turb = float(turb)
        a.wind_profile = WindProfile(wind, turb)  # type: ignore[arg-type]
    except ValueError as exc:
        ap.error(str(exc))
    return a


def parse_params(items: list[str]) -> dict[str, float]:
    """``ID=VALUE`` items as a parameter set, each id declared and each value in range."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        spec = SPEC_BY_NAME.get(name)
        if not sep or spec is None:
            raise ValueError(f"--param {item!r}: expected ID=VALUE with an id declared in "
                             "common/parameters.py")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"--param {item!r}: {text!r} is not a number") from None
        problem = spec.check(value)
        if problem is not None:
            raise ValueError(f"--param {problem}")
        out[name] = value
    return out


def run(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    if a.listen is not None and a.realtime:
        print("quad-plant: error: --listen (PX4's simulator interface) steps in lockstep; "
              "--realtime is UDP only", file=sys.stderr, flush=True)
        return 2
    try:
        params = airframe_from_params(a.params)
    except ValueError as exc:
        print(f"quad-plant: error: {exc}", file=sys.stderr, flush=True)
        return 2
    if a.motor_tau is not None:
        params = dataclasses.replace(params, tau_motor_s=a.motor_tau)
    params = params.scaled(mass=a.mass_scale)
    rate = SPEC_BY_NAME["CTRL_RATE_HZ"]
    state_rate_hz = a.state_rate_hz or a.params.get(rate.name, float(rate.default))
    dist = Disturbance(a.disturbance, (a.dist_amp,) * 6)
    try:
        home = Home.parse(a.home)
        sensors = load_profile(a.sensors, state_rate_hz)
        plant = Plant(params, dist, a.phys_rate_hz, state_rate_hz, home,
                      exact=not a.float32_state, sensors=sensors, wind=a.wind_profile,
                      seed=a.sensor_seed, faults=a.faults)
    except ValueError as exc:
        print(f"quad-plant: error: {exc}", file=sys.stderr, flush=True)
        return 2
    plant.warm_up()
    if a.inject_nan_at_s is not None:
        plant.inject_nan_at_us = int(math.ceil(a.inject_nan_at_s * 1e6))
    if a.hold_at_s is not None:
        plant.hold_at_us = int(math.ceil(a.hold_at_s * 1e6))
    print(f"plant: {prepare_realtime(a.rt_priority)}", file=sys.stderr, flush=True)
    plant.paused = a.start_paused
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if a.listen is not None:
        plant.sensor_last = True
        return _serve_tcp(plant, a, stop)
    spin_s = a.spin_us * 1e-6
    burst = LockstepBurst(spin_s, RESEND_S) if a.lockstep_loop == "compiled" else None
    with link.UdpLink(bind=(a.host, a.port), sysid=1, compid=PLANT_COMPID) as sock:
        sock.decode_datagrams_with(ActuatorDecoder())  # the rotor commands in one compiled call
        print(f"READY port={sock.port}", flush=True)
        fc_addr: tuple[str, int] | None = None
        # Wait for the FC to say hello (any packet).
        while fc_addr is None and not stop["flag"]:
            for _msg, addr in sock.recv(0.2):
                fc_addr = _udp(addr)
        if stop["flag"] or fc_addr is None:
            return 0
        print(f"plant: FC at {fc_addr[0]}:{fc_addr[1]}", file=sys.stderr, flush=True)
        if a.realtime:
            return _realtime(plant, sock, fc_addr, stop, a.max_sim_s)
        return _lockstep(plant, sock, fc_addr, stop, a.max_sim_s, _pacer(a), spin_s, burst)


def _serve_tcp(plant: Plant, a: argparse.Namespace, stop: dict[str, bool]) -> int:
    """PX4's simulator side: listen, wait for an autopilot to connect and say anything (PX4
    sends HEARTBEAT), then lockstep as on UDP; a dropped autopilot's successor is taken."""
    with link.TcpLink(link.parse_tcp_url(a.listen), listen=True, sysid=1,
                      compid=PLANT_COMPID) as sock:
        print(f"READY port={sock.port} listen=tcp:{sock.addr[0]}:{sock.port}", flush=True)
        said = False
        while not stop["flag"]:
            if sock.recv(0.2):
                break
            if sock.connected and not said:
                print("plant: autopilot connected; waiting for its first message",
                      file=sys.stderr, flush=True)
                said = True
        if stop["flag"]:
            return 0
        print(f"plant: autopilot connected on tcp:{sock.addr[0]}:{sock.port}", file=sys.stderr,
              flush=True)
        return _lockstep(plant, sock, sock.addr, stop, a.max_sim_s, _pacer(a), 0.0)


def _pacer(a: argparse.Namespace) -> LockstepPacer:
    return LockstepPacer(None if a.unpaced else a.speed,
                         int(math.ceil(a.ground_unpaced_s * 1e6)))


def _udp(addr: object) -> tuple[str, int]:
    """A UDP peer address (UdpLink reports them as (host, port))."""
    assert isinstance(addr, tuple)
    return (str(addr[0]), int(addr[1]))


def _send_state(plant: Plant, sock: link.UdpLink | link.TcpLink, addr: tuple[str, int],
                framed: bytes | None = None) -> None:
    """The state's datagram: ``framed`` with the step (Plant.advance_framed), else packed now."""
    sock.send_packets_to(framed if framed is not None else plant.packets(sock), addr)


def _control_message(plant: Plant, sock: link.UdpLink | link.TcpLink, msg: object,
                     addr: tuple[str, int]) -> bool:
    """Handle MAV_CMD_DO_PAUSE_CONTINUE (param1 0 pause, 1 continue) and
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 1: back to the start state, the FC's reboot)
    from a peer; True if it was one. Pausing freezes sim time in lockstep, so a launcher can
    set a flight up and start it at a known instant: the flight is then reproducible to the
    bit."""
    command = getattr(msg, "command", None)
    if getattr(msg, "get_type", lambda: "")() != "COMMAND_LONG" or command not in (
            link.MAV_CMD_DO_PAUSE_CONTINUE, link.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN):
        return False
    p1 = msg.param1  # type: ignore[attr-defined]
    if command == link.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        ok = p1 == 1.0
        if ok:
            plant.reset()
    else:
        ok = p1 in (0.0, 1.0)
        if ok:
            plant.paused = p1 == 0.0
    sock.send_to(link.command_ack(int(command),
                                  link.MAV_RESULT_ACCEPTED if ok else link.MAV_RESULT_DENIED,
                                  msg.get_srcSystem(), msg.get_srcComponent()), addr)  # type: ignore[attr-defined]
    return True


class LockstepPacer:
    """Lockstep's pace: sim time at ``speed`` x wall time (None: unpaced), after a start on
    the ground that runs unpaced up to sim time ``ground_until_us`` while the rotors are
    stopped (the FC disarmed): its estimator aligns in a fraction of that in wall time,
    and it is the same flight at any pace. A reset (the FC rebooted) starts on the ground
    again; a pause starts the pace again from where it holds."""

    def __init__(self, speed: float | None, ground_until_us: int = 0) -> None:
        self.speed = speed
        self.ground_until_us = ground_until_us
        self.on_ground = ground_until_us > 0
        self.wall0 = time.monotonic()
        self.sim0_s = 0.0

    def restart(self, sim_s: float, reset: bool = False) -> None:
        """Pace from ``sim_s`` now (a reset: after the ground start again)."""
        self.wall0, self.sim0_s = time.monotonic(), sim_s
        if reset:
            self.on_ground = self.ground_until_us > 0

    def wait(self, plant: Plant) -> None:
        """After a step: sleep until wall time catches up with sim time at the pace."""
        if self.speed is None:
            return
        if self.on_ground:
            if plant.t_us < self.ground_until_us and not plant.omega.any():
                return
            self.on_ground = False
            self.restart(plant.k * plant.dt)
        ahead = (plant.k * plant.dt - self.sim0_s) / self.speed - \
            (time.monotonic() - self.wall0)
        if ahead > 0:
            time.sleep(ahead)


def _lockstep(plant: Plant, sock: link.UdpLink | link.TcpLink, fc_addr: tuple[str, int],
              stop: dict[str, bool], max_sim_s: float, pacer: LockstepPacer,
              spin_s: float = 0.0, burst: LockstepBurst | None = None) -> int:
    loop = _Wait(fc_addr, spin_s, burst, max_sim_s)
    framed: bytes | None = None  # the next state's datagram, framed with the step
    while not stop["flag"] and plant.k * plant.dt <= max_sim_s:
        if plant.hold_at_us is not None and plant.t_us >= plant.hold_at_us:
            plant.hold_at_us = None  # once: this state is answered, then time holds here
            plant.paused = True
        _send_state(plant, sock, loop.fc_addr, framed)
        framed = None  # sent once: a resend is framed again (a sequence number of its own)
        loop.sent = time.monotonic()
        stepped = loop.answer(plant, sock, stop, pacer)
        if stepped is None:
            break
        # The burst stepped and framed (or declined to) itself; else the answer is taken.
        framed = stepped.framed if isinstance(stepped, BurstEnd) else \
            plant.advance_framed(sock)
        pacer.wait(plant)
    print(f"plant: lockstep ticks: {loop.burst_ticks} in the compiled loop ({loop.bursts} "
          f"calls), {loop.python_ticks} in Python", file=sys.stderr, flush=True)
    return 0


class _Wait:
    """The lockstep loop's wait for the FC's answer, and what it remembers across ticks:
    the FC's address (an FC restarted on a new port moves it), when the state was sent and
    when the FC last answered."""

    def __init__(self, fc_addr: tuple[str, int], spin_s: float, burst: LockstepBurst | None,
                 max_sim_s: float) -> None:
        self.fc_addr, self.spin_s, self.burst, self.max_sim_s = fc_addr, spin_s, burst, max_sim_s
        self.sent = self.last_answer = time.monotonic()
        self.bursts = self.burst_ticks = self.python_ticks = 0

    def answer(self, plant: Plant, sock: link.UdpLink | link.TcpLink, stop: dict[str, bool],
               pacer: LockstepPacer) -> BurstEnd | bool | None:
        """Wait for the answer to the state at sim time now (resending it when it is late,
        serving pause and reset): True once taken (the caller steps), a BurstEnd when a
        burst ran on to a step of its own (sim_plant.burst), None if stopped first."""
        t_us, answered = plant.t_us, False
        while not (answered and not plant.paused) and not stop["flag"]:
            # Wait for the answer: poll first if asked (a plant and FC on CPUs of their
            # own), then block in select (bench/RESULTS.md). Paused, the same state is
            # resent now and then so the FC knows the plant is alive.
            got = self._burst(plant, sock, pacer) if not answered else None
            if got is not None and got.why in (STOP_FRAMED, STOP_STEP):
                return got
            if got is not None and got.ticks:
                t_us = plant.t_us  # the burst answered states up to this one's
            msgs = got.foreign if got is not None else sock.recv(
                PAUSED_RESEND_S if plant.paused else RESEND_S, limit=1,
                spin_s=0.0 if plant.paused else self.spin_s)
            for msg, addr in msgs:
                if _control_message(plant, sock, msg, _udp(addr)):
                    if plant.k == 0:  # reset: the state to answer is the start state
                        t_us = plant.t_us
                        pacer.restart(0.0, reset=True)
                    continue
                answered = self._take(plant, sock, msg, _udp(addr), t_us) or answered
            wait = PAUSED_RESEND_S if plant.paused else RESEND_S
            if (not answered or plant.paused) and time.monotonic() - self.sent > wait:
                _send_state(plant, sock, self.fc_addr)
                self.sent = time.monotonic()
            if plant.paused:
                pacer.restart(plant.k * plant.dt)
        return True if answered else None

    def _burst(self, plant: Plant, sock: link.UdpLink | link.TcpLink,
               pacer: LockstepPacer) -> BurstEnd | None:
        """Plain ticks in one compiled call, where they are plain (sim_plant.burst)."""
        if self.burst is None or not isinstance(sock, link.UdpLink) or \
                not LockstepBurst.plain(plant, sock, pacer.speed is not None):
            return None
        got = self.burst.run(plant, sock, self.fc_addr, self.sent, self.max_sim_s)
        if got is not None and got.ticks:
            self.sent, self.last_answer = got.sent_s, time.monotonic()
            self.bursts += 1
            self.burst_ticks += got.ticks
        return got

    def _take(self, plant: Plant, sock: link.UdpLink | link.TcpLink, msg: Any,
              addr: tuple[str, int], t_us: int) -> bool:
        """One message while waiting: True if it is the answer to the state at ``t_us``."""
        if msg.get_type() == "HEARTBEAT" and addr != self.fc_addr and \
                time.monotonic() - self.last_answer > FC_SILENT_S:
            # The FC went silent and one (re)started on a new port says hello: state goes
            # there now. While the FC answers, a hello is ignored.
            self.fc_addr = addr
            _send_state(plant, sock, self.fc_addr)
            self.sent = time.monotonic()
        elif msg.get_type() == "HIL_ACTUATOR_CONTROLS" and msg.time_usec == t_us:
            # Only an answer to the state just sent moves the FC's address (an FC restarted
            # on a new port); any other actuator message is ignored, so a stray or hostile
            # sender cannot take the link over.
            self.fc_addr = addr
            plant.command(msg)
            self.last_answer = time.monotonic()
            self.python_ticks += 1
            return True
        return False


def _realtime(plant: Plant, sock: link.UdpLink, fc_addr: tuple[str, int], stop: dict[str, bool],
              max_sim_s: float) -> int:
    from common.clock import FixedRateClock

    clock = FixedRateClock(plant.dt * plant.steps)
    clock.start()
    last_answer = time.monotonic()
    while not stop["flag"] and plant.k * plant.dt <= max_sim_s:
        _send_state(plant, sock, fc_addr)
        clock.wait()
        for msg, addr in sock.recv(0.0):
            udp = _udp(addr)
            if _control_message(plant, sock, msg, udp):
                continue
            if msg.get_type() == "HEARTBEAT" and time.monotonic() - last_answer > FC_SILENT_S:
                fc_addr = udp  # the FC went silent; one (re)started on a new port says hello
            elif msg.get_type() == "HIL_ACTUATOR_CONTROLS" and udp == fc_addr:
                plant.command(msg)
                last_answer = time.monotonic()
        plant.advance()
    print(f"plant: realtime overruns {clock.overruns}", file=sys.stderr, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(argv)


if __name__ == "__main__":
    sys.exit(main())
