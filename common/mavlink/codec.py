"""The MAVLink codec: the dialect, packing and parsing, the per-tick fast path, signing.

Dialect: pymavlink's ``development`` (MAVLink 2 ``common`` and the standard modes), chosen
once, explicitly, in :mod:`.dialect`; no ``mavutil``. The other modules of ``common.mavlink``
take the dialect from here.

The per-tick plant <-> FC messages (``_FAST_TYPES``, common.hil) are packed and parsed by
precompiled structs instead of pymavlink's generic framing; the bytes are pymavlink's
exactly (tests/protocol/test_link.py compares them). This is the lockstep critical path:
keep it free of extra calls and attribute lookups per packet.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias, TypeVar

from common.mavlink.dialect import mavlink

# The package's one logger: callers silence the MAVLink half by this name.
log = logging.getLogger("common.mavlink")

__all__ = ["Codec", "LinkStats", "MavMessage", "crc_extra", "mavlink", "message_from_fields",
           "signing_timestamp_now"]

T = TypeVar("T")

MavMessage: TypeAlias = Any
"""A pymavlink message object (``mavlink.MAVLink_message``); typed Any because every message
type carries its own fields as dynamic attributes."""


@dataclass(slots=True)
class LinkStats:
    """Counters of a link; ``bad_packets`` counts garbage, CRC errors and rejected signatures."""

    packets_in: int = 0
    packets_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_packets: int = 0
    send_errors: int = 0
    dropped_no_peer: int = 0
    dropped_by_filter: int = 0
    socket_errors: int = 0



def signing_timestamp_now() -> int:
    """MAVLink 2 signing timestamp: 10 us units since 2015-01-01 (wall clock, by the spec)."""
    return int((time.time() - 1420070400.0) * 1e5)


def _as_bytes(v: Any) -> Any:
    return v.encode() if isinstance(v, str) else v


class _FastLayout:
    """What the fast path needs of one message type, read once from pymavlink's class:
    two small functions generated from its field layout, one giving the flat values in wire
    order (what its struct packs), one building the message from the unpacked tuple (what
    pymavlink's decode does: arrays as lists, strings with their NULs stripped)."""

    __slots__ = ("cls", "msgid", "crc_extra", "unpacker", "values", "build")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msgid = int(cls.id)
        self.crc_extra = bytes((int(cls.crc_extra),))  # fed to the CRC after the payload
        self.unpacker = cls.unpacker
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        wire, where, at = [], {}, 0
        for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
            if types[name] == "char":  # one struct item ("10s"); pymavlink packs the raw bytes
                wire.append(f"_as_bytes(getattr(m, '_{name}_raw', m.{name}))")
                where[name] = f"flat[{at}].rstrip(b'\\0')"
                at += 1
            elif n:
                wire.append(f"*m.{name}[:{n}]")
                where[name] = f"list(flat[{at}:{at + n}])"
                at += n
            else:
                wire.append(f"m.{name}")
                where[name] = f"flat[{at}]"
                at += 1
        ctor = ", ".join(where[f] for f in cls.fieldnames)
        code = (f"def values(m):\n    return ({', '.join(wire)},)\n"
                f"def build(flat):\n    return cls({ctor})\n")
        env: dict[str, Any] = {"cls": cls, "_as_bytes": _as_bytes}
        exec(compile(code, f"<fast layout {cls.msgname}>", "exec"), env)  # noqa: S102
        self.values = env["values"]
        self.build = env["build"]


# The per-tick plant <-> FC messages (common.hil): packed and parsed by precompiled structs,
# because pymavlink's generic framing costs more than the numbers' own work there.
_FAST_TYPES = ("HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "DEBUG_FLOAT_ARRAY",
               "HIL_ACTUATOR_CONTROLS", "HIL_SENSOR", "HIL_GPS")
_FAST_BY_NAME = {name: _FastLayout(mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")])
                 for name in _FAST_TYPES}
_FAST_BY_ID = {lay.msgid: lay for lay in _FAST_BY_NAME.values()}
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _crc16_pymavlink(buf: bytes, crc: int) -> int:
    c = mavlink.x25crc()
    c.crc = crc
    c.accumulate(buf)
    return int(c.crc)


# CRC-16/MCRF4XX: fastcrc's C function where pymavlink found it, else pymavlink's own.
_CRC16: Callable[[bytes, int], int] = getattr(mavlink, "mcrf4xx", None) or _crc16_pymavlink


def crc_extra(msg_id: int) -> int | None:
    """The CRC_EXTRA byte of a message id of the dialect, None if it does not know it."""
    cls = mavlink.mavlink_map.get(msg_id)
    return None if cls is None else int(cls.crc_extra)


def message_from_fields(name: str, flat: Sequence[Any]) -> MavMessage:
    """A per-tick message (``_FAST_TYPES``) from its field values in wire order, flattened
    (the inverse of what :meth:`UdpLink.pack_fields` packs)."""
    return _FAST_BY_NAME[name].build(flat)


def _fast_parse(data: bytes) -> list[MavMessage] | None:
    """The messages of a datagram of unsigned per-tick packets; None for anything else
    (pymavlink then parses the datagram)."""
    out: list[MavMessage] = []
    at, end = 0, len(data)
    while at < end:
        if end - at < 12 or data[at] != 253 or data[at + 2] != 0:
            return None
        plen = data[at + 1]
        msgid = data[at + 7] | (data[at + 8] << 8) | (data[at + 9] << 16)
        lay = _FAST_BY_ID.get(msgid)
        stop = at + 10 + plen + 2
        if lay is None or stop > end:
            return None
        crc = _CRC16(lay.crc_extra, _CRC16(data[at + 1:stop - 2], 0xFFFF))
        if crc != data[stop - 2] | (data[stop - 1] << 8):
            return None
        payload = data[at + 10:stop - 2]
        size = lay.unpacker.size
        if plen > size:
            return None
        m = lay.build(lay.unpacker.unpack(payload + bytes(size - plen)))
        m._msgbuf = bytearray(data[at:stop])
        m._payload = payload
        m._crc = crc
        m._header = mavlink.MAVLink_header(msgid, 0, data[at + 3], plen, data[at + 4],
                                           data[at + 5], data[at + 6])
        out.append(m)
        at = stop
    return out


def parse_unsigned(data: bytes) -> list[MavMessage]:
    """The messages of a datagram of unsigned per-tick packets, as the codec's fast path
    parses them; [] for any other datagram."""
    return _fast_parse(data) or []


class Codec:
    """One pymavlink packer/parser; every failure is counted, none escapes.

    Unsigned MAVLink 2 packets of the per-tick types (``_FAST_TYPES``) take a fast path that
    produces and accepts the same bytes as pymavlink (tests/protocol/test_link.py compares them); a
    datagram holding anything else, or anything the fast path does not accept, goes through
    pymavlink whole, so garbage is handled and counted in one place.
    """

    def __init__(self, sysid: int, compid: int, stats: LinkStats) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True  # garbage becomes BAD_DATA instead of an exception
        self.stats = stats
        self._lock = threading.Lock()
        # A receiver's decoder of whole datagrams (common.hil.StepDecoder): what it returns
        # (not None) stands for the datagram's messages; unsigned links only.
        self.step_decoder: Callable[[bytes], Any] | None = None

    def _fast(self) -> bool:
        return self.mav.signing.secret_key is None

    def pack(self, msg: MavMessage) -> bytes:
        lay = _FAST_BY_NAME.get(msg.get_type())
        with self._lock:
            if lay is not None and self._fast():
                buf = self._fast_pack(msg, lay)
            else:
                buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def pack_fields(self, name: str, flat: tuple[Any, ...]) -> bytes:
        """The packet of a per-tick message (``_FAST_TYPES``) from its field values in wire
        order, flattened as its struct packs them: no message object is built (the plant's
        state step). The same bytes as packing the message; signed links build it."""
        lay = _FAST_BY_NAME[name]
        with self._lock:
            if self._fast():
                buf = self._frame(lay, lay.unpacker.pack(*flat))
            else:
                buf = lay.build(flat).pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def pack_compiled(self, frame: Callable[[int, int, int], tuple[bytes, int] | None]
                      ) -> bytes | None:
        """Packets a compiled kernel frames itself (common.mavlink.compiled):
        ``frame(seq, sysid, compid)`` gives their bytes and how many they are, from sequence
        number ``seq`` on, or None where the kernel declines. None also on a signed link:
        the caller then packs by :meth:`pack_fields`."""
        return self.framed_by(frame)

    def framed_by(self, run: Callable[[int, int, int], tuple[T, int] | None]) -> T | None:
        """What a compiled kernel that frames packets itself gives: ``run(seq, sysid,
        compid)`` frames from sequence number ``seq`` on and gives its result and how many
        packets it framed (the sequence moves on by that many), or None. None, not run, on a
        signed link."""
        with self._lock:
            if not self._fast():
                return None
            mav = self.mav
            got = run(mav.seq, mav.srcSystem, mav.srcComponent)
            if got is None:
                return None
            result, n = got
            mav.seq = (mav.seq + n) % 256
        return result

    def _frame(self, lay: _FastLayout, payload: bytes) -> bytes:
        payload = payload.rstrip(b"\0") or b"\0"
        mav = self.mav
        body = _HEADER_V2.pack(253, len(payload), 0, 0, mav.seq, mav.srcSystem,
                               mav.srcComponent, lay.msgid & 0xFFFF, lay.msgid >> 16) + payload
        return body + _CRC.pack(_CRC16(lay.crc_extra, _CRC16(body[1:], 0xFFFF)))

    def _fast_pack(self, msg: MavMessage, lay: _FastLayout) -> bytes:
        """pymavlink's MAVLink 2 framing of ``msg``, byte for byte (trailing zeros of the
        payload trimmed, CRC with crc_extra), and the same ``_msgbuf`` left on the message."""
        buf = self._frame(lay, lay.unpacker.pack(*lay.values(msg)))
        msg._msgbuf = bytearray(buf)
        msg._crc = buf[-2] | (buf[-1] << 8)
        return buf

    def parse_datagram(self, data: bytes) -> list[MavMessage]:
        """Parse one datagram; a packet never spans datagrams, so leftovers are garbage."""
        if self._fast() and self.step_decoder is not None:
            step = self.step_decoder(data)
            if step is not None:
                self.stats.packets_in += step.count
                self.stats.bytes_in += len(data)
                return [step]
        fast = _fast_parse(data) if self._fast() else None
        if fast is not None:
            self.stats.packets_in += len(fast)
            self.stats.bytes_in += len(data)
            return fast
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises several types on hostile bytes
            self.stats.bad_packets += 1
            log.debug("unparseable datagram (%d bytes): %s", len(data), exc)
            msgs = []
        out = self._good(msgs)
        if self.mav.buf_len() > 0:
            self.stats.bad_packets += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.stats.packets_in += len(out)
        self.stats.bytes_in += len(data)
        return out

    def _good(self, msgs: list[Any]) -> list[MavMessage]:
        """The messages, less garbage, CRC failures and ids this dialect does not know
        (counted)."""
        out: list[MavMessage] = []
        for m in msgs:
            if isinstance(m, (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown)):
                self.stats.bad_packets += 1
            else:
                out.append(m)
        return out

    def parse_stream(self, data: bytes) -> list[MavMessage]:
        """Parse the next bytes of a stream (TCP): a packet may span reads, so what is left
        over waits in pymavlink's buffer for the rest; garbage is counted and skipped."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises several types on hostile bytes
            self.stats.bad_packets += 1
            log.debug("unparseable stream bytes (%d): %s", len(data), exc)
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            msgs = []
        out = self._good(msgs)
        self.stats.packets_in += len(out)
        self.stats.bytes_in += len(data)
        return out

    def enable_signing(self, key: bytes, link_id: int,
                       allow_unsigned: Callable[[int], bool] | None) -> None:
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.link_id = link_id
        s.sign_outgoing = True
        s.timestamp = max(s.timestamp, signing_timestamp_now())
        s.allow_unsigned_callback = (
            None if allow_unsigned is None else (lambda _mav, msg_id: bool(allow_unsigned(msg_id))))

    def disable_signing(self) -> None:
        s = self.mav.signing
        s.secret_key = None
        s.sign_outgoing = False
        s.allow_unsigned_callback = None

