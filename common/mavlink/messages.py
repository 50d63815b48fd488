"""The message factories: every message the project sends, built from SI values with units in
the argument names, so no module outside ``common.mavlink`` needs pymavlink.

One small function per message type.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from common.mavlink.codec import MavMessage, mavlink

UINT16_MAX = 0xFFFF
INT32_MAX = 0x7FFFFFFF


def message_id(name: str) -> int:
    """MAVLink message id of a message name such as 'HOME_POSITION'."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}"))


def message(msg_name: str, /, **fields: Any) -> MavMessage:
    """Build any message by name; omitted fields are zero (arrays zero-filled, strings empty).

    Strings for char fields are ASCII-encoded and must fit; unknown field names raise.
    """
    cls = getattr(mavlink, f"MAVLink_{msg_name.lower()}_message", None)
    if cls is None:
        raise ValueError(f"no MAVLink message called {msg_name!r} in the dialect")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    unknown = set(fields) - set(cls.fieldnames)
    if unknown:
        raise TypeError(f"{msg_name}: unknown fields {sorted(unknown)}; "
                        f"fields are {cls.fieldnames}")
    args: list[Any] = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[fname]
        v = fields.get(fname)
        if ftype == "char":
            raw = v.encode("ascii") if isinstance(v, str) else bytes(v or b"")
            if len(raw) > n:
                raise ValueError(f"{msg_name}.{fname}: {len(raw)} characters, at most {n} fit")
            args.append(raw)
        elif n:
            vals = list(v) if v is not None else []
            if len(vals) > n:
                raise ValueError(f"{msg_name}.{fname}: {len(vals)} values, at most {n} fit")
            args.append(vals + [0] * (n - len(vals)))
        else:
            args.append(0 if v is None else v)
    return cls(*args)


_ZEROS = [0.0] * 58  # padding of the fixed-size float arrays


def _i(x: float) -> int:
    return int(round(x))


def _cdeg(angle_rad: float) -> int:
    """Angle as centidegrees 0..35999, UINT16_MAX when unknown (NaN)."""
    if not math.isfinite(angle_rad):
        return UINT16_MAX
    return _i(math.degrees(angle_rad) % 360.0 * 100) % 36000


def heartbeat(base_mode: int, custom_mode: int, system_status: int,
              mav_type: int = mavlink.MAV_TYPE_QUADROTOR,
              autopilot: int = mavlink.MAV_AUTOPILOT_GENERIC) -> MavMessage:
    """HEARTBEAT of a vehicle (custom_mode in PX4's layout, see px4_custom_mode)."""
    return mavlink.MAVLink_heartbeat_message(mav_type, autopilot, base_mode, custom_mode,
                                             system_status, 3)


def gcs_heartbeat() -> MavMessage:
    """HEARTBEAT of a ground station."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def sys_status(present: int, enabled: int, health: int, load_permille: int = 0,
               voltage_mv: int = UINT16_MAX, current_ca: int = -1,
               battery_remaining_pct: int = -1, drop_rate_comm: int = 0,
               errors_comm: int = 0) -> MavMessage:
    """SYS_STATUS with MAV_SYS_STATUS_SENSOR_* bitmasks (unknown battery by default)."""
    return message("SYS_STATUS", onboard_control_sensors_present=present,
                   onboard_control_sensors_enabled=enabled, onboard_control_sensors_health=health,
                   load=load_permille, voltage_battery=voltage_mv, current_battery=current_ca,
                   battery_remaining=battery_remaining_pct, drop_rate_comm=drop_rate_comm,
                   errors_comm=errors_comm)


def extended_sys_state(landed_state: int) -> MavMessage:
    return message("EXTENDED_SYS_STATE", landed_state=landed_state,
                   vtol_state=mavlink.MAV_VTOL_STATE_UNDEFINED)


def attitude(time_boot_ms: int, roll: float, pitch: float, yaw: float, rollspeed: float,
             pitchspeed: float, yawspeed: float) -> MavMessage:
    """ATTITUDE: NED/FRD Euler angles (rad) and FRD body rates (rad/s)."""
    return mavlink.MAVLink_attitude_message(time_boot_ms, roll, pitch, yaw, rollspeed,
                                            pitchspeed, yawspeed)


def attitude_quaternion(time_boot_ms: int, q_wxyz: Sequence[float],
                        rates_frd_radps: Sequence[float]) -> MavMessage:
    """ATTITUDE_QUATERNION: q_wxyz of R_ned_frd, FRD body rates (rad/s)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    p, q, r = (float(c) for c in rates_frd_radps)
    return message("ATTITUDE_QUATERNION", time_boot_ms=time_boot_ms, q1=w, q2=x, q3=y, q4=z,
                   rollspeed=p, pitchspeed=q, yawspeed=r)


