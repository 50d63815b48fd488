"""The MAVLink seam: the only module of the project that imports pymavlink.

Dialect: ``pymavlink.dialects.v20.common`` (MAVLink 2), chosen explicitly; no ``mavutil``.
A :class:`Link` sends and receives message objects; :class:`UdpLink` is the real transport
(non-blocking UDP on loopback), :class:`MemoryLink` an in-memory twin that still packs and
parses real bytes so unit tests exercise the wire format. Factories below build every
message the project sends, so no other module needs pymavlink; the MAVLink enums are
re-exported by name (``from common.mavlink import MAV_CMD_NAV_TAKEOFF``). Received messages
are pymavlink objects: read fields as attributes, ``msg.get_type()`` for the name and
``msg.get_srcSystem()``/``get_srcComponent()`` for the sender.
"""

from __future__ import annotations

import collections
import errno
import ipaddress
import logging
import math
import os
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeAlias

from pymavlink.dialects.v20 import common as mavlink

log = logging.getLogger(__name__)

MavMessage: TypeAlias = Any
"""A pymavlink message object (``mavlink.MAVLink_message``); typed Any because every message
type carries its own fields as dynamic attributes."""
Addr = tuple[str, int] | str
"""A peer address: (host, port) for UDP, a link name for MemoryLink."""

_EXPORT_PREFIXES = (
    "MAV_CMD_", "MAV_RESULT_", "MAV_MISSION_", "MAV_MODE_FLAG_", "MAV_STATE_", "MAV_TYPE_",
    "MAV_AUTOPILOT_", "MAV_PARAM_TYPE_", "MAV_FRAME_", "MAV_PROTOCOL_CAPABILITY_",
    "MAV_LANDED_STATE_", "MAV_SEVERITY_", "MAV_SYS_STATUS_", "MAVLINK_MSG_ID_",
    "POSITION_TARGET_TYPEMASK_", "MAV_COMP_ID_", "MAV_VTOL_STATE_", "GPS_FIX_TYPE_",
    "MAV_BATTERY_",
)


