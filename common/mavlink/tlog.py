"""Telemetry logs (.tlog, pymavlink's layout): :class:`TlogWriter`, a writer thread that never
blocks its caller on the disk, and :func:`read_tlog`.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import struct
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from common.mavlink.codec import Codec, LinkStats, MavMessage, mavlink
from common.mavlink.messages import message_id

log = logging.getLogger("common.mavlink")  # one logger for the package (codec.py)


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

    Time stamps: tlog readers (pymavlink's mavlogdump.py, MAVExplorer) read them as Unix
    time. A caller that stamps records with its own clock (the FC: simulated time from 0)
    passes ``epoch_us``, the Unix time in us its clock's zero stands for (the wall clock at
    the flight's start): every stamp given is written as ``epoch_us + t_us``, so the log is
    dated and a lockstep log keeps its order and spacing. A record stamped by nobody
    (``t_us`` None) gets the wall clock.
    """

    def __init__(self, path: str | os.PathLike[str], flush_interval_s: float = 1.0,
                 max_queued: int = 65_536, drain_interval_s: float = 0.02,
                 open_fn: Callable[[Path], Any] | None = None, epoch_us: int = 0) -> None:
        self.path = Path(path)
        self.epoch_us = int(epoch_us)
        self.flush_interval_s = flush_interval_s
        self.drain_interval_s = drain_interval_s
        self.max_queued = max_queued
        self._lock = threading.Lock()
        self._queue: list[bytes] = []
        self._queued = 0  # records in the queue (an item may hold several: write_records)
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
        rec = self._pack(int(time.time() * 1e6) if t_us is None
                         else self.epoch_us + int(t_us)) + bytes(buf)
        with self._lock:
            if self._queued < self.max_queued and self.error is None:
                if not self._closed:
                    self._queue.append(rec)
                    self._queued += 1
                return
            self.dropped += 1
            self.last_drop_s = time.monotonic()

    def write_packets(self, bufs: Sequence[bytes | bytearray], t_us: int) -> None:
        """Queue several packets with one time stamp (one lock for a control tick's)."""
        stamp = self._pack(self.epoch_us + int(t_us))
        with self._lock:
            if self._queued + len(bufs) <= self.max_queued and self.error is None:
                if not self._closed:
                    self._queue.extend([stamp + bytes(b) for b in bufs])
                    self._queued += len(bufs)
                return
            self.dropped += len(bufs)
            self.last_drop_s = time.monotonic()

    def write_records(self, blob: bytes, n: int) -> None:
        """Queue ``n`` records already in the log's layout (each stamp ``epoch_us + t_us``
        and its packet), as a compiled loop frames them (fc.vehicle.burst): one item, with
        the queue's bound and counts in records as ever."""
        with self._lock:
            if self._queued + n <= self.max_queued and self.error is None:
                if not self._closed:
                    self._queue.append(blob)
                    self._queued += n
                return
            self.dropped += n
            self.last_drop_s = time.monotonic()

    def write(self, msg: MavMessage, t_us: int | None = None) -> None:
        """Record a message that has been packed or received (it carries its bytes)."""
        self.write_packet(bytes(msg.get_msgbuf()), t_us)

    @property
    def queued(self) -> int:
        """Records waiting for the writer thread."""
        return self._queued

    def healthy(self, within_s: float = 5.0) -> bool:
        """No disk error, and no record dropped in the last ``within_s`` seconds."""
        return self.error is None and time.monotonic() - self.last_drop_s > within_s

    # --- the writer thread ---------------------------------------------------------------

    def _fail(self, exc: OSError, lost: int) -> None:
        with self._lock:
            self.write_errors += 1
            self.dropped += lost + self._queued
            self._queue, self._queued = [], 0
            if self.error is None:
                self.error = exc
            self.last_drop_s = time.monotonic()
        log.error("%s: logging stopped: %s", self.path, exc)

    def _take(self) -> tuple[list[bytes], int]:
        with self._lock:
            batch, n, self._queue, self._queued = self._queue, self._queued, [], 0
        return batch, n

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if n is None or n <= 0:  # a raw file never returns 0 for a regular file
                raise OSError(errno.EIO, "short write")
            view = view[n:]

    def _drain(self, sync: bool) -> None:
        batch, n = self._take()
        if self._f is None or self.error is not None:
            return
        start = self._offset() if batch else None
        try:
            if batch:
                self._write_all(b"".join(batch))
                self.packets += n
                batch, n = [], 0
            if sync:
                os.fsync(self._f.fileno())
        except OSError as exc:
            if exc.errno == errno.EINVAL and not batch:
                return  # fsync on something that cannot sync (a pipe, /dev/...): not an error
            if batch and start is not None:
                self._cut_back(start)
            self._fail(exc, n)

    def _offset(self) -> int | None:
        """Where the next write lands (None: not a seekable file)."""
        try:
            return int(self._f.tell())
        except (OSError, AttributeError, ValueError):
            return None

    def _cut_back(self, start: int) -> None:
        """A write that failed part way (the disk filled) left a torn record: cut the file
        back to the last whole one. Truncating frees space, so it works on a full disk."""
        try:
            self._f.truncate(start)
        except (OSError, AttributeError, ValueError):
            pass  # the torn tail stays; read_tlog stops there with a warning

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
                          self.path, timeout_s, self._queued)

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


def _message_id(packet: bytes) -> int:
    """The message id in a v2 or v1 packet's header (complete: see _packet_length)."""
    if packet[0] == mavlink.PROTOCOL_MARKER_V2:
        return int.from_bytes(packet[7:10], "little")
    return packet[5]


def message_ids(names: Iterable[str]) -> frozenset[int]:
    """The ids of the named message types (KeyError naming an unknown one)."""
    try:
        return frozenset(message_id(name) for name in names)
    except AttributeError as exc:
        raise KeyError(str(exc)) from None


def read_tlog(path: str | os.PathLike[str], types: Iterable[str] | None = None
              ) -> Iterator[tuple[int, MavMessage]]:
    """Yield (t_us, message) from a .tlog; stops (with a warning) at a truncated or corrupt
    record, skips packets that fail their CRC. ``types``: only messages of these types are
    parsed and yielded, the rest passed over by the id in their header (a reader that wants
    two types of the log's ten is several times faster)."""
    data = Path(path).read_bytes()
    stats = LinkStats()
    codec = Codec(255, 0, stats)
    wanted = None if types is None else message_ids(types)
    i = 0
    while i + 8 + 3 <= len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        n = _packet_length(data[i + 8:i + 11])
        if n is None or i + 8 + n > len(data):
            log.warning("%s: corrupt or truncated record at byte %d; stopping", path, i)
            return
        packet = data[i + 8:i + 8 + n]
        i += 8 + n
        if wanted is not None and _message_id(packet) not in wanted:
            continue
        for m in codec.parse_datagram(packet):
            yield t_us, m
    if stats.bad_packets:
        log.warning("%s: %d bad packets skipped", path, stats.bad_packets)