def local_position_ned(time_boot_ms: int, pos_ned_m: Sequence[float],
                       vel_ned_mps: Sequence[float]) -> MavMessage:
    x, y, z = (float(c) for c in pos_ned_m)
    vx, vy, vz = (float(c) for c in vel_ned_mps)
    return mavlink.MAVLink_local_position_ned_message(time_boot_ms, x, y, z, vx, vy, vz)


def global_position_int(time_boot_ms: int, lat_deg: float, lon_deg: float, alt_amsl_m: float,
                        rel_alt_m: float, vel_ned_mps: Sequence[float],
                        hdg_rad: float = math.nan) -> MavMessage:
    """GLOBAL_POSITION_INT from SI values (heading NaN -> unknown)."""
    vx, vy, vz = (_i(c * 100) for c in vel_ned_mps)
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms, _i(lat_deg * 1e7), _i(lon_deg * 1e7), _i(alt_amsl_m * 1000),
        _i(rel_alt_m * 1000), vx, vy, vz, _cdeg(hdg_rad))


def gps_raw_int(time_usec: int, lat_deg: float, lon_deg: float, alt_amsl_m: float,
                fix_type: int = 3, satellites: int = 12, eph_m: float = 0.5, epv_m: float = 0.8,
                ground_speed_mps: float = 0.0, cog_rad: float = math.nan) -> MavMessage:
    return message("GPS_RAW_INT", time_usec=time_usec, fix_type=fix_type, lat=_i(lat_deg * 1e7),
                   lon=_i(lon_deg * 1e7), alt=_i(alt_amsl_m * 1000), eph=_i(eph_m * 100),
                   epv=_i(epv_m * 100), vel=_i(ground_speed_mps * 100), cog=_cdeg(cog_rad),
                   satellites_visible=satellites)


def home_position(lat_deg: float, lon_deg: float, alt_amsl_m: float,
                  pos_ned_m: Sequence[float] = (0.0, 0.0, 0.0), time_usec: int = 0) -> MavMessage:
    x, y, z = (float(c) for c in pos_ned_m)
    return message("HOME_POSITION", latitude=_i(lat_deg * 1e7), longitude=_i(lon_deg * 1e7),
                   altitude=_i(alt_amsl_m * 1000), x=x, y=y, z=z, q=[1.0, 0.0, 0.0, 0.0],
                   approach_x=0.0, approach_y=0.0, approach_z=0.0, time_usec=time_usec)


def battery_status(voltage_v: float, current_a: float, consumed_mah: float,
                   remaining_pct: int, battery_id: int = 0) -> MavMessage:
    """BATTERY_STATUS of one pack: total voltage in the first cell slot (the rest unused)."""
    cells = [min(int(voltage_v * 1000), UINT16_MAX - 1)] + [UINT16_MAX] * 9
    return message("BATTERY_STATUS", id=battery_id,
                   battery_function=mavlink.MAV_BATTERY_FUNCTION_ALL,
                   type=mavlink.MAV_BATTERY_TYPE_LIPO, temperature=32767, voltages=cells,
                   current_battery=int(current_a * 100), current_consumed=int(consumed_mah),
                   energy_consumed=-1, battery_remaining=int(remaining_pct),
                   charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_OK)


