"""``quad-gcs``: a command-line ground station for one vehicle over MAVLink (DESIGN 9).

Every subcommand checks its input (files, numbers) before it opens a link, so bad input
sends nothing; then it waits for the vehicle's HEARTBEAT and does one job, each wait
bounded by a deadline. Exit codes: 0 done, 1 refused by the vehicle, 2 bad input, usage
or file, 3 no answer in time. :func:`run` is the testable core; ``link_factory`` is the
transport seam (tests pass one returning a MemoryLink).
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import missions
from common import mavlink as ml
from common.errors import CommandRefused, LinkError, LinkTimeout, MissionRefused, ParamRefused
from common.mavlink import Addr, Link, MavMessage, UdpLink
from common.mavlink.modes import USER_MODES, px4_decode_custom_mode
from common.mavlink.modes import mode_name as display_name
from groundstation.gcs.client import MavClient
from missions import GainFileError, MissionError

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3
LinkFactory = Callable[[str, int, int], Link]
"""(connect spec, GCS sysid, GCS compid) -> an open Link."""

SETPOINT_PERIOD_S = 0.05  # offboard setpoints at 20 Hz (PX4 wants > 2 Hz before and after)
PRESTREAM_S = 0.5  # setpoints sent before asking for OFFBOARD, as PX4 requires


class UsageError(Exception):
    """Input the user can fix (exit 2)."""


class Refused(Exception):
    """The vehicle did not do what was asked, found by reading back (exit 1)."""


def _names(prefix: str, names: str, keep: str = "") -> dict[int, str]:
    """Enum value -> name (``keep`` + suffix) for names the dialect has, via common.mavlink."""
    return {int(getattr(ml, prefix + n)): keep + n for n in names.split()
            if getattr(ml, prefix + n, None) is not None}


RESULTS = _names("MAV_RESULT_", "ACCEPTED TEMPORARILY_REJECTED DENIED UNSUPPORTED FAILED "
                 "IN_PROGRESS CANCELLED COMMAND_LONG_ONLY COMMAND_INT_ONLY", "MAV_RESULT_")
MISSION_RESULTS = _names("MAV_MISSION_", "ERROR UNSUPPORTED_FRAME UNSUPPORTED NO_SPACE INVALID "
                         "INVALID_PARAM1 INVALID_PARAM2 INVALID_PARAM3 INVALID_PARAM4 "
                         "INVALID_PARAM5_X INVALID_PARAM6_Y INVALID_PARAM7 INVALID_SEQUENCE "
                         "DENIED OPERATION_CANCELLED", "MAV_MISSION_")
STATES = _names("MAV_STATE_", "UNINIT BOOT CALIBRATING STANDBY ACTIVE CRITICAL EMERGENCY "
                "POWEROFF FLIGHT_TERMINATION")
LANDED = _names("MAV_LANDED_STATE_", "UNDEFINED ON_GROUND IN_AIR TAKEOFF LANDING")
COMMANDS = _names("MAV_CMD_", "COMPONENT_ARM_DISARM DO_SET_MODE NAV_TAKEOFF NAV_LAND "
                  "NAV_RETURN_TO_LAUNCH MISSION_START REQUEST_MESSAGE")
# SYS_STATUS bits `status` shows. GEOFENCE and PREARM_CHECK lack the SENSOR_ prefix that
# common.mavlink re-exports, so their common.xml values are the fallback.
SENSORS = tuple((label, getattr(ml, name, bit)) for label, name, bit in (
    ("gyro", "MAV_SYS_STATUS_SENSOR_3D_GYRO", 1), ("accel", "MAV_SYS_STATUS_SENSOR_3D_ACCEL", 2),
    ("gps", "MAV_SYS_STATUS_SENSOR_GPS", 32), ("geofence", "MAV_SYS_STATUS_GEOFENCE", 1 << 20),
    ("log", "MAV_SYS_STATUS_LOGGING", 1 << 24),
    ("prearm", "MAV_SYS_STATUS_PREARM_CHECK", 1 << 28)))


def mode_name(custom_mode: int) -> str:
    """A PX4 custom_mode word as the name `mode` takes ('hold', ...) or 'main M sub S'."""
    # The user names are PX4's display names in lower case (USER_MODES adds aliases only).
    return display_name(px4_decode_custom_mode(custom_mode)).lower()


def fmt32(x: float) -> str:
    """The shortest text that reads back to the same float32 (how a REAL32 param was meant)."""
    if not math.isfinite(x):
        return repr(x)
    for digits in range(1, 10):
        s = f"{x:.{digits}g}"
        if struct.pack("<f", float(s)) == struct.pack("<f", x):
            return s
    return repr(x)


# --- transport ------------------------------------------------------------------------------

def open_link(connect: str, sysid: int, compid: int) -> Link:
    """UdpLink from ``udpin:HOST:PORT`` (bind, wait for the vehicle) or ``udpout:HOST:PORT``."""
    kind, _, rest = connect.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udpout") or not host or not port.isdigit():
        raise UsageError(f"--connect {connect!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    addr = ("127.0.0.1" if host == "localhost" else host, int(port))
    try:
        if kind == "udpin":
            return UdpLink(bind=addr, sysid=sysid, compid=compid)
        return UdpLink(bind=("127.0.0.1", 0), remote=addr, sysid=sysid, compid=compid)
    except OSError as exc:  # e.g. the port is taken
        raise UsageError(f"--connect {connect}: {exc.strerror or exc}") from None


class _Heard:
    """A Link wrapper that remembers which systems sent HEARTBEATs (for the timeout message)."""

    def __init__(self, link: Link) -> None:
        self.inner, self.send, self.close = link, link.send, link.close
        self.src_system, self.src_component = link.src_system, link.src_component
        self.systems: set[int] = set()

    def recv(self, timeout_s: float) -> list[tuple[MavMessage, Addr]]:
        got = self.inner.recv(timeout_s)
        self.systems.update(m.get_srcSystem() for m, _ in got if m.get_type() == "HEARTBEAT")
        return got


class Session:
    """What a subcommand needs: parsed args and a client opened on first use."""

    def __init__(self, args: argparse.Namespace, factory: LinkFactory) -> None:
        self.args, self.factory = args, factory
        self.link: _Heard | None = None
        self._client: MavClient | None = None
        self.timeout = float(args.timeout)

    def tries(self, per_s: float = 1.0) -> dict[str, Any]:
        """Per-attempt timeout and retries so that all attempts fit in --timeout."""
        per = min(per_s, self.timeout)
        return {"timeout_s": per, "retries": max(0, int(self.timeout / per + 1e-9) - 1)}

    def client(self) -> MavClient:
        """Open the link and wait for the vehicle's HEARTBEAT."""
        if self._client is None:
            a = self.args
            raw = self.factory(a.connect, a.gcs_sysid, a.gcs_compid)
            if getattr(a, "signing_key", None):
                from common.signing import key_from_file

                raw.enable_signing(key_from_file(a.signing_key))  # type: ignore[attr-defined]
            self.link = _Heard(raw)
            self._client = MavClient(self.link, a.sysid, 1)
            try:
                self._client.wait_heartbeat(self.timeout)
            except LinkTimeout:
                others = sorted(self.link.systems - {a.sysid})
                hint = (f"; heard system(s) {', '.join(map(str, others))} (--sysid?)" if others
                        else "; is the vehicle running and is the address right?")
                raise LinkTimeout(f"no HEARTBEAT from system {a.sysid} on {a.connect} within "
                                  f"{self.timeout:g} s{hint}") from None
        return self._client

    def why(self) -> str:
        """The vehicle's last STATUSTEXT of this session, as ' (vehicle: ...)' or ''."""
        texts = self._client.statustexts if self._client else ()
        return f" (vehicle: {texts[-1]})" if texts else ""

    def close(self) -> None:
        if self.link is not None:
            self.link.close()


