"""MAVLink transports: the :class:`Link` seam, :class:`UdpLink` (non-blocking UDP on loopback
only), :class:`MultiLink` (several UdpLinks as one) and :class:`MemoryLink` (an in-memory
twin that still packs and parses real bytes, so unit tests exercise the wire format).
Received messages are pymavlink objects: read fields as attributes, ``msg.get_type()`` for
the name and ``msg.get_srcSystem()`` / ``get_srcComponent()`` for the sender.
"""

from __future__ import annotations

import collections
import ipaddress
import logging
import math
import random
import select
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from common.errors import LinkError
from common.mavlink.codec import Codec, LinkStats, MavMessage, T
from common.mavlink.tlog import TlogWriter

log = logging.getLogger("common.mavlink")  # one logger for the package (codec.py)

Addr = tuple[str, int] | str
"""A peer address: (host, port) for UDP, a link name for MemoryLink."""


class Link(Protocol):
    """What protocol code needs from a transport."""

    src_system: int
    src_component: int

    def send(self, msg: MavMessage) -> None:
        """To every peer."""

    def send_to(self, msg: MavMessage, addr: Addr) -> None:
        """To the peer at ``addr`` only (a reply: two clients may share MAVLink ids)."""

    def recv(self, timeout_s: float) -> list[tuple[MavMessage, Addr]]:
        """What has arrived, waiting up to ``timeout_s`` for something if nothing has."""

    def close(self) -> None: ...