def __getattr__(name: str) -> Any:
    """Re-export MAVLink enum values by name (only the families the project uses)."""
    if name.startswith(_EXPORT_PREFIXES) and hasattr(mavlink, name):
        return getattr(mavlink, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


UINT16_MAX = 0xFFFF
INT32_MAX = 0x7FFFFFFF

# --- PX4 custom mode (DESIGN section 9): the table is common.mavlink.modes ------------------

from common.mavlink.modes import (  # noqa: E402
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

# --- links ---------------------------------------------------------------------------------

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


class Link(Protocol):
    """What protocol code needs from a transport."""

    src_system: int
    src_component: int

    def send(self, msg: MavMessage) -> None: ...

    def recv(self, timeout_s: float) -> list[tuple[MavMessage, Addr]]: ...

    def close(self) -> None: ...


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
# because pymavlink's generic framing costs several times the numbers' own work there.
_FAST_TYPES = ("HIL_STATE_QUATERNION", "LOCAL_POSITION_NED", "DEBUG_FLOAT_ARRAY",
               "HIL_ACTUATOR_CONTROLS")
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


class _Codec:
    """One pymavlink packer/parser; every failure is counted, none escapes.

    Unsigned MAVLink 2 packets of the per-tick types (``_FAST_TYPES``) take a fast path that
    produces and accepts the same bytes as pymavlink (tests/test_link.py compares them); a
    datagram holding anything else, or anything the fast path does not accept, goes through
    pymavlink whole, so garbage is handled and counted in one place.
    """

    def __init__(self, sysid: int, compid: int, stats: LinkStats) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True  # garbage becomes BAD_DATA instead of an exception
        self.stats = stats
        self._lock = threading.Lock()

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

    def _fast_parse(self, data: bytes) -> list[MavMessage] | None:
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

    def parse_datagram(self, data: bytes) -> list[MavMessage]:
        """Parse one datagram; a packet never spans datagrams, so leftovers are garbage."""
        fast = self._fast_parse(data) if self._fast() else None
        if fast is not None:
            self.stats.packets_in += len(fast)
            self.stats.bytes_in += len(data)
            return fast
        out: list[MavMessage] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises several types on hostile bytes
            self.stats.bad_packets += 1
            log.debug("unparseable datagram (%d bytes): %s", len(data), exc)
            msgs = []
        for m in msgs:
            if isinstance(m, (mavlink.MAVLink_bad_data, mavlink.MAVLink_unknown)):
                # garbage, CRC failures and ids this dialect does not know
                self.stats.bad_packets += 1
            else:
                out.append(m)
        if self.mav.buf_len() > 0:
            self.stats.bad_packets += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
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


def _check_loopback(addr: tuple[str, int]) -> tuple[str, int]:
    host, port = addr
    if (host, port) in _LOOPBACK_OK:
        return (host, port)
    try:
        ok = ipaddress.ip_address(host) in ipaddress.ip_network("127.0.0.0/8")
    except ValueError:
        ok = False
    if not ok:
        from common.errors import LinkError
        raise LinkError(f"address {host}:{port} refused: only 127.0.0.0/8 (loopback) is allowed")
    if not (0 <= int(port) <= 65535):
        from common.errors import LinkError
        raise LinkError(f"port {port} out of range 0..65535")
    if len(_LOOPBACK_OK) < 4096:  # checked once per address: parsing costs more than a send
        _LOOPBACK_OK.add((host, int(port)))
    return (host, int(port))


_LOOPBACK_OK: set[tuple[str, int]] = set()


class UdpLink:
    """MAVLink over a non-blocking UDP socket bound on loopback.

    Sends to a fixed ``remote`` (if any) plus every peer that has sent a valid packet to
    us (up to ``max_peers``, oldest forgotten first), which is how a listen port answers
    clients. ``port`` is the bound port (bind port 0 picks a free one).
    """

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0),
                 remote: tuple[str, int] | None = None, sysid: int = 255, compid: int = 190,
                 tlog: TlogWriter | None = None, max_peers: int = 16) -> None:
        self.stats = LinkStats()
        self.src_system = sysid
        self.src_component = compid
        self._codec = _Codec(sysid, compid, self.stats)
        self.remote = _check_loopback(remote) if remote is not None else None
        self.peers: collections.OrderedDict[tuple[str, int], float] = collections.OrderedDict()
        self.max_peers = max_peers
        self.tlog = tlog
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(_check_loopback(bind))
        except Exception:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]

    def pack(self, msg: MavMessage) -> bytes:
        """The wire bytes of ``msg`` from this link's identity (for logs), without sending."""
        return self._codec.pack(msg)

    def fileno(self) -> int:
        return self._sock.fileno()

    def enable_signing(self, key: bytes, link_id: int = 0,
                       allow_unsigned: Callable[[int], bool] | None = None) -> None:
        """Sign outgoing packets; drop (and count) incoming ones without a valid signature
        unless ``allow_unsigned(msg_id)`` says that message may come unsigned."""
        self._codec.enable_signing(key, link_id, allow_unsigned)

    def disable_signing(self) -> None:
        """Stop signing and accept unsigned packets again."""
        self._codec.disable_signing()

    @property
    def signing_timestamp(self) -> int:
        """The signing timestamp (10 us since 2015) the next signed packet will carry."""
        return int(self._codec.mav.signing.timestamp)

    @signing_timestamp.setter
    def signing_timestamp(self, value: int) -> None:
        s = self._codec.mav.signing
        s.timestamp = max(int(s.timestamp), int(value))

    def signing_counts(self) -> dict[str, int]:
        """Incoming packets by signature: good, bad (wrong key or replayed), unsigned."""
        s = self._codec.mav.signing
        return {"good": int(s.goodsig_count), "bad": int(s.badsig_count),
                "unsigned": int(s.unsigned_count), "rejected": int(s.reject_count)}

    def _sendto(self, buf: bytes, addr: tuple[str, int]) -> None:
        try:
            self._sock.sendto(buf, addr)
            self.stats.packets_out += 1
            self.stats.bytes_out += len(buf)
        except OSError as exc:  # e.g. ECONNREFUSED from an earlier ICMP unreachable
            self.stats.send_errors += 1
            log.debug("send to %s failed: %s", addr, exc)

    def send(self, msg: MavMessage) -> None:
        """Send to the remote and every known peer."""
        self._send_all(lambda: self._codec.pack(msg))

    def pack_fields(self, name: str, flat: tuple[Any, ...]) -> bytes:
        """See :meth:`_Codec.pack_fields`."""
        return self._codec.pack_fields(name, flat)

    def send_packets(self, buf: bytes) -> None:
        """Send packed packets (one datagram) to the remote and every known peer."""
        self._send_all(lambda: buf)

    def _send_all(self, packed: Callable[[], bytes]) -> None:
        """One datagram to the remote and every known peer; packed only if someone is
        there (a message nobody gets does not use up a sequence number)."""
        targets = list(self.peers)
        if self.remote is not None and self.remote not in self.peers:
            targets.insert(0, self.remote)
        if not targets:
            self.stats.dropped_no_peer += 1
            return
        buf = packed()
        if self.tlog is not None:
            self.tlog.write_packet(buf)
        for addr in targets:
            self._sendto(buf, addr)

    def send_packets_to(self, buf: bytes, addr: tuple[str, int]) -> None:
        """Send packed packets (one datagram) to one loopback address."""
        self._sendto(buf, _check_loopback(addr))

    def send_many_to(self, msgs: Sequence[MavMessage], addr: tuple[str, int]) -> None:
        """Several messages in one datagram (one wake-up of the receiver, not several)."""
        self._sendto(b"".join(self._codec.pack(m) for m in msgs), _check_loopback(addr))

    def send_to(self, msg: MavMessage, addr: Addr) -> None:
        """Send to one loopback address only."""
        if not isinstance(addr, tuple):
            from common.errors import LinkError
            raise LinkError(f"UdpLink cannot send to {addr!r}: not a (host, port) address")
        buf = self._codec.pack(msg)
        if self.tlog is not None:
            self.tlog.write_packet(buf)
        self._sendto(buf, _check_loopback(addr))

    def _drain(self, limit: int = 0) -> list[tuple[MavMessage, Addr]]:
        """Read what is waiting: every datagram, or at most ``limit`` of them (a caller that
        knows one is there saves the read that would find none)."""
        out: list[tuple[MavMessage, Addr]] = []
        n = 0
        while not limit or n < limit:
            n += 1
            try:
                data, addr = self._sock.recvfrom(65535)
            except BlockingIOError:
                return out
            except OSError as exc:  # ICMP errors surface here on Linux; keep reading
                self.stats.socket_errors += 1
                log.debug("recvfrom: %s", exc)
                continue
            msgs = self._codec.parse_datagram(data)
            if msgs:
                self._remember(addr)
            for m in msgs:
                if self.tlog is not None:
                    self.tlog.write_packet(bytes(m.get_msgbuf()))
                out.append((m, addr))
        return out

    def _remember(self, addr: tuple[str, int]) -> None:
        self.peers[addr] = time.monotonic()
        self.peers.move_to_end(addr)
        while len(self.peers) > self.max_peers:
            self.peers.popitem(last=False)

    def recv(self, timeout_s: float, limit: int = 0,
             spin_s: float = 0.0) -> list[tuple[MavMessage, Addr]]:
        """Every message that arrives within ``timeout_s`` (returns as soon as any has);
        ``limit`` > 0: from at most that many datagrams (the rest wait for the next call).
        A lockstep loop that gets one datagram a tick asks for one: a read that finds
        nothing costs a system call and an exception (BlockingIOError).

        ``spin_s`` > 0: first poll the socket without sleeping for up to that long (of
        ``timeout_s``), then wait in ``select``. A lockstep peer on its own CPU answers in
        tens of microseconds; a process that never sleeps keeps its caches and is not
        woken across CPUs (bench/RESULTS.md)."""
        if not (math.isfinite(timeout_s) and math.isfinite(spin_s)):
            raise ValueError(f"recv: timeout {timeout_s!r} s, spin {spin_s!r} s: not finite")
        if timeout_s <= 0:
            return self._drain(limit)
        now = time.monotonic()
        deadline = now + timeout_s
        if spin_s > 0:
            spin_until = now + min(spin_s, timeout_s)
            while True:
                out = self._drain(limit)
                if out:
                    return out
                if time.monotonic() >= spin_until:
                    break
            if spin_until >= deadline:
                return []  # polled the whole timeout
        while True:
            # Wait first, then read: the read then finds something.
            select.select([self._sock], [], [], max(0.0, deadline - time.monotonic()))
            out = self._drain(limit)
            if out or time.monotonic() >= deadline:
                return out

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MemoryLink:
    """An in-memory link for tests: packs to bytes, delivers to connected peers, parses.

    ``send_filter(msg) -> bool`` (False drops the message) injects losses. Thread-safe
    enough for one reader thread per link.
    """

    def __init__(self, sysid: int, compid: int, name: str | None = None) -> None:
        self.stats = LinkStats()
        self.src_system = sysid
        self.src_component = compid
        self.name = name or f"mem:{sysid}:{compid}:{id(self):x}"
        self._codec = _Codec(sysid, compid, self.stats)
        self._inbox: collections.deque[tuple[bytes, str]] = collections.deque()
        self._cond = threading.Condition()
        self.peers: list[MemoryLink] = []
        self.send_filter: Callable[[MavMessage], bool] | None = None
        self.closed = False

    @classmethod
    def pair(cls, sysid_a: int, compid_a: int, sysid_b: int,
             compid_b: int) -> tuple[MemoryLink, MemoryLink]:
        a, b = cls(sysid_a, compid_a), cls(sysid_b, compid_b)
        a.connect(b)
        return a, b

    def connect(self, other: MemoryLink) -> None:
        """Link both ways (a vehicle link may have several clients)."""
        self.peers.append(other)
        other.peers.append(self)

    def inject(self, data: bytes, addr: str = "mem:hostile") -> None:
        """Deliver raw bytes as if a peer had sent them (for hostile-input tests)."""
        with self._cond:
            self._inbox.append((bytes(data), addr))
            self._cond.notify_all()

    def _emit(self, msg: MavMessage, targets: Sequence[MemoryLink]) -> None:
        if self.send_filter is not None and not self.send_filter(msg):
            self.stats.dropped_by_filter += 1
            return
        if not targets:
            self.stats.dropped_no_peer += 1
            return
        buf = self._codec.pack(msg)
        for peer in targets:
            peer.inject(buf, self.name)
            self.stats.packets_out += 1
            self.stats.bytes_out += len(buf)

    def send(self, msg: MavMessage) -> None:
        self._emit(msg, self.peers)

    def send_to(self, msg: MavMessage, addr: Addr) -> None:
        """To the peer called ``addr``; to every peer when none is (an address this link
        has not met, as the FC's MultiLink does)."""
        named = [p for p in self.peers if p.name == addr]
        self._emit(msg, named or self.peers)

    def recv(self, timeout_s: float) -> list[tuple[MavMessage, Addr]]:
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._inbox:
                left = deadline - time.monotonic()
                if left <= 0:
                    return []
                self._cond.wait(left)
            items = list(self._inbox)
            self._inbox.clear()
        return [(m, addr) for data, addr in items for m in self._codec.parse_datagram(data)]

    def close(self) -> None:
        self.closed = True