def _armed(hb: MavMessage | None) -> bool:
    return bool(hb is not None and hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)


def _read(c: MavClient, types: set[str], until_s: float) -> MavMessage | None:
    """The next message of one of ``types`` before monotonic ``until_s``, else None."""
    left = until_s - time.monotonic()
    if left <= 0:
        return None
    try:
        return c.wait_for(lambda m: m.get_type() in types, left, "/".join(sorted(types)))
    except LinkTimeout:
        return None


# --- subcommands ----------------------------------------------------------------------------

def _check_suffix(path: str, allowed: Sequence[str]) -> None:
    p = Path(path)
    if p.suffix.lower() not in allowed:
        raise UsageError(f"{path}: unknown file type {p.suffix or '(none)'!r}; "
                         f"use one of {', '.join(allowed)}")
    if not p.parent.is_dir():
        raise UsageError(f"{path}: directory {p.parent} does not exist")


def cmd_mission_upload(s: Session) -> int:
    mission, _home = missions.read_mission_file(s.args.file)  # refused here: nothing is sent
    missions.validate_mission(mission)
    s.client().mission_upload(mission, **s.tries(1.5))
    print(f"mission: uploaded {len(mission)} items from {s.args.file} to system {s.args.sysid}")
    if Path(s.args.file).suffix.lower() in missions.PLAN_SUFFIXES and \
            not missions.read_plan_file(s.args.file).fence.empty:
        print(f"mission: {s.args.file} also holds a geofence, not sent; use "
              "`quad-gcs fence upload`")
    return EXIT_OK