def _check_loopback(addr: tuple[str, int]) -> tuple[str, int]:
    host, port = addr
    if (host, port) in _LOOPBACK_OK:
        return (host, port)
    try:
        ok = ipaddress.ip_address(host) in ipaddress.ip_network("127.0.0.0/8")
    except ValueError:
        ok = False
    if not ok:
        raise LinkError(f"address {host}:{port} refused: only 127.0.0.0/8 (loopback) is allowed")
    if not (0 <= int(port) <= 65535):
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
        self._codec = Codec(sysid, compid, self.stats)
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

    def pack_compiled(self, frame: Callable[[int, int, int], tuple[bytes, int] | None]
                      ) -> bytes | None:
        """See :meth:`Codec.pack_compiled`."""
        return self._codec.pack_compiled(frame)

    def framed_by(self, run: Callable[[int, int, int], tuple[T, int] | None]) -> T | None:
        """See :meth:`Codec.framed_by`."""
        return self._codec.framed_by(run)

    def decode_datagrams_with(self, decoder: Callable[[bytes], Any]) -> None:
        """Give each datagram to ``decoder`` first (common.hil.StepDecoder): what it returns
        (not None) is received instead of the datagram's messages. Not on a logged link:
        its log keeps packets."""
        if self.tlog is not None:
            raise ValueError("decode_datagrams_with: the link keeps a tlog of its packets")
        self._codec.step_decoder = decoder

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
            self._take(data, addr, out)
        return out

    def checked_address(self, addr: tuple[str, int]) -> tuple[str, int]:
        """``addr`` if this link may send to it (loopback only), else LinkError."""
        return _check_loopback(addr)

    def count_burst(self, datagrams_in: int, bytes_in: int, datagrams_out: int, bytes_out: int,
                    send_errors: int, peer: tuple[str, int]) -> None:
        """What a compiled loop did on this link's socket (sim_plant.burst): the counters as
        :meth:`recv` and :meth:`send_packets_to` would have left them, one packet a
        datagram, ``peer`` heard from if it sent any."""
        st = self.stats
        st.packets_in += datagrams_in
        st.bytes_in += bytes_in
        st.packets_out += datagrams_out
        st.bytes_out += bytes_out
        st.send_errors += send_errors
        if datagrams_in:
            self.last_source = peer
            self._remember(peer)

    def take_datagram(self, data: bytes, addr: tuple[str, int]) -> list[tuple[MavMessage, Addr]]:
        """The messages of one datagram read from the socket, taken as :meth:`recv` takes
        them (a compiled loop that read it hands it over here: sim_plant.burst)."""
        out: list[tuple[MavMessage, Addr]] = []
        self._take(data, addr, out)
        return out

    def _take(self, data: bytes, addr: tuple[str, int], out: list[tuple[MavMessage, Addr]]
              ) -> None:
        self.last_source = addr  # judged by the signing policy, which names it
        msgs = self._codec.parse_datagram(data)
        if msgs:
            self._remember(addr)
        for m in msgs:
            if self.tlog is not None:
                self.tlog.write_packet(bytes(m.get_msgbuf()))
            out.append((m, addr))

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
        ``timeout_s``), then wait in ``select``. A lockstep peer on its own CPU answers sooner
        than a sleeping process wakes up; a process that never sleeps keeps its caches and
        is not woken across CPUs (bench/RESULTS.md)."""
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


EPHEMERAL_PORTS = "/proc/sys/net/ipv4/ip_local_port_range"
FREE_PORT_SPAN = 8000  # ports below the ephemeral range free_udp_port picks from
FREE_PORT_TRIES = 64


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out for a bind to port 0 (Linux's default 32768)."""
    try:
        with open(EPHEMERAL_PORTS) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago, for a child started with it, so
    that its peer can be started at the same time instead of after the child's READY. It
    is picked at random just below the kernel's ephemeral range, where no bind to port 0
    (every other socket of ours, the peer's own) can land in the meantime; only a fixed
    port there could take it, and the child would then fail to bind and say so."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """As :func:`free_udp_port`, for a TCP listener started later (a simulator's port, a
    Zenoh endpoint): no bind to port 0 and no outgoing connection's port lands there."""
    return _free_port(socket.SOCK_STREAM)


def _free_port(kind: int) -> int:
    high = _ephemeral_low()
    low = max(1024, high - FREE_PORT_SPAN)
    pick = random.SystemRandom()
    for _ in range(FREE_PORT_TRIES):
        port = pick.randrange(low, high)
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue  # in use: another
            return port
    what = "UDP" if kind == socket.SOCK_DGRAM else "TCP"
    raise LinkError(f"no free {what} port in {low}..{high - 1} after {FREE_PORT_TRIES} tries")


def parse_tcp_url(text: str) -> tuple[str, int]:
    """``tcp:HOST:PORT`` (PX4's simulator address, e.g. tcp:127.0.0.1:4560) -> (host, port),
    loopback only; ValueError saying what is expected otherwise."""
    kind, sep, rest = text.partition(":")
    host, sep2, port = rest.rpartition(":")
    if kind != "tcp" or not sep or not sep2 or not port.isdigit():
        raise ValueError(f"{text!r}: expected tcp:HOST:PORT (e.g. tcp:127.0.0.1:4560)")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        return _check_loopback((host, int(port)))
    except LinkError as exc:
        raise ValueError(f"{text!r}: {exc}") from None


_TCP_MAX_READS = 64  # reads of 64 KiB per recv call: bounded, whatever a peer sends


class TcpLink:
    """MAVLink over one TCP connection on loopback: PX4's simulator interface, where the
    simulator listens (``listen``: our plant) and the autopilot connects (``connect``: the
    FC, as PX4 does to a simulator on TCP 4560).

    The same calls as :class:`UdpLink` where the plant link uses them (pack_fields,
    send_packets, send, recv, fileno). A stream carries no datagrams, so packets are parsed
    as they complete (Codec.parse_stream). A client that loses its connection (the peer
    closed it, or refused it) is ``connected`` False until :meth:`reconnect` succeeds; a
    server takes the next client that connects. Nothing blocks: connecting is
    non-blocking and sends that would block are dropped and counted (a simulator in
    lockstep reads every message it is sent, so none should)."""

    def __init__(self, addr: tuple[str, int], listen: bool, sysid: int = 1,
                 compid: int = 1) -> None:
        self.stats = LinkStats()
        self.src_system = sysid
        self.src_component = compid
        self._codec = Codec(sysid, compid, self.stats)
        self.addr = _check_loopback(addr)
        self.listening = listen
        self.remote: tuple[str, int] | None = None  # no UDP probe: the stream says it all
        self.peers: dict[tuple[str, int], float] = {}
        self._server: socket.socket | None = None
        self._sock: socket.socket | None = None
        self.connects = 0  # connections made (accepted or established)
        self.send_blocked = 0
        if listen:
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self._server.bind(self.addr)
                self._server.listen(1)
            except Exception:
                self._server.close()
                raise
            self._server.setblocking(False)
        self.port: int = self._server.getsockname()[1] if self._server else self.addr[1]

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def fileno(self) -> int:
        """What to wait on: the connection, or the listening socket before a client came;
        -1 for a client not connected (nothing to wait on)."""
        if self._sock is not None:
            return self._sock.fileno()
        return self._server.fileno() if self._server is not None else -1

    def _adopt(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one step, one packet
        self._sock = sock
        self._codec = Codec(self.src_system, self.src_component, self.stats)  # a new stream
        self.connects += 1

    def reconnect(self) -> bool:
        """Client: try once to connect (True if connected now). Server: take a waiting
        client, if one is there."""
        if self._sock is not None:
            return True
        if self._server is not None:
            try:
                sock, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return False
            self._adopt(sock)
            return True
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.settimeout(0.2)  # loopback answers at once; a listener either takes it or not
        try:
            sock.connect(self.addr)
        except OSError:
            sock.close()
            return False
        self._adopt(sock)
        return True

    def _drop(self, why: str) -> None:
        log.debug("tcp %s:%d: connection lost (%s)", *self.addr, why)
        if self._sock is not None:
            self._sock.close()
        self._sock = None

    def pack_fields(self, name: str, flat: tuple[Any, ...]) -> bytes:
        return self._codec.pack_fields(name, flat)

    def pack_compiled(self, frame: Callable[[int, int, int], tuple[bytes, int] | None]
                      ) -> bytes | None:
        return self._codec.pack_compiled(frame)

    def pack(self, msg: MavMessage) -> bytes:
        return self._codec.pack(msg)

    def send_packets(self, buf: bytes) -> None:
        if self._sock is None:
            self.stats.dropped_no_peer += 1
            return
        try:
            n = self._sock.send(buf)
        except BlockingIOError:
            self.send_blocked += 1
            return
        except OSError as exc:
            self.stats.send_errors += 1
            self._drop(str(exc))
            return
        if n < len(buf):  # the kernel's buffer is full: the rest would split a packet
            self.send_blocked += 1
        self.stats.packets_out += 1
        self.stats.bytes_out += n

    def send(self, msg: MavMessage) -> None:
        if self._sock is None:
            self.stats.dropped_no_peer += 1
            return
        self.send_packets(self._codec.pack(msg))

    def send_to(self, msg: MavMessage, addr: Addr) -> None:
        self.send(msg)  # one peer: the other end of the stream

    def send_packets_to(self, buf: bytes, addr: tuple[str, int]) -> None:
        self.send_packets(buf)

    def recv(self, timeout_s: float, limit: int = 0,
             spin_s: float = 0.0) -> list[tuple[MavMessage, Addr]]:
        """The messages completed by what has arrived, waiting up to ``timeout_s`` for bytes
        if none are there; ``limit`` > 0: stop reading once a read has completed a message
        (the rest wait in the kernel for the next call). ``spin_s`` is not used: a stream is
        waited on in select."""
        if not (math.isfinite(timeout_s) and math.isfinite(spin_s)):
            raise ValueError(f"recv: timeout {timeout_s!r} s, spin {spin_s!r} s: not finite")
        if self._sock is None and not self.reconnect():
            return []
        sock = self._sock
        assert sock is not None
        if timeout_s > 0:
            select.select([sock], [], [], timeout_s)
        out: list[tuple[MavMessage, Addr]] = []
        for _ in range(_TCP_MAX_READS):
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._drop(str(exc))
                break
            if not data:
                self._drop("closed by the peer")
                break
            out.extend((m, self.addr) for m in self._codec.parse_stream(data))
            if out and limit:
                break
        return out

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._server is not None:
            self._server.close()
            self._server = None

    def __enter__(self) -> TcpLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class WireTap(Protocol):
    """Something shown the wire bytes of every message a MultiLink sends; returns at once."""

    def on_mavlink_out(self, buf: bytes) -> None: ...


class MultiLink:
    """Several UDP links seen as one (the FC's ground-station links): a message goes out on
    every link, a reply to one client by the link that knows it; every ``observers`` tap is
    shown the bytes of what is sent."""

    def __init__(self, links: list[UdpLink], compid: int | None = None) -> None:
        """``compid``: the component the links speak for (default: the first link's)."""
        self.links = links
        self.src_system = links[0].src_system if links else 1
        self.src_component = compid if compid is not None else (
            links[0].src_component if links else 1)
        self.observers: list[WireTap] = []

    def _tap(self, msg: MavMessage) -> None:
        if self.observers:
            buf = bytes(msg.get_msgbuf())
            for ob in self.observers:
                ob.on_mavlink_out(buf)

    def send(self, msg: MavMessage) -> None:
        for lk in self.links:
            lk.send(msg)
        if self.links:
            self._tap(msg)

    def send_to(self, msg: MavMessage, addr: Addr) -> None:
        """To one client only (a reply of a transfer it runs): by the link that knows it;
        to every link when none does.

        Two clients may share MAVLink ids (quad-gcs and MAVProxy are both 255/190); a
        MISSION_ACK meant for one must not reach the other."""
        for lk in self.links:
            if addr == lk.remote or addr in lk.peers:
                lk.send_to(msg, addr)
                self._tap(msg)
                return
        self.send(msg)

    def _drain(self) -> list[tuple[MavMessage, Addr]]:
        out: list[tuple[MavMessage, Addr]] = []
        for lk in self.links:
            out.extend(lk.recv(0.0))
        return out

    def recv(self, timeout_s: float) -> list[tuple[MavMessage, Addr]]:
        """Every message waiting on any link; when none is, waits up to ``timeout_s`` for
        one on any of them."""
        if not math.isfinite(timeout_s):
            raise ValueError(f"recv: timeout {timeout_s!r} s: not finite")
        out = self._drain()
        deadline = time.monotonic() + timeout_s
        while not out and (left_s := deadline - time.monotonic()) > 0:
            select.select(self.links, [], [], left_s)  # wait first: the read then finds it
            out = self._drain()
        return out

    def close(self) -> None:
        for lk in self.links:
            lk.close()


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
        self._codec = Codec(sysid, compid, self.stats)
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