def message_interval(msg_id: int, interval_us: float) -> MavMessage:
    """MESSAGE_INTERVAL: the answer to MAV_CMD_GET_MESSAGE_INTERVAL (-1 stopped, 0 n/a)."""
    return message("MESSAGE_INTERVAL", message_id=msg_id, interval_us=int(interval_us))


def autopilot_version(capabilities: int, flight_sw_version: int = 0, uid: int = 0) -> MavMessage:
    return message("AUTOPILOT_VERSION", capabilities=capabilities,
                   flight_sw_version=flight_sw_version, uid=uid)


def protocol_version(min_version: int = 100, max_version: int = 200) -> MavMessage:
    """PROTOCOL_VERSION of a MAVLink 2 component (100 = 1.0, 200 = 2.0); the XML and library
    hashes are zero: pymavlink's generated code does not carry them."""
    return message("PROTOCOL_VERSION", version=max_version, min_version=min_version,
                   max_version=max_version)


def statustext(severity: int, text: str) -> MavMessage:
    """STATUSTEXT; text is made ASCII and cut to the 50 characters the field holds."""
    raw = text.encode("ascii", errors="replace")[:50]
    return message("STATUSTEXT", severity=severity, text=raw)


def command_long(target_system: int, target_component: int, command: int,
                 params: Sequence[float] = (), confirmation: int = 0) -> MavMessage:
    """COMMAND_LONG; params are param1..param7 (missing ones 0)."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    if len(p) != 7:
        raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
    return mavlink.MAVLink_command_long_message(target_system, target_component, command,
                                                confirmation, *p)


def command_int(target_system: int, target_component: int, command: int, frame: int,
                params: Sequence[float] = (), x: int = 0, y: int = 0, z: float = 0.0,
                current: int = 0, autocontinue: int = 0) -> MavMessage:
    """COMMAND_INT; params are param1..param4, x/y are lat/lon * 1e7 in global frames."""
    p = [float(v) for v in params] + [0.0] * (4 - len(params))
    if len(p) != 4:
        raise ValueError(f"COMMAND_INT takes at most 4 float params, got {len(params)}")
    return mavlink.MAVLink_command_int_message(target_system, target_component, frame, command,
                                               current, autocontinue, *p, x, y, z)


def command_ack(command: int, result: int, target_system: int, target_component: int,
                progress: int = 0, result_param2: int = 0) -> MavMessage:
    return mavlink.MAVLink_command_ack_message(command, result, progress, result_param2,
                                               target_system, target_component)


def request_message(target_system: int, target_component: int, msg_id: int,
                    confirmation: int = 0) -> MavMessage:
    """MAV_CMD_REQUEST_MESSAGE for one message id."""
    return command_long(target_system, target_component, mavlink.MAV_CMD_REQUEST_MESSAGE,
                        (msg_id,), confirmation)


def set_message_interval(target_system: int, target_component: int, msg_id: int,
                         interval_us: float) -> MavMessage:
    """MAV_CMD_SET_MESSAGE_INTERVAL (interval in us; -1 disables, 0 default rate)."""
    return command_long(target_system, target_component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        (msg_id, interval_us))


def param_value(name: str, value: float, count: int, index: int,
                param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> MavMessage:
    return mavlink.MAVLink_param_value_message(name.encode("ascii"), value, param_type, count,
                                               index)


def param_set(target_system: int, target_component: int, name: str, value: float,
              param_type: int = mavlink.MAV_PARAM_TYPE_REAL32) -> MavMessage:
    return mavlink.MAVLink_param_set_message(target_system, target_component,
                                             name.encode("ascii"), value, param_type)


def param_request_list(target_system: int, target_component: int) -> MavMessage:
    return mavlink.MAVLink_param_request_list_message(target_system, target_component)


def param_request_read(target_system: int, target_component: int, name: str = "",
                       index: int = -1) -> MavMessage:
    """By ``name`` when ``index`` is -1, else by index."""
    return mavlink.MAVLink_param_request_read_message(target_system, target_component,
                                                      name.encode("ascii"), index)


def mission_count(target_system: int, target_component: int, count: int,
                  mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_count_message(target_system, target_component, count,
                                                 mission_type)


def mission_item_int(target_system: int, target_component: int, seq: int, frame: int,
                     command: int, params: Sequence[float], x: int, y: int, z: float,
                     current: int = 0, autocontinue: int = 1,
                     mission_type: int = 0) -> MavMessage:
    """MISSION_ITEM_INT; params are param1..param4; x/y lat/lon * 1e7; z altitude, m."""
    p1, p2, p3, p4 = (float(v) for v in params)
    return mavlink.MAVLink_mission_item_int_message(target_system, target_component, seq, frame,
                                                    command, current, autocontinue, p1, p2, p3,
                                                    p4, x, y, z, mission_type)


def mission_request_int(target_system: int, target_component: int, seq: int,
                        mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_request_int_message(target_system, target_component, seq,
                                                       mission_type)


def mission_request(target_system: int, target_component: int, seq: int,
                    mission_type: int = 0) -> MavMessage:
    """The deprecated float MISSION_REQUEST (some clients still send it)."""
    return mavlink.MAVLink_mission_request_message(target_system, target_component, seq,
                                                   mission_type)


def mission_ack(target_system: int, target_component: int, result: int,
                mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_ack_message(target_system, target_component, result,
                                               mission_type)


def mission_current(seq: int, total: int = UINT16_MAX, mission_state: int = 0,
                    mission_mode: int = 0) -> MavMessage:
    return message("MISSION_CURRENT", seq=seq, total=total, mission_state=mission_state,
                   mission_mode=mission_mode)


def mission_item_reached(seq: int) -> MavMessage:
    return mavlink.MAVLink_mission_item_reached_message(seq)


def mission_clear_all(target_system: int, target_component: int,
                      mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_clear_all_message(target_system, target_component,
                                                     mission_type)


def mission_request_list(target_system: int, target_component: int,
                         mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_request_list_message(target_system, target_component,
                                                        mission_type)


def mission_write_partial_list(target_system: int, target_component: int, start_index: int,
                               end_index: int, mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_write_partial_list_message(target_system, target_component,
                                                              start_index, end_index,
                                                              mission_type)


def mission_request_partial_list(target_system: int, target_component: int, start_index: int,
                                 end_index: int, mission_type: int = 0) -> MavMessage:
    return mavlink.MAVLink_mission_request_partial_list_message(
        target_system, target_component, start_index, end_index, mission_type)


def mission_set_current(target_system: int, target_component: int, seq: int) -> MavMessage:
    return mavlink.MAVLink_mission_set_current_message(target_system, target_component, seq)


TYPE_MASK_POSITION_YAW = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
"""type_mask of SET_POSITION_TARGET_LOCAL_NED using position and yaw only."""


def set_position_target_local_ned(time_boot_ms: int, target_system: int, target_component: int,
                                  pos_ned_m: Sequence[float], yaw_ned_rad: float,
                                  type_mask: int = TYPE_MASK_POSITION_YAW,
                                  vel_ned_mps: Sequence[float] = (0.0, 0.0, 0.0),
                                  acc_ned_mps2: Sequence[float] = (0.0, 0.0, 0.0),
                                  yaw_rate_radps: float = 0.0) -> MavMessage:
    """Offboard setpoint in MAV_FRAME_LOCAL_NED (position m, yaw from north, rad)."""
    x, y, z = (float(c) for c in pos_ned_m)
    vx, vy, vz = (float(c) for c in vel_ned_mps)
    ax, ay, az = (float(c) for c in acc_ned_mps2)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, target_system, target_component, mavlink.MAV_FRAME_LOCAL_NED, type_mask,
        x, y, z, vx, vy, vz, ax, ay, az, yaw_ned_rad, yaw_rate_radps)


def setup_signing(target_system: int, target_component: int, key: bytes,
                  initial_timestamp: int) -> MavMessage:
    """SETUP_SIGNING: hand a vehicle its 32-byte key (all zeros and timestamp 0: signing
    off). Send it only on a link the vehicle trusts: the key travels in clear."""
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
    return mavlink.MAVLink_setup_signing_message(target_system, target_component, list(key),
                                                 int(initial_timestamp))


def set_mode(target_system: int, base_mode: int, custom_mode: int) -> MavMessage:
    """The deprecated SET_MODE message (prefer MAV_CMD_DO_SET_MODE)."""
    return mavlink.MAVLink_set_mode_message(target_system, base_mode, custom_mode)


def hil_state_quaternion(time_usec: int, q_wxyz: Sequence[float],
                         rates_frd_radps: Sequence[float], lat_deg: float, lon_deg: float,
                         alt_amsl_m: float, vel_ned_mps: Sequence[float],
                         acc_frd_mps2: Sequence[float] = (0.0, 0.0, -9.80665)) -> MavMessage:
    """HIL_STATE_QUATERNION from SI values (the wire units are 1e-7 deg, mm, cm/s and mG).
    Written out by hand: the plant builds one per step."""
    p, q, r = rates_frd_radps
    vn, ve, vd = vel_ned_mps
    ax, ay, az = acc_frd_mps2
    speed = round(math.sqrt(vn * vn + ve * ve + vd * vd) * 100.0)
    mg = 1000.0 / 9.80665
    return mavlink.MAVLink_hil_state_quaternion_message(
        time_usec, [float(c) for c in q_wxyz], float(p), float(q), float(r),
        round(lat_deg * 1e7), round(lon_deg * 1e7), round(alt_amsl_m * 1000.0),
        round(vn * 100.0), round(ve * 100.0), round(vd * 100.0), speed, speed,
        round(ax * mg), round(ay * mg), round(az * mg))


def hil_actuator_controls(time_usec: int, controls: Sequence[float], mode: int,
                          flags: int = 0) -> MavMessage:
    """HIL_ACTUATOR_CONTROLS; ``controls`` (at most 16, normalised) are zero-padded."""
    c = list(map(float, controls))
    if len(c) > 16:
        raise ValueError(f"at most 16 controls, got {len(c)}")
    c += _ZEROS[:16 - len(c)]
    return mavlink.MAVLink_hil_actuator_controls_message(time_usec, c, mode, flags)


def debug_float_array(time_usec: int, name: str, array_id: int,
                      data: Sequence[float]) -> MavMessage:
    """DEBUG_FLOAT_ARRAY (up to 58 floats): the FC's per-tick controller record."""
    d = list(map(float, data))
    if len(d) > 58:
        raise ValueError(f"DEBUG_FLOAT_ARRAY holds 58 floats, got {len(d)}")
    d += _ZEROS[:58 - len(d)]
    return mavlink.MAVLink_debug_float_array_message(time_usec, name.encode("ascii"), array_id, d)


def named_value_float(time_boot_ms: int, name: str, value: float) -> MavMessage:
    """NAMED_VALUE_FLOAT (name at most 10 characters)."""
    return message("NAMED_VALUE_FLOAT", time_boot_ms=time_boot_ms, name=name, value=value)


def debug_vect(name: str, time_usec: int, x: float, y: float, z: float) -> MavMessage:
    """DEBUG_VECT (name at most 10 characters)."""
    return message("DEBUG_VECT", name=name, time_usec=time_usec, x=x, y=y, z=z)


def timesync(tc1: int, ts1: int) -> MavMessage:
    return message("TIMESYNC", tc1=tc1, ts1=ts1)
