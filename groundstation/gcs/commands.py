"""The ``quad-gcs`` subcommands over MAVLink: each checks its input (files, numbers) before it
opens a link, so bad input sends nothing, does one job and returns the exit code; what it
prints is its report. The names it shows for MAVLink enums are read from the dialect.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable

import missions
from common import mavlink as ml
from common.errors import CommandRefused, LinkTimeout, ParamRefused
from common.mavlink import MavMessage
from common.mavlink.modes import USER_MODES, px4_decode_custom_mode
from common.mavlink.modes import mode_name as display_name
from groundstation.gcs.client import MavClient
from groundstation.gcs.session import EXIT_OK, Refused, Session, UsageError, armed, read_until
from groundstation.gcs.transfers import (
    FENCE,
    MISSION,
    RALLY,
    check_suffix,
    clear,
    download,
    request_home,
    upload,
    upload_at_home,
)

SETPOINT_PERIOD_S = 0.05  # offboard setpoints at 20 Hz (PX4 wants > 2 Hz before and after)
PRESTREAM_S = 0.5  # setpoints sent before asking for OFFBOARD, as PX4 requires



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
# SYS_STATUS bits `status` shows.
SENSORS = (("gyro", ml.MAV_SYS_STATUS_SENSOR_3D_GYRO), ("accel", ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
           ("gps", ml.MAV_SYS_STATUS_SENSOR_GPS), ("geofence", ml.MAV_SYS_STATUS_GEOFENCE),
           ("log", ml.MAV_SYS_STATUS_LOGGING), ("prearm", ml.MAV_SYS_STATUS_PREARM_CHECK))


def mode_name(custom_mode: int) -> str:
    """A PX4 custom_mode word as the name `mode` takes ('hold', ...) or 'main M sub S'."""
    # The user names are PX4's display names in lower case (USER_MODES adds aliases only).
    return display_name(px4_decode_custom_mode(custom_mode)).lower()


def fmt32(x: float) -> str:
    """The shortest text that reads back to the same float32 (how a REAL32 param was meant),
    written as a ground station shows it: 10, 0.3, 1e-05 (not %g's 1e+01)."""
    if not math.isfinite(x):
        return repr(x)
    for digits in range(1, 10):
        s = f"{x:.{digits}g}"
        if struct.pack("<f", float(s)) == struct.pack("<f", x):
            # repr of the shortest decimal: plain notation from 1e-4 to 1e16, no ".0".
            text = repr(float(s))
            return text[:-2] if text.endswith(".0") else text
    return repr(x)


def cmd_mission_upload(s: Session) -> int:
    if not s.args.at_home:
        return upload(s, MISSION)
    return upload_at_home(s)


def cmd_mission_download(s: Session) -> int:
    return download(s, MISSION)


def cmd_mission_clear(s: Session) -> int:
    return clear(s, MISSION)


def cmd_fence_upload(s: Session) -> int:
    return upload(s, FENCE)


def cmd_fence_download(s: Session) -> int:
    return download(s, FENCE)


def cmd_fence_clear(s: Session) -> int:
    return clear(s, FENCE)


def cmd_rally_upload(s: Session) -> int:
    return upload(s, RALLY)


def cmd_rally_download(s: Session) -> int:
    return download(s, RALLY)


def cmd_rally_clear(s: Session) -> int:
    return clear(s, RALLY)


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
    check_suffix(s.args.file, (".parm",))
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


def run_command(s: Session, what: str, send: Callable[[MavClient], int]) -> int:
    send(s.client())
    print(f"{what}: accepted by system {s.args.sysid}")
    return EXIT_OK


def cmd_takeoff(s: Session) -> int:
    alt = s.args.alt
    if not (math.isfinite(alt) and alt > 0):
        raise UsageError(f"takeoff altitude {alt} m: must be a finite number > 0")
    return run_command(s, f"takeoff to {alt:g} m", lambda c: c.takeoff(alt))


def cmd_mode(s: Session) -> int:
    main, sub = USER_MODES[s.args.name]
    return run_command(s, f"mode {s.args.name}", lambda c: c.set_mode(main, sub))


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
            m = read_until(c, {"LOCAL_POSITION_NED", "COMMAND_ACK"}, min(next_s, until_s))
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


def signing_line(hb: MavMessage | None, we_sign: bool) -> str:
    """Whether the vehicle signs (MAVLink 2 incompat flag SIGNED on its HEARTBEAT, which a
    client reads whether or not it has the key) and what that means for this client."""
    buf = bytes(hb.get_msgbuf()) if hb is not None else b""
    if len(buf) < 3 or buf[0] != 0xFD:
        return "signing: unknown (no MAVLink 2 HEARTBEAT)"
    if not buf[2] & 0x01:
        return ("signing: off (the vehicle's packets are unsigned)"
                + ("; this client signs anyway" if we_sign else ""))
    if we_sign:
        return "signing: on (the vehicle signs; this client signs with --signing-key)"
    return ("signing: ON: the vehicle signs and drops unsigned commands and writes from this "
            "client; give --signing-key FILE, or restart the vehicle without its key "
            "(quad-sitl up --no-signing)")


def _status_lines(got: dict[str, MavMessage]) -> list[str]:
    """Human lines for what `status` gathered."""
    out = []
    if (hb := got.get("HEARTBEAT")) is not None:
        out.append(f"heartbeat: mode {mode_name(hb.custom_mode)}, "
                   f"{'armed' if armed(hb) else 'disarmed'}, "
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
    while not required <= got.keys() and (m := read_until(
            c, required | {"HEARTBEAT", "HOME_POSITION"}, deadline)) is not None:
        got[m.get_type()] = m
    missing = sorted(required - got.keys())
    if not missing and "HOME_POSITION" not in got:
        if (hp := request_home(c, min(deadline, time.monotonic() + 1.0))) is not None:
            got["HOME_POSITION"] = hp
    print(f"system {s.args.sysid}:")
    sign = signing_line(got["HEARTBEAT"], bool(s.args.signing_key))
    for line in [*_status_lines(got), sign, *(f"statustext: {t}" for t in c.statustexts)]:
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
        state = f"{landed}, {'armed' if armed(c.last_heartbeat) else 'disarmed'}"
        if state != shown:
            print(f"wait-landed: {state}")
            shown = state
        if state == "ON_GROUND, disarmed":
            print("wait-landed: on the ground and disarmed")
            return EXIT_OK
        m = read_until(c, {"EXTENDED_SYS_STATE", "HEARTBEAT"}, deadline)
        if m is None:
            raise LinkTimeout(f"wait-landed: not on the ground and disarmed within {timeout:g} s "
                              f"({state})")
        if m.get_type() == "EXTENDED_SYS_STATE":
            landed = LANDED.get(int(m.landed_state), f"landed_state {m.landed_state}")


