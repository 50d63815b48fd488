"""The ground side of telemetry: :class:`TelemetrySubscriber` (any number of them: zenoh fills
a ring channel, a reader thread of the subscriber decodes in batches and hands decoded
samples and vehicle up/lost events to callbacks). From a vehicle that sends tick samples,
the per-stream copies of the same streams (FC layout "both") are skipped, not handed out
twice.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

from common.telemetry.options import ZenohSettings
from common.telemetry.schema import (
    BY_SUFFIX,
    DECODERS,
    STREAMS,
    TICK,
    TICK_STREAMS,
    Stream,
    TelemetryConfigError,
    Tick,
    key,
    parse_key,
    split_tick,
)
from common.telemetry.session import close_session, open_session

# Subscriber processes: the thread that takes samples from zenoh must get the GIL back soon
# when another thread is busy (CPython's default switch interval is 5 ms).
SUBSCRIBER_SWITCH_INTERVAL_S = 0.0005


@dataclass
class Received:
    """A decoded sample: vehicle, stream name, value (schema struct; bytes for raw frames),
    arrival wall time (ns, time.time_ns, taken when the reader thread took it from zenoh),
    ``seq`` of the tick sample it came in (0: sent on its own key)."""

    sysid: int
    stream: str
    value: Any
    recv_ns: int
    seq: int = 0


@dataclass
class SubscriberCounters:
    received: int = 0
    unknown: int = 0  # a key or schema this build does not know
    errors: int = 0  # the callback raised
    lost: int = 0  # tick samples missing (gaps in their seq), every vehicle
    copies: int = 0  # per-stream samples skipped: their vehicle sends tick samples too
    per_stream: dict[str, int] = field(default_factory=dict)
    lost_per_vehicle: dict[int, int] = field(default_factory=dict)


# Samples held between zenoh and the reader thread. Full (the reader starved of CPU for
# seconds): the oldest go, and the gap shows in the tick seq (counters.lost), never silent
# for the per-tick streams. A ring rather than a blocking FIFO: a FIFO would stop zenoh's
# receive task, and with it the keep-alives, so a slow reader would see vehicles "lost".
READER_CAPACITY = 16384
READER_BATCH = 512
TICK_STREAM_NAMES = frozenset(TICK_STREAMS)


class TelemetrySubscriber:
    """Subscribes to the telemetry of one vehicle (``sysid``) or all (None).

    Zenoh's receive task only puts samples into a ring (no Python, no GIL on zenoh's side);
    one reader thread of this object takes them out in batches, decodes them, splits tick
    samples back into their per-tick streams, counts seq gaps as lost, and calls
    ``on_sample(Received)`` for each (on that reader thread: keep it short). With
    ``on_tick(sysid, Tick, recv_ns)`` tick samples go there whole instead (seq gaps still
    counted), for consumers that handle a tick at once (the recorder, the watch). ``on_alive
    (sysid, up)`` when a vehicle's liveliness token appears (also for tokens already there)
    or goes (on a zenoh thread). Late joiners: after subscribing, the last mission progress
    of each vehicle is asked for. Use as a context manager (the session must be closed
    before exit)."""

    def __init__(self, settings: ZenohSettings, sysid: int | None,
                 on_sample: Callable[[Received], None],
                 on_alive: Callable[[int, bool], None] | None = None,
                 streams: Iterable[str] | None = None,
                 on_tick: Callable[[int, Tick, int], None] | None = None) -> None:
        self.counters = SubscriberCounters()
        self._on_sample = on_sample
        self._on_tick = on_tick
        self._on_alive = on_alive
        self._vid = "*" if sysid is None else str(sysid)
        wanted = set(streams) if streams is not None else set(STREAMS)
        unknown = wanted - set(STREAMS)
        if unknown:
            raise TelemetryConfigError(f"streams {sorted(unknown)}: not known; choose from "
                                       f"{', '.join(STREAMS)}")
        self._wanted = frozenset(wanted)
        self._last_seq: dict[int, int] = {}
        # Vehicles seen sending tick samples: their per-stream keys (FC layout "both", for
        # plain clients) carry copies of what the tick samples carry, and are skipped.
        self._tick_from: set[int] = set()
        self._handle_lock = threading.Lock()  # the reader thread and query replies
        self._by_key: dict[str, tuple[int, Stream] | None] = {}
        self._up: set[int] = set()
        self._up_lock = threading.Lock()
        self.session = open_session(settings)
        self._subs: list[Any] = []
        self._reader: threading.Thread | None = None
        try:
            sub = self.session.declare_subscriber(key(self._vid, "**"),
                                                  zenoh.handlers.RingChannel(READER_CAPACITY))
            self._subs.append(sub)
            self._reader = threading.Thread(target=self._read, args=(sub.handler,),
                                            name="telemetry-reader", daemon=True)
            self._reader.start()
            if on_alive is not None:
                self._subs.append(self.session.liveliness().declare_subscriber(
                    key(self._vid, "alive"), self._on_token, history=True))
                self.poll_alive()
            if "mission_progress" in wanted:
                self.session.get(key(self._vid, STREAMS["mission_progress"].suffix),
                                 self._on_reply, timeout=2.0)
        except Exception:
            self.close()
            raise

    def _on_reply(self, reply: Any) -> None:
        if reply.ok is not None:
            self._handle([reply.ok], time.time_ns())

    def _on_token(self, sample: Any) -> None:
        parsed = parse_key(str(sample.key_expr))
        if parsed is not None:
            self._alive(parsed[0], sample.kind == zenoh.SampleKind.PUT)

    def _alive(self, sysid: int, up: bool) -> None:
        with self._up_lock:
            if (sysid in self._up) == up:
                return  # already known (the subscriber and a poll both told)
            (self._up.add if up else self._up.discard)(sysid)
        try:
            if self._on_alive is not None:
                self._on_alive(sysid, up)
        except Exception:  # noqa: BLE001 (never raise into zenoh's thread)
            self.counters.errors += 1

    def poll_alive(self, timeout_s: float = 0.5) -> None:
        """Ask for the liveliness tokens there now. The liveliness subscriber's history was
        seen to miss a token now and then with several peers joining at once (zenoh 1.x),
        so callers also poll this about once a second; a vehicle it finds is reported up."""
        try:
            for reply in self.session.liveliness().get(key(self._vid, "alive"),
                                                       timeout=timeout_s):
                if reply.ok is not None:
                    parsed = parse_key(str(reply.ok.key_expr))
                    if parsed is not None:
                        self._alive(parsed[0], True)
        except zenoh.ZError:
            pass

    def links(self) -> str:
        """This session's links, for a diagnostic line: ``routers=N peers=M samples=K``."""
        info = self.session.info
        return (f"routers={len(list(info.routers_zid()))} peers={len(list(info.peers_zid()))} "
                f"samples={self.counters.received}")

    def _read(self, handler: Any) -> None:
        """The reader thread: block for a sample, take whatever else is there, handle all."""
        recv, try_recv = handler.recv, handler.try_recv
        while True:
            try:
                batch = [recv()]
                while len(batch) < READER_BATCH:
                    s = try_recv()
                    if s is None:
                        break
                    batch.append(s)
            except zenoh.ZError:
                return  # undeclared: the channel is closed
            self._handle(batch, time.time_ns())

    def _stream_of(self, k: str) -> tuple[int, Stream] | None:
        hit = self._by_key.get(k, False)
        if hit is False:
            parsed = parse_key(k)
            stream = BY_SUFFIX.get(parsed[1]) if parsed else None
            hit = (parsed[0], stream) if parsed and stream else None
            if len(self._by_key) < 4096:
                self._by_key[k] = hit
        return hit  # type: ignore[return-value]

    def _handle(self, batch: list[Any], now: int) -> None:
        c = self.counters
        wanted = self._wanted
        emit = self._on_sample
        with self._handle_lock:
            for sample in batch:
                hit = self._stream_of(str(sample.key_expr))
                if hit is None or str(sample.encoding) != hit[1].encoding:
                    c.unknown += 1
                    continue
                sysid, stream = hit
                if stream is TICK:
                    self._tick_from.add(sysid)
                elif sysid in self._tick_from and stream.name in TICK_STREAM_NAMES:
                    c.copies += 1
                    continue
                raw = sample.payload.to_bytes()
                try:
                    value: Any = (raw if stream.schema is None
                                  else DECODERS[stream.name].decode(raw))
                    if stream is TICK and self._on_tick is not None:
                        self._count_seq(sysid, value.seq)
                        c.received += 1
                        c.per_stream["tick"] = c.per_stream.get("tick", 0) + 1
                        try:
                            self._on_tick(sysid, value, now)
                        except Exception:  # noqa: BLE001 (a consumer's bug, counted)
                            c.errors += 1
                        continue
                    out = (self._split(sysid, value, now) if stream is TICK
                           else [Received(sysid, stream.name, value, now)]
                           if stream.name in wanted else [])
                except (msgspec.DecodeError, TypeError):
                    c.unknown += 1
                    continue
                for r in out:
                    c.received += 1
                    c.per_stream[r.stream] = c.per_stream.get(r.stream, 0) + 1
                    try:
                        emit(r)
                    except Exception:  # noqa: BLE001 (a consumer's bug, counted)
                        c.errors += 1

    def _count_seq(self, sysid: int, seq: int) -> None:
        last = self._last_seq.get(sysid)
        if last is not None and seq > last + 1:
            gap = seq - last - 1
            self.counters.lost += gap
            self.counters.lost_per_vehicle[sysid] = \
                self.counters.lost_per_vehicle.get(sysid, 0) + gap
        self._last_seq[sysid] = seq  # (a lower seq: the FC restarted, counting anew)

    def _split(self, sysid: int, t: Tick, now: int) -> list[Received]:
        self._count_seq(sysid, t.seq)
        return [Received(sysid, name, value, now, t.seq)
                for name, value in split_tick(t).items() if name in self._wanted]

    def query(self, sysid: int | str, what: str, timeout_s: float = 2.0) -> dict[int, Any]:
        """Ask ``status`` or ``gains`` (JSON) of one vehicle or ``*``: {sysid: document}."""
        out: dict[int, Any] = {}
        for reply in self.session.get(key(sysid, what), timeout=timeout_s):
            if reply.ok is None:
                continue
            parsed = parse_key(str(reply.ok.key_expr))
            if parsed is not None:
                out[parsed[0]] = json.loads(reply.ok.payload.to_bytes())
        return out

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 (closing anyway)
                pass
        self._subs = []
        close_session(self.session)
        if self._reader is not None:
            self._reader.join(2.0)  # ends on the closed channel

    def __enter__(self) -> TelemetrySubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