# --- telemetry logs (.tlog) ----------------------------------------------------------------

class TlogWriter:
    """Append MAVLink packets in pymavlink's .tlog layout: 8-byte big-endian Unix time in us,
    then the raw packet.

    The caller's thread only queues: :meth:`write_packet` appends to a bounded in-memory
    list under a lock and returns (no I/O, never blocks on the disk). A writer thread takes
    the whole list every ``drain_interval_s``, writes it with one ``write`` and flushes and
    fsyncs at most every ``flush_interval_s`` (and on close). A killed process loses what was
    queued (at most ``drain_interval_s``); a machine that loses power, at most
    ``flush_interval_s`` + ``drain_interval_s``.

    A slow disk: when ``max_queued`` records are waiting, new ones are dropped and counted
    (``dropped``). A failing disk (ENOSPC, EIO, ... on open, write or fsync): the first
    ``OSError`` is kept in ``error``, logging stops, and every record not written from then
    on counts in ``dropped``; nothing is raised to the caller. ``close`` drains and joins the
    writer with a deadline. ``open_fn(path)`` opens the file (a seam for tests: a file whose
    writes are slow); it must return an unbuffered binary file (``write`` returns the count).
    """

    def __init__(self, path: str | os.PathLike[str], flush_interval_s: float = 1.0,
                 max_queued: int = 65_536, drain_interval_s: float = 0.02,
                 open_fn: Callable[[Path], Any] | None = None) -> None:
        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self.drain_interval_s = drain_interval_s
        self.max_queued = max_queued
        self._lock = threading.Lock()
        self._queue: list[bytes] = []
        self._closed = False
        self._stop = threading.Event()
        self.packets = 0  # written to the file
        self.dropped = 0  # not written: queue full, or after a disk error
        self.write_errors = 0
        self.error: OSError | None = None
        self.last_drop_s = -math.inf  # monotonic time of the last drop
        self._pack = struct.Struct(">Q").pack
        self._f: Any = None
        try:
            # Unbuffered: the thread batches, so each drain is one write(2) and a kill
            # loses nothing already handed to the kernel.
            self._f = open_fn(self.path) if open_fn is not None else \
                open(self.path, "ab", buffering=0)  # noqa: SIM115 (closed by the thread)
        except OSError as exc:
            self._fail(exc, 0)
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    # --- the caller's side ---------------------------------------------------------------

    def write_packet(self, buf: bytes, t_us: int | None = None) -> None:
        """Queue one packet; ``t_us`` defaults to the wall clock (what tlog readers expect).

        Never blocks on the disk and never raises for a disk problem."""
        rec = self._pack(int(time.time() * 1e6) if t_us is None else int(t_us)) + bytes(buf)
        with self._lock:
            if len(self._queue) < self.max_queued and self.error is None:
                if not self._closed:
                    self._queue.append(rec)
                return
            self.dropped += 1
            self.last_drop_s = time.monotonic()

    def write_packets(self, bufs: Sequence[bytes | bytearray], t_us: int) -> None:
        """Queue several packets with one time stamp (one lock for a control tick's)."""
        stamp = self._pack(int(t_us))
        with self._lock:
            if len(self._queue) + len(bufs) <= self.max_queued and self.error is None:
                if not self._closed:
                    self._queue.extend([stamp + bytes(b) for b in bufs])
                return
            self.dropped += len(bufs)
            self.last_drop_s = time.monotonic()

    def write(self, msg: MavMessage, t_us: int | None = None) -> None:
        """Record a message that has been packed or received (it carries its bytes)."""
        self.write_packet(bytes(msg.get_msgbuf()), t_us)

    @property
    def queued(self) -> int:
        """Records waiting for the writer thread."""
        return len(self._queue)

    def healthy(self, within_s: float = 5.0) -> bool:
        """No disk error, and no record dropped in the last ``within_s`` seconds."""
        return self.error is None and time.monotonic() - self.last_drop_s > within_s

    # --- the writer thread ---------------------------------------------------------------

    def _fail(self, exc: OSError, lost: int) -> None:
        with self._lock:
            self.write_errors += 1
            self.dropped += lost + len(self._queue)
            self._queue = []
            if self.error is None:
                self.error = exc
            self.last_drop_s = time.monotonic()
        log.error("%s: logging stopped: %s", self.path, exc)

    def _take(self) -> list[bytes]:
        with self._lock:
            batch, self._queue = self._queue, []
        return batch

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if n is None or n <= 0:  # a raw file never returns 0 for a regular file
                raise OSError(errno.EIO, "short write")
            view = view[n:]

    def _drain(self, sync: bool) -> None:
        batch = self._take()
        if self._f is None or self.error is not None:
            return
        try:
            if batch:
                self._write_all(b"".join(batch))
                self.packets += len(batch)
                batch = []
            if sync:
                os.fsync(self._f.fileno())
        except OSError as exc:
            if exc.errno == errno.EINVAL and not batch:
                return  # fsync on something that cannot sync (a pipe, /dev/...): not an error
            self._fail(exc, len(batch))

    def _run(self) -> None:
        last_sync = time.monotonic()
        try:
            while not self._stop.wait(self.drain_interval_s):
                now = time.monotonic()
                sync = now - last_sync >= self.flush_interval_s
                self._drain(sync)
                if sync:
                    last_sync = now
            self._drain(True)
        finally:
            if self._f is not None:
                try:
                    self._f.close()
                except OSError as exc:
                    self._fail(exc, 0)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop taking records, write what is queued, fsync and close; waits at most
        ``timeout_s`` for a slow disk (then the thread is left to finish on its own)."""
        with self._lock:
            self._closed = True
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                log.error("%s: writer still busy after %.1f s; %d records left queued",
                          self.path, timeout_s, len(self._queue))

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _packet_length(head: bytes) -> int | None:
    """Total length of the packet starting with ``head`` (>= 3 bytes), None if no packet."""
    if head[0] == mavlink.PROTOCOL_MARKER_V2:
        signed = head[2] & mavlink.MAVLINK_IFLAG_SIGNED
        return int(mavlink.HEADER_LEN_V2 + head[1] + 2
                   + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0))
    if head[0] == mavlink.PROTOCOL_MARKER_V1:
        return int(mavlink.HEADER_LEN_V1 + head[1] + 2)
    return None


def read_tlog(path: str | os.PathLike[str]) -> Iterator[tuple[int, MavMessage]]:
    """Yield (t_us, message) from a .tlog; stops (with a warning) at a truncated or corrupt
    record, skips packets that fail their CRC."""
    data = Path(path).read_bytes()
    stats = LinkStats()
    codec = _Codec(255, 0, stats)
    i = 0
    while i + 8 + 3 <= len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        n = _packet_length(data[i + 8:i + 11])
        if n is None or i + 8 + n > len(data):
            log.warning("%s: corrupt or truncated record at byte %d; stopping", path, i)
            return
        for m in codec.parse_datagram(data[i + 8:i + 8 + n]):
            yield t_us, m
        i += 8 + n
    if stats.bad_packets:
        log.warning("%s: %d bad packets skipped", path, stats.bad_packets)


# --- message factories ---------------------------------------------------------------------

def message_id(name: str) -> int:
    """MAVLink message id of a message name such as 'HOME_POSITION'."""
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}"))


def message(msg_name: str, /, **fields: Any) -> MavMessage:
    """Build any message by name; omitted fields are zero (arrays zero-filled, strings empty).

    Strings for char fields are ASCII-encoded and must fit; unknown field names raise.
    """
    cls = getattr(mavlink, f"MAVLink_{msg_name.lower()}_message", None)
    if cls is None:
        raise ValueError(f"no MAVLink message called {msg_name!r} in the common dialect")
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
