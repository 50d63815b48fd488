"""`quad-fc` / `python -m fc`: the flight-controller process.

A thin shell: receive plant state, call the pure flight logic and controller (fc.flight),
send rotor commands, answer ground stations (fc.mavlink_services), stream telemetry, log.

- Plant link: UDP to ``--plant`` (default 127.0.0.1:4560); lockstep (one control tick per
  state message) or ``--realtime`` (own fixed-rate loop on absolute deadlines, overruns
  counted).
- Ground stations, as PX4 SITL: sends to 127.0.0.1:14550 (GCS) and 127.0.0.1:14540 (API)
  from its own sockets and answers there, and serves clients on ``--listen`` (0 = any port).
- State kept in ``--state-dir``: params.json and mission.json (atomic writes) and
  logs/fc-<time>.tlog, every control tick, flushed at least every 0.5 s.

Prints one ``READY ...`` line with the ports, then runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import math
import select
import signal
import sys
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from common import link as ml
from common.clock import FixedRateClock
from common.frames import Home, enu_to_geodetic, euler_enu_to_euler_ned, yaw_ned_to_enu
from common.hil import STATE64_NAME, actuator_message, exact_state, state_from_messages
from fc import flightlog, telemetry
from fc.control import O_OMEGA
from fc.flight import MAIN_AUTO, MAIN_OFFBOARD, SUB_LOITER, Events, Flight
from fc.mavlink_services import FcMavlinkServices, MissionStore
from fc.params import ParamRegistry

COMPID = 1
LOG_FLUSH_S = 0.5
GCS_POLL_S = 0.005
FORCE_DISARM_MAGIC = 21196.0
SENSORS = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | ml.MAV_SYS_STATUS_SENSOR_GPS)
CAPABILITIES = (ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
# Default stream intervals (s, wall time: ground stations live in wall time).
DEFAULT_STREAMS = {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
                   "ATTITUDE": 0.1, "ATTITUDE_QUATERNION": 0.1, "LOCAL_POSITION_NED": 0.1,
                   "GLOBAL_POSITION_INT": 0.2, "GPS_RAW_INT": 1.0, "HOME_POSITION": 2.0,
                   "MISSION_CURRENT": 1.0}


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
        self.gcs = MultiLink(gcs_links)
        self.services = FcMavlinkServices(self.gcs, self.registry, self.store, a.sysid, COMPID,
                                          self._handlers())
        self.observers: list[Observer] = telemetry.observers(a, self)
        self.gcs.observers = self.observers
        self.log_path = state / "logs" / f"fc-{time.strftime('%Y%m%d-%H%M%S')}-{a.sysid}.tlog"
        self.tlog = ml.TlogWriter(self.log_path, flush_interval_s=LOG_FLUSH_S)
        self.intervals = dict(DEFAULT_STREAMS)
        self.next_due = {k: 0.0 for k in self.intervals}
        self.lpos: Any = None
        self.last_state_wall = -math.inf
        self.plant_lost_reported = False
        self.ticks = 0
        self.bad_states = 0
        self.stop = False
        self.state_t_us = 0
        self.state_bufs: tuple[Any, ...] = ()
        self.state64: Any = None

    # --- commands ------------------------------------------------------------------------
    def _handlers(self) -> dict[int, Any]:
        def result(reason: str | None) -> int:
            if reason is None:
                return int(ml.MAV_RESULT_ACCEPTED)
            self.text(4, reason)
            return int(ml.MAV_RESULT_DENIED)

        def arm(cmd: int, p: tuple[float, ...], s: Any) -> int:
            if p[0] >= 0.5:
                return result(self.flight.arm(self.plant_alive()))
            return result(self.flight.disarm(force=p[1] == FORCE_DISARM_MAGIC))

        def takeoff(cmd: int, p: tuple[float, ...], s: Any) -> int:
            return result(self.flight.takeoff(p[6] if math.isfinite(p[6]) and p[6] > 0 else None))

        def set_mode(cmd: int, p: tuple[float, ...], s: Any) -> int:
            main, sub = int(p[1]), int(p[2])
            if main == MAIN_OFFBOARD:
                return result(self.flight.offboard(time.monotonic()))
            if main == MAIN_AUTO:
                actions = {SUB_LOITER: self.flight.hold, 2: self.flight.takeoff,
                           4: self.mission_start, 5: self.flight.rtl, 6: self.flight.land}
                if sub in actions:
                    return result(actions[sub]())
            self.text(4, f"Mode main {main} sub {sub} not supported")
            return int(ml.MAV_RESULT_UNSUPPORTED)

        def request_message(cmd: int, p: tuple[float, ...], s: Any) -> int:
            name = self.stream_name(int(p[0]))
            if name == "AUTOPILOT_VERSION":
                self.gcs.send(ml.autopilot_version(CAPABILITIES))
                return int(ml.MAV_RESULT_ACCEPTED)
            if name is None:
                return int(ml.MAV_RESULT_UNSUPPORTED)
            self.send_stream(name)
            return int(ml.MAV_RESULT_ACCEPTED)

        def set_interval(cmd: int, p: tuple[float, ...], s: Any) -> int:
            name = self.stream_name(int(p[0]))
            if name is None or name == "AUTOPILOT_VERSION" or not math.isfinite(p[1]):
                return int(ml.MAV_RESULT_UNSUPPORTED if name is None else ml.MAV_RESULT_DENIED)
            self.intervals[name] = math.inf if p[1] < 0 else (
                DEFAULT_STREAMS[name] if p[1] == 0 else p[1] * 1e-6)
            self.next_due[name] = 0.0
            return int(ml.MAV_RESULT_ACCEPTED)

        def home(cmd: int, p: tuple[float, ...], s: Any) -> int:
            self.send_stream("HOME_POSITION")
            return int(ml.MAV_RESULT_ACCEPTED)

        def capabilities(cmd: int, p: tuple[float, ...], s: Any) -> int:
            self.gcs.send(ml.autopilot_version(CAPABILITIES))
            return int(ml.MAV_RESULT_ACCEPTED)

        return {
            ml.MAV_CMD_COMPONENT_ARM_DISARM: arm,
            ml.MAV_CMD_NAV_TAKEOFF: takeoff,
            ml.MAV_CMD_NAV_LAND: lambda c, p, s: result(self.flight.land()),
            ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, p, s: result(self.flight.rtl()),
            ml.MAV_CMD_DO_SET_MODE: set_mode,
            ml.MAV_CMD_MISSION_START: lambda c, p, s: result(self.mission_start()),
            ml.MAV_CMD_REQUEST_MESSAGE: request_message,
            ml.MAV_CMD_SET_MESSAGE_INTERVAL: set_interval,
            ml.MAV_CMD_GET_HOME_POSITION: home,
            ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: capabilities,
        }

    def mission_start(self) -> str | None:
        return self.flight.start_mission(self.store.get())

    def text(self, severity: int, text: str) -> None:
        print(f"fc: {text}", file=sys.stderr, flush=True)
        msg = ml.statustext(severity, text)
        self.gcs.send(msg)
        for ob in self.observers:
            ob.on_text(severity, text)
        self.tlog.write(msg, int(self.flight.t_s * 1e6))

    # --- streams -------------------------------------------------------------------------
    @staticmethod
    def stream_name(msg_id: int) -> str | None:
        for name in (*DEFAULT_STREAMS, "AUTOPILOT_VERSION"):
            if ml.message_id(name) == msg_id:
                return name
        return None

    def plant_alive(self) -> bool:
        return time.monotonic() - self.last_state_wall < self.registry.get("COM_PLNT_LOSS_T")

    def base_mode(self) -> int:
        mode = int(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.flight.armed:
            mode |= int(ml.MAV_MODE_FLAG_SAFETY_ARMED)
        return mode

    def send_stream(self, name: str) -> None:
        f, x = self.flight, self.flight.x
        t_ms = int(f.t_s * 1000)
        if name == "HEARTBEAT":
            status = ml.MAV_STATE_ACTIVE if f.armed else ml.MAV_STATE_STANDBY
            msg = ml.heartbeat(self.base_mode(), ml.px4_custom_mode(*f.mode), status)
        elif name == "SYS_STATUS":
            ok = self.plant_alive()
            armable = ok and f.gains_problem() is None
            pre = ml.MAV_SYS_STATUS_PREARM_CHECK
            health = (SENSORS if ok else 0) | (pre if armable else 0)
            msg = ml.sys_status(SENSORS | pre, SENSORS | pre, health)
        elif name == "EXTENDED_SYS_STATE":
            landed = ml.MAV_LANDED_STATE_ON_GROUND if f.on_ground else ml.MAV_LANDED_STATE_IN_AIR
            msg = ml.extended_sys_state(landed)
        elif name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
            roll, pitch, yaw = euler_enu_to_euler_ned(float(x[0]), float(x[1]), float(x[2]))
            if name == "ATTITUDE":
                msg = ml.attitude(t_ms, roll, pitch, yaw, float(x[6]), -float(x[7]),
                                  -float(x[8]))
            else:
                from common.frames import euler_enu_to_quat_ned

                q = euler_enu_to_quat_ned(float(x[0]), float(x[1]), float(x[2]))
                msg = ml.attitude_quaternion(t_ms, q.tolist(),
                                             (float(x[6]), -float(x[7]), -float(x[8])))
        elif name == "LOCAL_POSITION_NED":
            msg = ml.local_position_ned(t_ms, (x[4], x[3], -x[5]), (x[10], x[9], -x[11]))
        elif name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
            lat, lon, alt = enu_to_geodetic(float(x[3]), float(x[4]), float(x[5]), self.home)
            if name == "GLOBAL_POSITION_INT":
                msg = ml.global_position_int(t_ms, lat, lon, alt, float(x[5]),
                                             (float(x[10]), float(x[9]), -float(x[11])),
                                             math.degrees(math.pi / 2 - float(x[2])))
            else:
                msg = ml.gps_raw_int(int(f.t_s * 1e6), lat, lon, alt)
        elif name == "HOME_POSITION":
            msg = ml.home_position(self.home.lat_deg, self.home.lon_deg, self.home.alt_m)
        elif name == "MISSION_CURRENT":
            self.services.mission.send_current()
            return
        else:
            return
        self.gcs.send(msg)

    def streams(self, now: float) -> None:
        for name, interval in self.intervals.items():
            if now >= self.next_due[name] and math.isfinite(interval):
                self.next_due[name] = now + interval
                self.send_stream(name)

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
            self.plant.send(self.last_actuator)
            self.lpos = self.state64 = None
            self.last_state_wall = time.monotonic()  # the plant is alive, only paused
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
        self.last_state_wall = time.monotonic()
        self.plant_lost_reported = False
        self.state_bufs = (exact, lpos, msg)
        return True

    def control_tick(self) -> None:
        f = self.flight
        ev = f.tick(time.monotonic())
        self.last_actuator = actuator_message(self.state_t_us, f.out[O_OMEGA:O_OMEGA + 4],
                                              f.omega_max, f.armed, not self.a.realtime)
        self.plant.send(self.last_actuator)
        self.ticks += 1
        self.log_tick()
        self.report(ev)
        for ob in self.observers:
            ob.on_tick(self)

    def log_tick(self) -> None:
        f = self.flight
        t_us = int(f.t_s * 1e6)
        for m in self.state_bufs:
            if m is not None:
                self.tlog.write_packet(m.get_msgbuf(), t_us)
        msg = ml.debug_float_array(t_us, flightlog.RECORD_NAME, 0,
                                   flightlog.record(f.armed, f.mode, f.x, f.ref, f.out))
        self.tlog.write_packet(self.plant.pack(msg), t_us)

    def report(self, ev: Events) -> None:
        for sev, text in ev.texts:
            self.text(sev, text)
        for seq in ev.reached:
            self.services.mission.send_item_reached(seq)
        if ev.current is not None:
            self.services.mission.current_seq = ev.current
            self.services.mission.send_current()

    # --- GCS -----------------------------------------------------------------------------
    def on_gcs(self, msg: Any, addr: Any, now: float) -> None:
        try:
            if self.services.handle(msg, addr, now):
                return
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.on_setpoint(msg, now)
        except Exception as exc:  # the FC never dies of what arrives from the network
            self.services.errors += 1
            print(f"fc: error handling {msg.get_type()}: {exc!r}", file=sys.stderr, flush=True)

    def on_setpoint(self, msg: Any, now: float) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        mask = int(msg.type_mask)
        if mask & 0b111:  # position ignored: only position targets are flown
            self.text(4, "Offboard: only position setpoints are supported")
            return
        vals = (msg.x, msg.y, msg.z)
        if not all(math.isfinite(v) for v in vals):
            return
        yaw_ignored = bool(mask & ml.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        yaw = self.flight.yaw if yaw_ignored or not math.isfinite(msg.yaw) else \
            yaw_ned_to_enu(msg.yaw)
        self.flight.set_offboard_target(np.array([msg.y, msg.x, -msg.z]), yaw, now)

    def poll_gcs(self, now: float) -> None:
        for msg, addr in self.gcs.recv(0.0):
            self.on_gcs(msg, addr, now)
        self.services.tick(now)
        self.streams(now)
        if self.flight.armed and not self.plant_alive() and not self.plant_lost_reported:
            self.plant_lost_reported = True
            self.flight.disarm(force=True)
            self.text(2, f"Plant link lost: no state for {self.registry.get('COM_PLNT_LOSS_T'):g}"
                         " s; motors stopped")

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
        rt_times = np.empty(REALTIME_RECORD_TICKS if clock is not None else 0)
        n_rt = 0
        while not self.stop:
            now = time.monotonic()
            if self.last_state_wall == -math.inf and now >= hello_due:
                self.plant.send(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT))  # tell the plant we exist
                hello_due = now + 0.2
            if clock is None:
                # Lockstep: sleep in select until the plant or a ground station speaks.
                ready, _, _ = select.select(self.fds, [], [], max(0.0, next_poll - now))
                if self.plant_fd in ready:
                    for msg, _ in self.plant.recv(0.0):
                        if self.on_plant(msg):
                            self.control_tick()
                if len(ready) > (self.plant_fd in ready):
                    next_poll = 0.0  # a ground station spoke: serve it now
            else:
                tick_s = clock.wait()
                if n_rt < rt_times.size:
                    rt_times[n_rt] = tick_s
                    n_rt += 1
                for msg, _ in self.plant.recv(0.0):
                    have_new = self.on_plant(msg) or have_new
                if have_new:
                    self.control_tick()
                    have_new = False
            now = time.monotonic()
            if now >= next_poll:
                next_poll = now + GCS_POLL_S
                self.poll_gcs(now)
        wall = time.monotonic() - self.started_wall
        print(f"fc: {self.ticks} control ticks in {wall:.2f} s wall ({self.ticks / wall:.0f}/s), "
              f"sim time {self.flight.t_s:.2f} s, bad state samples {self.bad_states}",
              file=sys.stderr, flush=True)
        if clock is not None:
            print(realtime_summary(rt_times[:n_rt], clock.period_s, clock.overruns),
                  file=sys.stderr, flush=True)
        for ob in self.observers:
            ob.close()
        self.tlog.close()
        self.plant.close()
        self.gcs.close()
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
    ap.add_argument("--home", default="47.397742,8.545594,488.0", help="lat,lon,alt")
    ap.add_argument("--realtime", action="store_true", help="own fixed-rate loop")
    telemetry.add_arguments(ap)
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    proc = FcProcess(a)
    proc.flight.warm_up()

    def on_signal(signum: int, frame: object) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    listen = proc.listen.port if proc.listen is not None else "none"
    print(f"READY sysid={a.sysid} listen={listen} gcs={a.gcs_target} api={a.api_target} "
          f"log={proc.log_path}", flush=True)
    return proc.run()


if __name__ == "__main__":
    sys.exit(main())
