"""The FC's telemetry streams to ground stations: what each message says and how often.

Every stream has a default interval (wall seconds: ground stations live in wall time) that
SET_MESSAGE_INTERVAL changes (interval_us > 0), resets (0) or stops (-1); REQUEST_MESSAGE
sends one now. Values come from the flight state (fc.vehicle.flight, ENU inside) and leave in the
MAVLink frames (NED/FRD) through common.mavlink's factories.

SYS_STATUS bits, honestly: gyro, accelerometer, magnetometer, barometer and GPS are present
and enabled once their data has come from the plant (HIL_SENSOR, HIL_GPS), healthy while it
keeps coming and the estimator takes it (fc.vehicle.estimation); the AHRS bit is the
estimator's, healthy once it has converged and its arming checks pass; the pre-arm check is
healthy when arming would be accepted (both from fc.vehicle.arming's one evaluation); the
battery (fc.vehicle.flight.Battery, a model) is present. ESTIMATOR_STATUS
carries the estimator's solution flags, test ratios and accuracies; GPS_RAW_INT the last
fix as the receiver gave it (fix type, satellites, eph/epv), or none. The
geofence is present and enabled while one acts (GF_ACTION set and a parameter limit or an
uploaded fence zone, fc.vehicle.failsafes.Failsafes.fence_status); its health bit is set unless the
vehicle is out of the fence, also when there is none, because ground stations read a clear
geofence health bit as "fence breached". The on-board log
(MAV_SYS_STATUS_LOGGING) is present and enabled, healthy unless its disk failed (full, I/O
error: logging stopped) or records were dropped in the last 5 s (a disk too slow).

AUTOPILOT_VERSION carries the package's version (importlib.metadata, PX4's encoding: major,
minor, patch, release type in the four bytes) and the first 8 bytes of the checkout's git
commit (flight_custom_version, in PX4's byte order for its git hash), read once from
``.git`` without running git; zeros when neither is known (an installed copy without a
checkout).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import math
import platform
import re
import sys
from pathlib import Path
from typing import Any, Protocol

from common import mavlink as ml
from common.frames import Home, enu_to_geodetic, euler_enu_to_euler_ned, euler_enu_to_quat_ned
from common.state_layout import (
    X_DPHI,
    X_DPSI,
    X_DTHETA,
    X_DX,
    X_DY,
    X_DZ,
    X_PHI,
    X_PSI,
    X_THETA,
    X_X,
    X_Y,
    X_Z,
)
from fc.core.control import O_OMEGA
from fc.vehicle import standard_modes
from fc.vehicle.flight import Flight

# Default stream intervals, s. Position and attitude at 10 Hz as PX4 sends them to a GCS;
# VFR_HUD at 4 Hz and ALTITUDE at 1 Hz, PX4's rates on a ground-station link (its mavlink
# module's MAVLINK_MODE_NORMAL); CURRENT_MODE at the standard modes spec's nominal 0.5 Hz
# (and at once on a change, fc.vehicle.vehicle.poll).
DEFAULT_STREAMS: dict[str, float] = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 0.1,
    "ATTITUDE_QUATERNION": 0.1, "LOCAL_POSITION_NED": 0.1, "GLOBAL_POSITION_INT": 0.2,
    "GPS_RAW_INT": 1.0, "HOME_POSITION": 2.0, "BATTERY_STATUS": 1.0, "MISSION_CURRENT": 1.0,
    "ESTIMATOR_STATUS": 1.0, "VFR_HUD": 0.25, "ALTITUDE": 1.0, "CURRENT_MODE": 2.0,
}
# Not streamed by default: sent on REQUEST_MESSAGE, or streamed once SET_MESSAGE_INTERVAL
# gives them an interval.
ON_REQUEST = ("AUTOPILOT_VERSION", "PROTOCOL_VERSION", "AVAILABLE_MODES",
              "AVAILABLE_MODES_MONITOR")
SENDABLE = (*DEFAULT_STREAMS, *ON_REQUEST)
"""Every state message the FC sends: each can be requested and given an interval. The
replies of its protocols (COMMAND_ACK, PARAM_VALUE, the mission and log transfers,
MESSAGE_INTERVAL) and its events (STATUSTEXT, MISSION_ITEM_REACHED) answer what caused
them and are not requestable (REQUEST_MESSAGE: UNSUPPORTED)."""

BATTERY_BIT = ml.MAV_SYS_STATUS_SENSOR_BATTERY
PREARM_BIT = ml.MAV_SYS_STATUS_PREARM_CHECK
GEOFENCE_BIT = ml.MAV_SYS_STATUS_GEOFENCE
LOGGING_BIT = ml.MAV_SYS_STATUS_LOGGING
# What the vehicle does, each bit for a handler it has: parameters travel as REAL32 with
# integers cast to float (fc.vehicle.services.params), which is PARAM_ENCODE_C_CAST;
# offboard takes local, global and attitude setpoints (fc.vehicle.services.offboard).
CAPABILITIES = (ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | ml.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | ml.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | ml.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | ml.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
PACKAGE = "quad-smc-sitl"
# MAVLink FIRMWARE_VERSION_TYPE, by the suffix of a PEP 440 version.
_RELEASE_TYPES = (("dev", 0), ("a", 64), ("b", 128), ("rc", 192))
_OFFICIAL = 255


def encode_version(version: str) -> int:
    """'1.2.3' -> PX4's flight_sw_version word: major << 24 | minor << 16 | patch << 8 |
    FIRMWARE_VERSION_TYPE (255 a release, 0 dev, 64 alpha, 128 beta, 192 rc); 0 if the
    string is no version."""
    m = re.match(r"(\d+)(?:\.(\d+))?(?:\.(\d+))?(.*)", version.strip())
    if m is None:
        return 0
    major, minor, patch = (min(int(g or 0), 255) for g in m.groups()[:3])
    rest = m.group(4).lower()
    kind = next((t for tag, t in _RELEASE_TYPES if tag in rest), _OFFICIAL if not rest
                else 0)
    return major << 24 | minor << 16 | patch << 8 | kind


ROOT_DIR = Path(__file__).resolve().parents[2]
"""The checkout this FC runs from (or the installed package's parent directory)."""


def _git_dir(root: Path) -> Path | None:
    dot = root / ".git"
    if dot.is_file():  # a worktree: "gitdir: PATH"
        text = dot.read_text(encoding="utf-8").strip()
        if text.startswith("gitdir:"):
            return (root / text[7:].strip()).resolve()
        return None
    return dot if dot.is_dir() else None


def git_commit(root: Path) -> str | None:
    """The commit checked out at ``root`` (40 hex digits), from .git/HEAD and its ref (a
    loose ref, or packed-refs), or None where there is no checkout."""
    try:
        git = _git_dir(root)
        if git is None:
            return None
        head = (git / "HEAD").read_text(encoding="utf-8").strip()
        if not head.startswith("ref:"):
            return head if re.fullmatch(r"[0-9a-f]{40}", head) else None
        ref = head[4:].strip()
        common = git
        if (git / "commondir").is_file():  # worktrees keep refs in the main .git
            common = (git / (git / "commondir").read_text(encoding="utf-8").strip()).resolve()
        for base in (git, common):
            loose = base / ref
            if loose.is_file():
                text = loose.read_text(encoding="utf-8").strip()
                return text if re.fullmatch(r"[0-9a-f]{40}", text) else None
        for base in (git, common):
            packed = base / "packed-refs"
            if packed.is_file():
                for line in packed.read_text(encoding="utf-8").splitlines():
                    parts = line.split()
                    if len(parts) == 2 and parts[1] == ref:
                        return parts[0]
    except (OSError, UnicodeDecodeError):
        return None
    return None


def software_version() -> tuple[int, bytes]:
    """(flight_sw_version, flight_custom_version: 8 bytes of the git commit) of this FC."""
    try:
        version = encode_version(importlib.metadata.version(PACKAGE))
    except importlib.metadata.PackageNotFoundError:
        version = 0
    commit = git_commit(ROOT_DIR)
    # As PX4: the first 16 hex digits as a little-endian uint64 (MAVSDK swaps them back).
    custom = bytes.fromhex(commit[:16])[::-1] if commit and \
        re.fullmatch(r"[0-9a-f]{40}", commit) else bytes(8)
    return version, custom


SOFTWARE_VERSION = software_version()
"""Read once, when the FC starts."""
_IDS = {ml.message_id(n): n for n in SENDABLE}


def vehicle_uid(sysid: int) -> tuple[int, list[int]]:
    """AUTOPILOT_VERSION's uid and uid2: a hash of the host's name and the vehicle's system
    id, so two vehicles (or two machines) differ and one vehicle keeps its uid across
    restarts, as a board's serial number does; never 0 (QGC reads 0 as "no uid")."""
    digest = hashlib.blake2b(f"{platform.node()}/{PACKAGE}/{sysid}".encode(),
                             digest_size=26).digest()
    return int.from_bytes(digest[:8], "little") or 1, list(digest[8:])


def python_version_word() -> int:
    """os_sw_version: the Python running the FC, in flight_sw_version's encoding."""
    v = sys.version_info
    return encode_version(f"{v.major}.{v.minor}.{v.micro}")


def stream_name(msg_id: int) -> str | None:
    """The stream (or on-request message) of a MAVLink message id, None if we have none."""
    return _IDS.get(int(msg_id))


HOME_NOT_SET = "Home not set yet: the estimate is aligning"  # one STATUSTEXT


class StreamSource(Protocol):
    """What the streams read of a vehicle (fc.vehicle.vehicle), and their one way out."""

    flight: Flight
    home: Home
    sysid: int

    def send(self, msg: Any) -> None: ...

    def send_mission_current(self) -> None: ...

    def base_mode(self) -> int: ...

    def plant_alive(self) -> bool: ...

    def fence_status(self) -> tuple[bool, bool]: ...

    def crashed(self) -> bool: ...

    def arming_checks(self) -> Any: ...

    def log_healthy(self) -> bool: ...

    def load_permille(self) -> int: ...

    def comm_dropped(self) -> int: ...

    def home_set(self) -> bool: ...

    def sensor_health(self) -> tuple[int, int]: ...

    def estimator_status(self) -> dict[str, Any]: ...

    def gps_fix(self) -> tuple[int, int, float, float]: ...


class Streams:
    """Stream intervals and due times of one FC, and the messages they send."""

    def __init__(self, proc: StreamSource) -> None:
        self.proc = proc
        self.intervals = {name: DEFAULT_STREAMS.get(name, math.inf) for name in SENDABLE}
        self.next_due = {k: 0.0 for k in self.intervals}

    def set_interval(self, name: str, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics (-1 stop, 0 the default: none for the messages
        sent on request only); False if ``name`` is not a message the FC sends."""
        if name not in self.intervals or not math.isfinite(interval_us):
            return False
        self.intervals[name] = math.inf if interval_us < 0 else (
            DEFAULT_STREAMS.get(name, math.inf) if interval_us == 0 else interval_us * 1e-6)
        self.next_due[name] = 0.0
        return True

    def request(self, name: str, param2: float = 0.0) -> str | None:
        """REQUEST_MESSAGE: ``name`` now; param2 picks the mode of AVAILABLE_MODES (0 all,
        else its 1-based index). The reason when it cannot be sent, else None."""
        if name == "AVAILABLE_MODES":
            index = int(param2) if math.isfinite(param2) and param2 == int(param2) else -1
            msgs = standard_modes.available_modes(index)
            if msgs is None:
                return (f"Available modes: no mode {param2!r}, modes are "
                        f"1..{len(standard_modes.AVAILABLE)} (0 all)")
            for msg in msgs:
                self.proc.send(msg)
            return None
        if name == "HOME_POSITION" and not self.proc.home_set():
            return HOME_NOT_SET
        self.send(name)
        return None

    def interval_us(self, name: str) -> float:
        """MESSAGE_INTERVAL's value: us, -1 when stopped."""
        iv = self.intervals[name]
        return -1.0 if not math.isfinite(iv) else float(round(iv * 1e6))

    def tick(self, now: float) -> None:
        for name, interval in self.intervals.items():
            if now >= self.next_due[name] and math.isfinite(interval):
                self.next_due[name] = now + interval
                self.send(name)

    def send(self, name: str) -> None:
        p = self.proc
        if name == "MISSION_CURRENT":
            p.send_mission_current()
            return
        if name == "AVAILABLE_MODES":  # streamed: every mode
            for msg in standard_modes.available_modes(0) or ():
                p.send(msg)
            return
        msg = self.build(name)
        if msg is not None:
            p.send(msg)

    def build(self, name: str) -> Any:
        p = self.proc
        f, x = p.flight, p.flight.x
        t_ms = int(f.t_s * 1000)
        if name == "HEARTBEAT":
            status = ml.MAV_STATE_EMERGENCY if p.crashed() else (
                ml.MAV_STATE_ACTIVE if f.armed else ml.MAV_STATE_STANDBY)
            # MAV_AUTOPILOT_PX4: PX4's custom-mode layout, so MAVProxy, QGC and pymavlink
            # name the modes.
            return ml.heartbeat(p.base_mode(), ml.px4_custom_mode(*f.mode), status,
                                autopilot=ml.MAV_AUTOPILOT_PX4)
        if name == "SYS_STATUS":
            ok = p.plant_alive()
            fence_on, fence_ok = p.fence_status()
            checks = p.arming_checks()  # fc.vehicle.arming: as the ARM command answers now
            b = f.battery
            sensors, sensors_ok = p.sensor_health()
            present = sensors | PREARM_BIT | BATTERY_BIT | LOGGING_BIT | (
                GEOFENCE_BIT if fence_on else 0)
            sensors_ok &= ~checks.unhealthy_bits
            health = (sensors_ok if ok else 0) | (PREARM_BIT if checks.armable else 0) | (
                GEOFENCE_BIT if fence_ok else 0) | (
                BATTERY_BIT if b.remaining_frac > 0.1 else 0) | (
                LOGGING_BIT if p.log_healthy() else 0)
            return ml.sys_status(present, present, health, load_permille=p.load_permille(),
                                 voltage_mv=int(b.voltage_v * 1000),
                                 current_ca=int(b.current_a * 100),
                                 battery_remaining_pct=b.remaining_pct,
                                 errors_comm=min(0xFFFF, p.comm_dropped()))
        if name == "EXTENDED_SYS_STATE":
            return ml.extended_sys_state(ml.MAV_LANDED_STATE_ON_GROUND if f.on_ground
                                         else ml.MAV_LANDED_STATE_IN_AIR)
        if name == "ATTITUDE":
            roll, pitch, yaw = euler_enu_to_euler_ned(float(x[X_PHI]), float(x[X_THETA]),
                                                      float(x[X_PSI]))
            return ml.attitude(t_ms, roll, pitch, yaw, float(x[X_DPHI]), -float(x[X_DTHETA]),
                               -float(x[X_DPSI]))
        if name == "ATTITUDE_QUATERNION":
            q = euler_enu_to_quat_ned(float(x[X_PHI]), float(x[X_THETA]), float(x[X_PSI]))
            rates = (float(x[X_DPHI]), -float(x[X_DTHETA]), -float(x[X_DPSI]))
            return ml.attitude_quaternion(t_ms, q.tolist(), rates)
        if name == "LOCAL_POSITION_NED":
            return ml.local_position_ned(t_ms, (x[X_Y], x[X_X], -x[X_Z]),
                                         (x[X_DY], x[X_DX], -x[X_DZ]))
        if name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT"):
            lat, lon, alt = enu_to_geodetic(float(x[X_X]), float(x[X_Y]), float(x[X_Z]), p.home)
            if name == "GLOBAL_POSITION_INT":
                return ml.global_position_int(t_ms, lat, lon, alt, float(x[X_Z]),
                                              (float(x[X_DY]), float(x[X_DX]), -float(x[X_DZ])),
                                              math.degrees(math.pi / 2 - float(x[X_PSI])))
            speed = math.hypot(float(x[X_DX]), float(x[X_DY]))
            fix, sats, eph, epv = p.gps_fix()
            return ml.gps_raw_int(int(f.t_s * 1e6), lat, lon, alt, fix_type=fix,
                                  satellites=sats, eph_m=eph, epv_m=epv,
                                  ground_speed_mps=speed)
        if name == "ESTIMATOR_STATUS":
            return ml.message("ESTIMATOR_STATUS", **p.estimator_status())
        if name == "HOME_POSITION":
            if not p.home_set():
                return None
            return ml.home_position(p.home.lat_deg, p.home.lon_deg, p.home.alt_m,
                                    time_usec=int(f.t_s * 1e6))
        if name == "BATTERY_STATUS":
            b = f.battery
            return ml.battery_status(b.voltage_v, b.current_a, b.consumed_mah, b.remaining_pct)
        return self.build_other(name)

    def build_other(self, name: str) -> Any:
        """The messages of the instrument panel, the modes and the vehicle's identity."""
        p = self.proc
        f, x = p.flight, p.flight.x
        if name == "VFR_HUD":
            return self.vfr_hud()
        if name == "ALTITUDE":
            _, _, alt = enu_to_geodetic(float(x[X_X]), float(x[X_Y]), float(x[X_Z]), p.home)
            # The local origin is home: local and relative altitude are one.
            return ml.message("ALTITUDE", time_usec=int(f.t_s * 1e6), altitude_monotonic=alt,
                              altitude_amsl=alt, altitude_local=float(x[X_Z]),
                              altitude_relative=float(x[X_Z]), altitude_terrain=math.nan,
                              bottom_clearance=math.nan)
        if name == "CURRENT_MODE":
            return standard_modes.current_mode(f.mode)
        if name == "AVAILABLE_MODES_MONITOR":
            return standard_modes.modes_monitor()
        if name == "PROTOCOL_VERSION":
            return ml.protocol_version()
        if name == "AUTOPILOT_VERSION":
            version, custom = SOFTWARE_VERSION
            uid, uid2 = vehicle_uid(p.sysid)
            return ml.message("AUTOPILOT_VERSION", capabilities=CAPABILITIES,
                              flight_sw_version=version, middleware_sw_version=version,
                              os_sw_version=python_version_word(),
                              flight_custom_version=list(custom), uid=uid, uid2=uid2)
        return None

    def vfr_hud(self) -> Any:
        """VFR_HUD: no airspeed sensor and no wind estimate, so airspeed is ground speed (as
        PX4 without one); throttle is the rotors' thrust share, sum(omega^2)/(4 omega_max^2)."""
        p = self.proc
        f, x = p.flight, p.flight.x
        _, _, alt = enu_to_geodetic(float(x[X_X]), float(x[X_Y]), float(x[X_Z]), p.home)
        speed = math.hypot(float(x[X_DX]), float(x[X_DY]))
        omega = f.out[O_OMEGA:O_OMEGA + 4]
        share = float((omega * omega).sum()) / (4.0 * f.omega_max * f.omega_max)
        heading_deg = round(math.degrees(math.pi / 2 - float(x[X_PSI]))) % 360
        return ml.message("VFR_HUD", airspeed=speed, groundspeed=speed, heading=heading_deg,
                          throttle=min(100, max(0, round(share * 100))), alt=alt,
                          climb=float(x[X_DZ]))