def cmd_fence_upload(s: Session) -> int:
    _check_suffix(s.args.file, missions.PLAN_SUFFIXES)
    fence, _home = missions.read_plan_fence(s.args.file)  # refused here: nothing is sent
    if fence.empty:
        raise UsageError(f"{s.args.file}: geoFence has no polygons or circles; to remove the "
                         "vehicle's fence use `quad-gcs fence clear`")
    s.client().fence_upload(fence, **s.tries(1.5))
    print(f"fence: uploaded {len(fence.polygons)} polygons and {len(fence.circles)} circles "
          f"({len(missions.fence_to_items(fence))} items) from {s.args.file} to system "
          f"{s.args.sysid}")
    return EXIT_OK


def cmd_fence_download(s: Session) -> int:
    _check_suffix(s.args.file, missions.PLAN_SUFFIXES)
    c = s.client()
    fence = c.fence_download(**s.tries(1.5))
    if fence.empty:
        print(f"fence: system {s.args.sysid} holds no fence; {s.args.file} not written")
        return EXIT_OK
    hp = _request_home(c, time.monotonic() + min(1.0, s.timeout))
    home = None if hp is None else (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
    missions.write_plan(s.args.file, (), home, fence)
    print(f"fence: downloaded {len(fence.polygons)} polygons and {len(fence.circles)} circles "
          f"to {s.args.file}" + ("" if home else " (no HOME_POSITION: home not written)"))
    return EXIT_OK


def cmd_fence_clear(s: Session) -> int:
    s.client().fence_clear(**s.tries(1.5))
    print(f"fence: cleared on system {s.args.sysid}")
    return EXIT_OK


def _request_home(c: MavClient, until_s: float) -> MavMessage | None:
    """HOME_POSITION by REQUEST_MESSAGE; None if refused or not sent by ``until_s``."""
    c.link.send(ml.request_message(c.ts, c.tc, ml.MAVLINK_MSG_ID_HOME_POSITION))
    while (m := _read(c, {"HOME_POSITION", "COMMAND_ACK"}, until_s)) is not None:
        if m.get_type() == "HOME_POSITION":
            return m
        if m.command == ml.MAV_CMD_REQUEST_MESSAGE and m.result != ml.MAV_RESULT_ACCEPTED:
            return None
    return None


def cmd_mission_download(s: Session) -> int:
    _check_suffix(s.args.file, missions.PLAN_SUFFIXES + missions.WPL_SUFFIXES)
    c = s.client()
    mission = c.mission_download(**s.tries(1.5))
    if not mission:
        print(f"mission: system {s.args.sysid} holds no mission; {s.args.file} not written")
        return EXIT_OK
    hp = _request_home(c, time.monotonic() + min(1.0, s.timeout))
    home = None if hp is None else (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
    missions.write_mission_file(s.args.file, mission, home)
    print(f"mission: downloaded {len(mission)} items to {s.args.file}"
          + ("" if home else " (no HOME_POSITION: home not written)"))
    return EXIT_OK


def cmd_mission_clear(s: Session) -> int:
    s.client().mission_clear(**s.tries(1.5))
    print(f"mission: cleared on system {s.args.sysid}")
    return EXIT_OK


def cmd_params_load(s: Session) -> int:
    """Set every value of a .parm, read each back; any refusal restores what was changed."""
    wanted = missions.read_parm(s.args.file)  # refused here: nothing is sent
    c = s.client()
    before = c.param_list(s.timeout)
    unknown = [n for n in wanted if n not in before]
    if unknown:
        raise Refused(f"{s.args.file}: system {s.args.sysid} has no parameter(s) "
                      f"{', '.join(unknown)}; nothing set")
    refused: list[str] = []
    changed: list[str] = []
    for name, value in wanted.items():
        try:
            c.param_set(name, value, **s.tries())
            changed.append(name)
        except ParamRefused as exc:
            kept = math.nan if exc.actual is None else exc.actual
            refused.append(f"{name} (asked {fmt32(value)}, kept {fmt32(kept)})")
    if not refused:
        for name, value in wanted.items():
            got = c.param_get(name, **s.tries())
            if struct.pack("<f", got) != struct.pack("<f", value):
                refused.append(f"{name} (asked {fmt32(value)}, read back {fmt32(got)})")
    if refused:
        for name in changed:  # leave the vehicle as it was
            c.param_set(name, float(fmt32(before[name])), **s.tries())
        raise Refused(f"params load {s.args.file}: not taken by system {s.args.sysid}: "
                      f"{'; '.join(refused)}{s.why()}; restored the {len(changed)} changed")
    print(f"params: set {len(wanted)} from {s.args.file}; read back {len(wanted)} equal")
    return EXIT_OK


def cmd_params_save(s: Session) -> int:
    _check_suffix(s.args.file, (".parm",))
    values = s.client().param_list(s.timeout)
    try:
        missions.write_parm(s.args.file, {n: float(fmt32(v)) for n, v in values.items()},
                            header=f"quad-gcs params save: {len(values)} parameters of "
                            f"system {s.args.sysid}")
    except ValueError as exc:
        raise UsageError(f"{s.args.file} not written: {exc}") from None
    print(f"params: saved {len(values)} to {s.args.file}")
    return EXIT_OK


def _param_name(name: str) -> str:
    if not 1 <= len(name) <= 16:
        raise UsageError(f"parameter id {name!r}: must be 1..16 characters")
    return name


def cmd_params_set(s: Session) -> int:
    name = _param_name(s.args.name)
    c = s.client()
    old = c.param_get(name, **s.tries())
    new = c.param_set(name, s.args.value, **s.tries())
    print(f"{name} = {fmt32(new)} (was {fmt32(old)})")
    return EXIT_OK


def cmd_params_get(s: Session) -> int:
    name = _param_name(s.args.name)
    print(f"{name} = {fmt32(s.client().param_get(name, **s.tries()))}")
    return EXIT_OK


def _command(s: Session, what: str, send: Callable[[MavClient], int]) -> int:
    send(s.client())
    print(f"{what}: accepted by system {s.args.sysid}")
    return EXIT_OK


def cmd_takeoff(s: Session) -> int:
    alt = s.args.alt
    if not (math.isfinite(alt) and alt > 0):
        raise UsageError(f"takeoff altitude {alt} m: must be a finite number > 0")
    return _command(s, f"takeoff to {alt:g} m", lambda c: c.takeoff(alt))


def cmd_mode(s: Session) -> int:
    main, sub = USER_MODES[s.args.name]
    return _command(s, f"mode {s.args.name}", lambda c: c.set_mode(main, sub))


def cmd_goto(s: Session) -> int:
    """Offboard step: stream setpoints, switch to OFFBOARD, stream until there or --hold."""
    a = s.args
    target = (a.x, a.y, a.z)
    if not all(map(math.isfinite, (*target, a.hold, a.tolerance, a.yaw or 0.0))) \
            or a.hold <= 0 or a.tolerance < 0:
        raise UsageError("goto: X Y Z, --yaw must be finite, --hold > 0 s, --tolerance >= 0 m")
    mask = ml.TYPE_MASK_POSITION_YAW
    if a.yaw is None:
        mask |= ml.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    yaw = math.radians(a.yaw or 0.0)
    c = s.client()
    pos: list[tuple[float, float, float]] = []

    def send() -> None:
        t_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        c.link.send(ml.set_position_target_local_ned(t_ms, c.ts, c.tc, target, yaw, mask))

    def dist() -> float:
        return math.dist(pos[-1], target) if pos else math.inf

    def stream(until_s: float, stop: Callable[[MavMessage], bool]) -> MavMessage | None:
        next_s = time.monotonic()
        while (now := time.monotonic()) < until_s:
            if now >= next_s:
                send()
                next_s = max(next_s + SETPOINT_PERIOD_S, now)  # absolute deadlines
            m = _read(c, {"LOCAL_POSITION_NED", "COMMAND_ACK"}, min(next_s, until_s))
            if m is not None and m.get_type() == "LOCAL_POSITION_NED":
                pos.append((m.x, m.y, m.z))
            if m is not None and stop(m):
                return m
        return None

    stream(time.monotonic() + PRESTREAM_S, lambda m: False)
    main = ml.PX4_MAIN_OFFBOARD
    deadline = time.monotonic() + s.timeout
    ack = None
    for attempt in range(int(s.timeout) + 1):  # DO_SET_MODE, resent each second
        c.link.send(ml.command_long(c.ts, c.tc, ml.MAV_CMD_DO_SET_MODE,
                                    (ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, 0), attempt))
        ack = stream(min(deadline, time.monotonic() + 1.0),
                     lambda m: m.get_type() == "COMMAND_ACK"
                     and m.command == ml.MAV_CMD_DO_SET_MODE)
        if ack is not None or time.monotonic() >= deadline:
            break
    if ack is None:
        raise LinkTimeout(f"goto: no COMMAND_ACK of DO_SET_MODE (offboard) within {s.timeout:g} s")
    if ack.result != ml.MAV_RESULT_ACCEPTED:
        raise CommandRefused(ml.MAV_CMD_DO_SET_MODE, int(ack.result))
    print(f"goto: offboard accepted; streaming to NED ({a.x:g}, {a.y:g}, {a.z:g}) m")
    t0 = time.monotonic()
    tol = a.tolerance
    stream(t0 + a.hold, lambda m: tol > 0 and dist() <= tol)
    if not pos:
        raise LinkTimeout(f"goto: no LOCAL_POSITION_NED from system {a.sysid}")
    x, y, z = pos[-1]
    print(f"goto: at NED ({x:.2f}, {y:.2f}, {z:.2f}) m, {dist():.2f} m from target "
          f"after {time.monotonic() - t0:.1f} s")
    if tol > 0 and dist() > tol:
        raise LinkTimeout(f"goto: not within {tol:g} m of the target after --hold {a.hold:g} s "
                          f"({dist():.2f} m away)")
    return EXIT_OK


def _status_lines(got: dict[str, MavMessage]) -> list[str]:
    """Human lines for what `status` gathered."""
    out = []
    if (hb := got.get("HEARTBEAT")) is not None:
        out.append(f"heartbeat: mode {mode_name(hb.custom_mode)}, "
                   f"{'armed' if _armed(hb) else 'disarmed'}, "
                   f"{STATES.get(hb.system_status, hb.system_status)}")
    if (ss := got.get("SYS_STATUS")) is not None:
        parts = []
        for name, bit in SENSORS:
            if ss.onboard_control_sensors_present & bit:
                ok = ss.onboard_control_sensors_health & bit
                on = ss.onboard_control_sensors_enabled & bit
                parts.append(f"{name} {'ok' if ok else 'FAIL'}{'' if on else ' (off)'}")
        batt = ("unknown" if ss.voltage_battery == 0xFFFF
                else f"{ss.voltage_battery / 1000:.2f} V")
        out.append(f"sys_status: {', '.join(parts) or 'no sensors'}; load {ss.load / 10:.1f} %, "
                   f"battery {batt}; packets dropped on reception {ss.errors_comm}")
    if (es := got.get("EXTENDED_SYS_STATE")) is not None:
        out.append(f"landed: {LANDED.get(es.landed_state, str(es.landed_state))}")
    if (lp := got.get("LOCAL_POSITION_NED")) is not None:
        out.append(f"local NED: x {lp.x:.2f} y {lp.y:.2f} z {lp.z:.2f} m, "
                   f"v {lp.vx:.2f} {lp.vy:.2f} {lp.vz:.2f} m/s")
    if (gp := got.get("GLOBAL_POSITION_INT")) is not None:
        out.append(f"global: lat {gp.lat * 1e-7:.7f} lon {gp.lon * 1e-7:.7f} deg, alt "
                   f"{gp.alt / 1000:.2f} m AMSL, {gp.relative_alt / 1000:.2f} m above home")
    if (hp := got.get("HOME_POSITION")) is not None:
        out.append(f"home: lat {hp.latitude * 1e-7:.7f} lon {hp.longitude * 1e-7:.7f} deg, alt "
                   f"{hp.altitude / 1000:.2f} m AMSL")
    else:
        out.append("home: not sent")
    return out


def cmd_status(s: Session) -> int:
    required = {"SYS_STATUS", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"}
    c = s.client()
    got: dict[str, MavMessage] = {"HEARTBEAT": c.last_heartbeat}
    deadline = time.monotonic() + s.timeout
    while not required <= got.keys() and (m := _read(
            c, required | {"HEARTBEAT", "HOME_POSITION"}, deadline)) is not None:
        got[m.get_type()] = m
    missing = sorted(required - got.keys())
    if not missing and "HOME_POSITION" not in got:
        if (hp := _request_home(c, min(deadline, time.monotonic() + 1.0))) is not None:
            got["HOME_POSITION"] = hp
    print(f"system {s.args.sysid}:")
    for line in _status_lines(got) + [f"statustext: {t}" for t in c.statustexts]:
        print(f"  {line}")
    if missing:
        raise LinkTimeout(f"status: no {', '.join(missing)} within {s.timeout:g} s")
    return EXIT_OK


def cmd_wait_landed(s: Session) -> int:
    timeout = s.timeout if s.args.wait_timeout is None else s.args.wait_timeout
    c = s.client()
    deadline = time.monotonic() + timeout
    landed, shown = "unknown", ""
    while True:
        state = f"{landed}, {'armed' if _armed(c.last_heartbeat) else 'disarmed'}"
        if state != shown:
            print(f"wait-landed: {state}")
            shown = state
        if state == "ON_GROUND, disarmed":
            print("wait-landed: on the ground and disarmed")
            return EXIT_OK
        m = _read(c, {"EXTENDED_SYS_STATE", "HEARTBEAT"}, deadline)
        if m is None:
            raise LinkTimeout(f"wait-landed: not on the ground and disarmed within {timeout:g} s "
                              f"({state})")
        if m.get_type() == "EXTENDED_SYS_STATE":
            landed = LANDED.get(int(m.landed_state), f"landed_state {m.landed_state}")


# --- command line ---------------------------------------------------------------------------

Arg = str | tuple[str, dict[str, Any]]


def _leaf(parent: Any, name: str, func: Callable[[Session], int], help_: str, *args: Arg) -> None:
    q = parent.add_parser(name, help=help_, description=help_)
    q.set_defaults(func=func)
    for a in args:
        flag, opts = (a, {}) if isinstance(a, str) else a
        q.add_argument(flag, **opts)


def _simple(what: str, send: Callable[[MavClient, argparse.Namespace], int]
            ) -> Callable[[Session], int]:
    """A subcommand that sends one command and reports its ACK."""
    return lambda s: _command(s, what, lambda c: send(c, s.args))


def build_parser() -> argparse.ArgumentParser:
    """The ``quad-gcs`` argument parser; each leaf sets ``func``."""
    p = argparse.ArgumentParser(prog="quad-gcs", description="MAVLink ground station CLI. "
                                "Exit: 0 ok, 1 refused, 2 bad input, 3 no answer in time.")
    p.add_argument("--connect", default="udpin:127.0.0.1:14550",
                   help="udpin:HOST:PORT (bind, the vehicle sends to us; default "
                   "%(default)s) or udpout:HOST:PORT (send to the vehicle's listen port)")
    p.add_argument("--sysid", type=int, default=1, help="target vehicle (default 1)")
    p.add_argument("--gcs-sysid", type=int, default=255, help="our system id (default 255)")
    p.add_argument("--gcs-compid", type=int, default=190, help="our component id (default 190)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds per wait (default 10)")
    p.add_argument("--signing-key", help="sign with this MAVLink 2 key file (as the FC's)")
    top = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    mis, fen, par = (top.add_parser(g, help=h).add_subparsers(dest="sub", required=True,
                                                               metavar="ACTION")
                     for g, h in (("mission", "upload, download, clear, start"),
                                  ("fence", "upload, download, clear (geofence, .plan files)"),
                                  ("params", "load, save, set, get")))
    real: dict[str, Any] = {"type": float}
    force = ("--force", {"action": "store_true", "help": "skip the vehicle's checks"})
    _leaf(mis, "upload", cmd_mission_upload, "upload a .plan or .waypoints file", "file")
    _leaf(mis, "download", cmd_mission_download, "download to a .plan or .waypoints", "file")
    _leaf(mis, "clear", cmd_mission_clear, "clear the vehicle's mission")
    _leaf(mis, "start", _simple("mission start", lambda c, a: c.mission_start(a.first)),
          "MAV_CMD_MISSION_START (from item FIRST, default 0)",
          ("first", {"type": int, "nargs": "?", "default": 0}))
    _leaf(fen, "upload", cmd_fence_upload, "upload the geoFence of a .plan file", "file")
    _leaf(fen, "download", cmd_fence_download, "download the fence to a .plan file", "file")
    _leaf(fen, "clear", cmd_fence_clear, "clear the vehicle's geofence")
    _leaf(par, "load", cmd_params_load, "set every value of a .parm, read each back", "file")
    _leaf(par, "save", cmd_params_save, "write all parameters to a .parm file", "file")
    _leaf(par, "set", cmd_params_set, "set one parameter", "name", ("value", real))
    _leaf(par, "get", cmd_params_get, "read one parameter", "name")
    _leaf(top, "arm", _simple("arm", lambda c, a: c.arm(a.force)), "arm the motors", force)
    _leaf(top, "disarm", _simple("disarm", lambda c, a: c.disarm(a.force)), "disarm", force)
    _leaf(top, "takeoff", cmd_takeoff, "NAV_TAKEOFF to ALT m above home", ("alt", real))
    _leaf(top, "land", _simple("land", lambda c, a: c.land()), "NAV_LAND here")
    _leaf(top, "rtl", _simple("rtl", lambda c, a: c.rtl()), "NAV_RETURN_TO_LAUNCH")
    _leaf(top, "mode", cmd_mode, "DO_SET_MODE in PX4's modes",
          ("name", {"choices": sorted(USER_MODES)}))
    _leaf(top, "goto", cmd_goto, "offboard step to local NED X Y Z (m)",
          *((axis, {**real, "metavar": axis.upper()}) for axis in "xyz"),
          ("--yaw", {**real, "help": "heading, deg from north (default: not set)"}),
          ("--hold", {**real, "default": 10.0, "help": "stream at most S s (default 10)"}),
          ("--tolerance", {**real, "default": 0.3,
                           "help": "done within M m (default 0.3; 0: stream all of --hold)"}))
    _leaf(top, "status", cmd_status, "mode, armed, SYS_STATUS, landed state, positions, home")
    _leaf(top, "wait-landed", cmd_wait_landed, "wait until on the ground and disarmed",
          ("--timeout", {**real, "dest": "wait_timeout", "help": "seconds (default: --timeout)"}))
    _telemetry_commands(top)
    return p


def _telemetry_commands(top: Any) -> None:
    """watch, record, report: Zenoh telemetry (issue 6), no MAVLink link opened."""
    from groundstation.telemetry import record, watch
    from groundstation.telemetry import report as telemetry_report

    for name, mod, run_, help_ in (
            ("watch", watch, watch.watch, "live view of every vehicle on the Zenoh network"),
            ("record", record, record.record, "record all telemetry to a Parquet file"),
            ("report", telemetry_report, telemetry_report.run_report,
             "flight summary from a recording (.parquet) or an FC log (.tlog)")):
        q = top.add_parser(name, help=help_, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(q)
        q.set_defaults(func=lambda s, run_=run_: _as_usage(run_, s.args))


def _as_usage(run_: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    try:
        return run_(args)
    except ValueError as exc:  # bad endpoint, vehicle id, unreadable recording
        raise UsageError(str(exc)) from exc


def _fail(code: int, text: str) -> int:
    print(f"quad-gcs: {text}", file=sys.stderr)
    return code


def run(argv: Sequence[str] | None = None, link_factory: LinkFactory = open_link) -> int:
    """Parse ``argv``, do the subcommand, print what happened; return the exit code."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse printed the usage error
        return EXIT_USAGE if exc.code else EXIT_OK
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        return _fail(EXIT_USAGE, f"--timeout {args.timeout}: must be a finite number > 0 s")
    s = Session(args, link_factory)
    try:
        return int(args.func(s))
    except CommandRefused as exc:
        what = COMMANDS.get(exc.command, f"command {exc.command}")
        return _fail(EXIT_REFUSED, f"{what} refused by system {args.sysid}: "
                     f"{RESULTS.get(exc.result, f'MAV_RESULT {exc.result}')}{s.why()}")
    except MissionRefused as exc:
        return _fail(EXIT_REFUSED, f"{exc} [{MISSION_RESULTS.get(exc.result, exc.result)}]")
    except (ParamRefused, Refused) as exc:
        return _fail(EXIT_REFUSED, str(exc))
    except LinkTimeout as exc:  # before OSError: a TimeoutError is one
        return _fail(EXIT_TIMEOUT, f"timeout: {exc}")
    except (UsageError, GainFileError, MissionError, LinkError) as exc:
        return _fail(EXIT_USAGE, str(exc))
    except OSError as exc:  # unreadable or unwritable file
        return _fail(EXIT_USAGE, f"{exc.filename or ''}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        return _fail(130, "interrupted")
    finally:
        s.close()


def main() -> None:
    """Entry point of ``quad-gcs``."""
    sys.exit(run())


if __name__ == "__main__":
    main()
