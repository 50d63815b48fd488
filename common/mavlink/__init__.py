"""The MAVLink half of ``common``: the only package of the project that imports pymavlink.

A facade: ``from common import mavlink as ml; ml.UdpLink(...)``, ``ml.heartbeat(...)``. The
code lives in modules of one role each:

- :mod:`.codec`: the dialect (MAVLink 2 ``common``, chosen explicitly), packing and parsing,
  the per-tick fast path, signing;
- :mod:`.transport`: the :class:`Link` seam, :class:`UdpLink` (loopback only) and
  :class:`MemoryLink`;
- :mod:`.messages`: the factories of every message the project sends;
- :mod:`.tlog`: the .tlog writer thread and reader;
- :mod:`.modes`: PX4's flight-mode table (no pymavlink there).

The MAVLink enums are re-exported by name (``ml.MAV_CMD_NAV_TAKEOFF``), the families the
project uses only.
"""

from __future__ import annotations

from typing import Any

from common.mavlink.codec import (
    LinkStats,
    MavMessage,
    crc_extra,
    mavlink,
    message_from_fields,
    parse_unsigned,
    signing_timestamp_now,
)
from common.mavlink.messages import (
    INT32_MAX,
    TYPE_MASK_POSITION_YAW,
    UINT16_MAX,
    attitude,
    attitude_quaternion,
    autopilot_version,
    battery_status,
    command_ack,
    command_int,
    command_long,
    debug_float_array,
    debug_vect,
    extended_sys_state,
    gcs_heartbeat,
    global_position_int,
    gps_raw_int,
    heartbeat,
    hil_actuator_controls,
    hil_state_quaternion,
    home_position,
    local_position_ned,
    message,
    message_id,
    message_interval,
    mission_ack,
    mission_clear_all,
    mission_count,
    mission_current,
    mission_item_int,
    mission_item_reached,
    mission_request,
    mission_request_int,
    mission_request_list,
    mission_request_partial_list,
    mission_set_current,
    mission_write_partial_list,
    named_value_float,
    param_request_list,
    param_request_read,
    param_set,
    param_value,
    protocol_version,
    request_message,
    set_message_interval,
    set_mode,
    set_position_target_local_ned,
    setup_signing,
    statustext,
    sys_status,
    timesync,
)
from common.mavlink.modes import (
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_RTL,
    PX4_AUTO_TAKEOFF,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    px4_custom_mode,
    px4_decode_custom_mode,
)
from common.mavlink.tlog import TlogWriter, read_tlog
from common.mavlink.transport import (
    Addr,
    Link,
    MemoryLink,
    TcpLink,
    UdpLink,
    free_tcp_port,
    free_udp_port,
    parse_tcp_url,
)

__all__ = [
    # codec ("mavlink" is the dialect module, for the fuzzers that compare with pymavlink)
    "LinkStats", "MavMessage", "crc_extra", "mavlink", "message_from_fields", "parse_unsigned",
    "signing_timestamp_now",
    # transport and tlog
    "Addr", "Link", "MemoryLink", "TcpLink", "UdpLink", "TlogWriter", "free_tcp_port",
    "free_udp_port",
    "parse_tcp_url",
    "read_tlog",
    # modes
    "PX4_AUTO_LAND", "PX4_AUTO_LOITER", "PX4_AUTO_MISSION", "PX4_AUTO_RTL", "PX4_AUTO_TAKEOFF",
    "PX4_MAIN_AUTO", "PX4_MAIN_OFFBOARD", "PX4_MAIN_POSCTL", "px4_custom_mode",
    "px4_decode_custom_mode",
    # messages
    "INT32_MAX", "TYPE_MASK_POSITION_YAW", "UINT16_MAX", "attitude", "attitude_quaternion",
    "autopilot_version", "battery_status", "command_ack", "command_int", "command_long",
    "debug_float_array", "debug_vect", "extended_sys_state", "gcs_heartbeat",
    "global_position_int", "gps_raw_int", "heartbeat", "hil_actuator_controls",
    "hil_state_quaternion", "home_position", "local_position_ned", "message", "message_id",
    "message_interval", "mission_ack", "mission_clear_all", "mission_count", "mission_current",
    "mission_item_int", "mission_item_reached", "mission_request", "mission_request_int",
    "mission_request_list", "mission_request_partial_list", "mission_set_current",
    "mission_write_partial_list", "named_value_float", "param_request_list",
    "param_request_read", "param_set", "param_value", "protocol_version", "request_message",
    "set_message_interval",
    "set_mode", "set_position_target_local_ned", "setup_signing", "statustext", "sys_status",
    "timesync",
]

_EXPORT_PREFIXES = (
    "MAV_CMD_", "MAV_RESULT_", "MAV_MISSION_", "MAV_MODE_FLAG_", "MAV_STATE_", "MAV_TYPE_",
    "MAV_AUTOPILOT_", "MAV_PARAM_TYPE_", "MAV_FRAME_", "MAV_PROTOCOL_CAPABILITY_",
    "MAV_LANDED_STATE_", "MAV_SEVERITY_", "MAV_SYS_STATUS_", "MAVLINK_MSG_ID_",
    "POSITION_TARGET_TYPEMASK_", "MAV_COMP_ID_", "MAV_VTOL_STATE_", "GPS_FIX_TYPE_",
    "MAV_BATTERY_", "ESTIMATOR_", "MAV_STANDARD_MODE_", "MAV_MODE_PROPERTY_", "MISSION_STATE_",
)


def __getattr__(name: str) -> Any:
    """Re-export MAVLink enum values by name (only the families the project uses)."""
    if name.startswith(_EXPORT_PREFIXES) and hasattr(mavlink, name):
        return getattr(mavlink, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
