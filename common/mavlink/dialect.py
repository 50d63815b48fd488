"""The dialect, chosen once: pymavlink's ``development`` (MAVLink 2 ``common`` plus the
messages still in development.xml), with PROTOCOL_VERSION added.

Why ``development``: the standard modes protocol (AVAILABLE_MODES, CURRENT_MODE,
AVAILABLE_MODES_MONITOR, MAV_CMD_DO_SET_STANDARD_MODE) that QGroundControl builds its mode
menu from is there in pymavlink 2.4.50, not yet in its ``common``; every ``common`` message is
in it unchanged (development.xml includes common.xml).

Why PROTOCOL_VERSION by hand: QGC asks for it (MAV_CMD_REQUEST_MESSAGE 300) and falls back to
MAVLink 1 for the session when it gets none; pymavlink 2.4.50 generates it in no dialect. The
class below is what mavgen writes for its five fields (minimal.xml), CRC_EXTRA 217 as
mavgen computes it from them (tests/protocol/test_streams.py checks it).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from pymavlink.dialects.v20 import development as mavlink

MSG_ID_PROTOCOL_VERSION = 300


class ProtocolVersionMessage(mavlink.MAVLink_message):  # type: ignore[misc]
    """PROTOCOL_VERSION: the MAVLink versions a component speaks (100 = 1.0, 200 = 2.0) and
    the git hashes of the XML definitions and of the C library it was built from."""

    id = MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                  "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: Sequence[int], library_version_hash: Sequence[int]) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash[:8],
                                     *self.library_version_hash[:8])
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


# Registered as mavgen registers its own, so parsing and the message factories find it.
if MSG_ID_PROTOCOL_VERSION not in mavlink.mavlink_map:
    mavlink.MAVLINK_MSG_ID_PROTOCOL_VERSION = MSG_ID_PROTOCOL_VERSION
    mavlink.MAVLink_protocol_version_message = ProtocolVersionMessage
    mavlink.mavlink_map[MSG_ID_PROTOCOL_VERSION] = ProtocolVersionMessage
    ProtocolVersionMessage.name = "PROTOCOL_VERSION"  # pymavlink's deprecated alias

__all__ = ["MSG_ID_PROTOCOL_VERSION", "ProtocolVersionMessage", "mavlink"]
