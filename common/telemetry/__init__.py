"""Telemetry over Zenoh (DESIGN section 10): the one module that imports zenoh.

- Settings and sessions: :class:`ZenohSettings` -> :func:`open_session`. Peer mode on
  loopback by default, multicast scouting off, explicit endpoints only; client mode (attach
  to a router) and router mode (:func:`run_router`) for several machines. A listen endpoint
  on an unspecified address (0.0.0.0, [::]) is refused: bind a real interface.
- Keys: ``uav/<sysid>/<suffix>``, suffixes in :data:`STREAMS` (published), ``status`` and
  ``gains`` (queryables, JSON), ``alive`` (liveliness token). The per-tick streams travel
  by default together, one :class:`Tick` sample per control tick on ``telem/tick`` (with a
  seq that makes losses visible), or each on its own key (FC ``--telem-layout streams``);
  a subscriber hands out the same per-stream samples either way.
- Payloads: msgspec MessagePack, positional (``array_like``) for the high-rate streams; the
  schema name and version travel in the encoding (``application/msgpack;Attitude/1``), a
  receiver skips (and counts) a schema it does not know. Every sample carries the FC tick
  (1 = the first control tick, the tlog's first record), the sim time ``t_us`` and the
  wall-clock publish time ``pub_ns`` (time.time_ns, for one-way latency on one machine).
- :class:`VehiclePublisher` (the FC side: publishers with CongestionControl.DROP, the
  liveliness token, queryables) and :class:`TelemetrySubscriber` (any number of them:
  zenoh fills a ring channel, a reader thread of the subscriber decodes in batches and
  hands decoded samples and vehicle up/lost events to callbacks).

Known traps handled here: every session is closed in ``close`` (and at exit, through
atexit), since a process whose callback subscribers outlive the interpreter hangs at exit;
sessions are only opened in the process that uses them (never across fork); the lease that
decides how fast a dead vehicle is seen lost is the publisher's (``lease_ms``).
"""

from __future__ import annotations

import atexit
import json
import re
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

ROOT = "uav"
SCHEMA_ENCODING = "application/msgpack;{name}/{version}"
MAVLINK_ENCODING = "application/mavlink;MavlinkFrame/2"
JSON_ENCODING = "application/json"
DEFAULT_HUB = "tcp/127.0.0.1:7447"
DEFAULT_LEASE_MS = 1000
# A put that meets a full transmit queue waits this long (us) before it is dropped (zenoh's
# default is 1000 us; the publisher thread should not sit on a stalled link that long).
WAIT_BEFORE_DROP_US = 100
# Subscriber processes: the thread that takes samples from zenoh must get the GIL back soon
# when another thread is busy (CPython's default switch interval is 5 ms).
SUBSCRIBER_SWITCH_INTERVAL_S = 0.0005


class TelemetryConfigError(ValueError):
    """Zenoh settings that cannot be used (bad endpoint, mode); the message says which."""


# --- schemas -------------------------------------------------------------------------------

class Header(msgspec.Struct, array_like=True, frozen=True):
    """Common first fields: FC tick (1-based), sim time (us), publish wall time (ns)."""

    tick: int
    t_us: int
    pub_ns: int


class Attitude(Header, frozen=True):
    """Euler ZYX attitude (world ENU) and Euler angle rates (state x[0:3], x[6:9])."""

    phi_rad: float
    theta_rad: float
    psi_rad: float
    dphi_radps: float
    dtheta_radps: float
    dpsi_radps: float


class Position(Header, frozen=True):
    """Position and velocity, world ENU (state x[3:6], x[9:12])."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float


class Reference(Header, frozen=True):
    """The reference the controller tracked (fc.core.control R_* layout), world ENU."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    ax_mps2: float
    ay_mps2: float
    az_mps2: float
    yaw_rad: float
    yaw_rate_radps: float
    yaw_acc_radps2: float


class SmcError(Header, frozen=True):
    """Tracking errors e = X - X_d (eq 31): roll, pitch, yaw (rad), x, y, z (m)."""

    e_phi_rad: float
    e_theta_rad: float
    e_psi_rad: float
    e_x_m: float
    e_y_m: float
    e_z_m: float


class SmcSurface(Header, frozen=True):
    """Sliding surfaces s = de + lambda e (eq 32), same axis order as SmcError."""

    s_phi: float
    s_theta: float
    s_psi: float
    s_x: float
    s_y: float
    s_z: float


class SmcTerms(Header, frozen=True):
    """Equivalent and switching parts (U2, U3, U4, Ux, Uy, Uz), U1..U4 demanded (N, N m),
    desired roll and pitch (rad), 1 if the mixer clipped a rotor."""

    ueq_u2: float
    ueq_u3: float
    ueq_u4: float
    ueq_ux: float
    ueq_uy: float
    ueq_uz: float
    usw_u2: float
    usw_u3: float
    usw_u4: float
    usw_ux: float
    usw_uy: float
    usw_uz: float
    u1_n: float
    u2_nm: float
    u3_nm: float
    u4_nm: float
    phi_d_rad: float
    theta_d_rad: float
    saturated: float


class RotorCmd(Header, frozen=True):
    """Rotor speeds: what the mixer asked before the clip (signed sqrt of the demanded
    omega^2, rad/s) and what was sent after the clip to [0, omega_max] (rad/s)."""

    cmd1_radps: float
    cmd2_radps: float
    cmd3_radps: float
    cmd4_radps: float
    omega1_radps: float
    omega2_radps: float
    omega3_radps: float
    omega4_radps: float


class ModeState(Header, frozen=True):
    """Armed flag and PX4 main/sub mode (DESIGN section 9)."""

    armed: bool
    main_mode: int
    sub_mode: int


class MissionProgress(Header, frozen=True):
    """Current mission item and the number of items (published on change; the last value
    is also answered to a query on the same key, for late joiners)."""

    current_seq: int
    count: int


class Text(Header, frozen=True):
    """A STATUSTEXT the FC sent (MAV_SEVERITY, text)."""

    severity: int
    text: str


class Tick(msgspec.Struct, array_like=True, frozen=True):
    """Every per-tick stream of one control tick in one sample (``uav/<sysid>/telem/tick``,
    the FC's default layout): one put and one delivery per tick instead of one per stream.
    After the header, ``seq`` counts the vehicle's tick samples (1, 2, ... from the FC's
    start; a gap is a sample lost on the way), then the fields of each stream after its
    header, in :data:`TICK_STREAMS` order; nil for a stream decimated away on this tick."""

    tick: int
    t_us: int
    pub_ns: int
    seq: int
    attitude: tuple[float, ...] | None
    position: tuple[float, ...] | None
    reference: tuple[float, ...] | None
    smc_error: tuple[float, ...] | None
    smc_surface: tuple[float, ...] | None
    smc_terms: tuple[float, ...] | None
    rotor_cmd: tuple[float, ...] | None
    mode: tuple[bool, int, int] | None


SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Stream:
    """One published stream: its name (for options and files), key suffix and schema."""

    name: str
    suffix: str
    schema: type[msgspec.Struct] | None  # None: raw MAVLink frames

    @property
    def encoding(self) -> str:
        if self.schema is None:
            return MAVLINK_ENCODING
        return SCHEMA_ENCODING.format(name=self.schema.__name__, version=SCHEMA_VERSION)


STREAMS: dict[str, Stream] = {s.name: s for s in (
    Stream("attitude", "telem/attitude", Attitude),
    Stream("position", "telem/position", Position),
    Stream("reference", "ctrl/reference", Reference),
    Stream("smc_error", "ctrl/smc/error", SmcError),
    Stream("smc_surface", "ctrl/smc/surface", SmcSurface),
    Stream("smc_terms", "ctrl/smc/terms", SmcTerms),
    Stream("rotor_cmd", "ctrl/rotor_cmd", RotorCmd),
    Stream("mode", "state/mode", ModeState),
    Stream("mission_progress", "mission/progress", MissionProgress),
    Stream("text", "event/text", Text),
    Stream("mavlink_out", "mavlink/out", None),
)}
TICK_STREAMS = ("attitude", "position", "reference", "smc_error", "smc_surface", "smc_terms",
                "rotor_cmd", "mode")  # one sample per (decimated) control tick
# The carrier of the "tick" layout: not a stream of its own, its content is split back into
# the per-tick streams above on reception (consumers see the same samples either way).
TICK = Stream("tick", "telem/tick", Tick)
LAYOUTS = ("tick", "streams", "both")  # FC --telem-layout: one sample per tick, per stream
_BY_SUFFIX = {s.suffix: s for s in (*STREAMS.values(), TICK)}
_DECODERS = {s.name: msgspec.msgpack.Decoder(s.schema)
             for s in (*STREAMS.values(), TICK) if s.schema}
_TICK_SCHEMAS = tuple((name, STREAMS[name].schema) for name in TICK_STREAMS)


def key(sysid: int | str, suffix: str) -> str:
    """``uav/<sysid>/<suffix>``; sysid ``*`` for every vehicle."""
    return f"{ROOT}/{sysid}/{suffix}"


def parse_key(k: str) -> tuple[int, str] | None:
    """(sysid, suffix) of a ``uav/<sysid>/...`` key, None for anything else."""
    parts = k.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT or not parts[1].isdigit():
        return None
    return int(parts[1]), parts[2]


def schema_fields(stream: str) -> tuple[str, ...]:
    """Field names of a stream's schema, in wire order (empty for raw frames)."""
    schema = STREAMS[stream].schema
    return tuple(schema.__struct_fields__) if schema else ()


def parse_decimation(text: str) -> dict[str, int]:
    """``name=N,...`` (``all=N`` for every tick stream) -> {stream: N}; N = 0 turns it off."""
    out: dict[str, int] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        if not sep or not value.strip().isdigit():
            raise TelemetryConfigError(f"decimation {part!r}: expected NAME=N with N >= 0")
        names = TICK_STREAMS if name == "all" else (name,)
        for n in names:
            if n not in TICK_STREAMS:
                raise TelemetryConfigError(f"decimation {name!r}: not a per-tick stream; "
                                           f"choose from all, {', '.join(TICK_STREAMS)}")
            out[n] = int(value)
    return out


# --- sessions ------------------------------------------------------------------------------

_ENDPOINT = re.compile(r"^(tcp|udp|quic|tls)/(\[[0-9a-fA-F:]+\]|[^:/\[\]]+):(\d{1,5})$")


def check_endpoint(ep: str, listen: bool) -> str:
    m = _ENDPOINT.match(ep)
    if m is None:
        raise TelemetryConfigError(f"zenoh endpoint {ep!r}: expected PROTO/HOST:PORT, e.g. "
                                   "tcp/127.0.0.1:7447")
    if listen and m.group(2) in ("0.0.0.0", "[::]", "::"):
        raise TelemetryConfigError(f"zenoh listen endpoint {ep!r}: an unspecified address "
                                   "listens on every interface; give the interface's address "
                                   "(tcp/127.0.0.1:PORT on one machine)")
    if int(m.group(3)) > 65535:
        raise TelemetryConfigError(f"zenoh endpoint {ep!r}: port above 65535")
    return ep


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the Zenoh network.

    ``mode``: peer (default), client (through a router) or router. ``connect``/``listen``:
    explicit endpoints (a client does not listen). ``lease_ms``: how long this process may
    go silent before the others drop it (so, on a vehicle, how fast it is seen lost)."""

    mode: str = "peer"
    connect: tuple[str, ...] = (DEFAULT_HUB,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    lease_ms: int = 10_000

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise TelemetryConfigError(f"zenoh mode {self.mode!r}: choose peer, client or "
                                       "router")
        for ep in self.connect:
            check_endpoint(ep, listen=False)
        for ep in self.listen:
            check_endpoint(ep, listen=True)
        if self.mode == "client" and not self.connect:
            raise TelemetryConfigError("zenoh client mode needs a router to connect to")
        if not 100 <= self.lease_ms <= 600_000:
            raise TelemetryConfigError(f"zenoh lease {self.lease_ms} ms: allowed 100..600000")

    def config_json(self) -> dict[str, Any]:
        retry = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
        return {
            "mode": self.mode,
            "connect": {"endpoints": list(self.connect), "retry": retry},
            "listen": {"endpoints": [] if self.mode == "client" else list(self.listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "adminspace": {"enabled": False},
            "transport": {"link": {"tx": {
                "lease": self.lease_ms, "keep_alive": 4,
                "queue": {"congestion_control": {"drop": {
                    "wait_before_drop": WAIT_BEFORE_DROP_US}}}}}},
        }


def split_endpoints(text: str) -> tuple[str, ...]:
    return tuple(e.strip() for e in text.split(",") if e.strip() and e.strip() != "none")


def offset_endpoints(text: str, n: int) -> str:
    """Comma-separated endpoints with every fixed port moved up by ``n`` (port 0, any free
    port, stays 0): vehicle i of several listens on PORT + i - 1."""
    out = []
    for ep in split_endpoints(text):
        m = _ENDPOINT.match(ep)
        if m is None or int(m.group(3)) == 0 or n == 0:
            out.append(ep)
            continue
        port = int(m.group(3)) + n
        if port > 65535:
            raise TelemetryConfigError(f"zenoh endpoint {ep!r} + {n}: port above 65535")
        out.append(f"{m.group(1)}/{m.group(2)}:{port}")
    return ",".join(out) or "none"


def add_arguments(ap: Any, connect: str = DEFAULT_HUB, listen: str = "tcp/127.0.0.1:0",
                  lease_ms: int = 10_000) -> None:
    """``--zenoh-mode``, ``--zenoh-connect``, ``--zenoh-listen``, ``--zenoh-lease-ms``."""
    ap.add_argument("--zenoh-mode", default="peer", choices=("peer", "client"),
                    help="peer (default) or client of a router")
    ap.add_argument("--zenoh-connect", default=connect,
                    help="comma-separated endpoints to connect to (default %(default)s; none)")
    ap.add_argument("--zenoh-listen", default=listen,
                    help="comma-separated endpoints to listen on (default %(default)s; none)")
    ap.add_argument("--zenoh-lease-ms", type=int, default=lease_ms,
                    help="this process is dropped by the others after this silence "
                         "(default %(default)s ms)")


def settings_from_args(a: Any) -> ZenohSettings:
    return ZenohSettings(a.zenoh_mode, split_endpoints(a.zenoh_connect),
                         split_endpoints(a.zenoh_listen), a.zenoh_lease_ms)


_OPEN: set[Any] = set()
_OPEN_LOCK = threading.Lock()


def _close_all_at_exit() -> None:
    with _OPEN_LOCK:
        sessions = list(_OPEN)
        _OPEN.clear()
    for s in sessions:
        try:
            s.close()
        except Exception:  # noqa: BLE001 (exiting: nothing left to tell)
            pass


atexit.register(_close_all_at_exit)


def open_session(settings: ZenohSettings, connect_wait_s: float = 5.0) -> Any:
    """A zenoh session for these settings; closed at exit if the caller forgets."""
    cfg = zenoh.Config.from_json5(json.dumps(settings.config_json()))
    session = zenoh.open(cfg)
    with _OPEN_LOCK:
        _OPEN.add(session)
    if settings.connect and settings.mode != "router":
        # Declarations made before the first link is up were seen to miss the remote
        # liveliness tokens (history) now and then: wait for a link first (bounded; a peer
        # that is not there yet may still come later).
        deadline = time.monotonic() + connect_wait_s
        info = session.info
        while time.monotonic() < deadline and not (list(info.peers_zid())
                                                   or list(info.routers_zid())):
            time.sleep(0.01)
    return session


def close_session(session: Any) -> None:
    with _OPEN_LOCK:
        _OPEN.discard(session)
    session.close()


def run_router(settings: ZenohSettings, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> None:
    """A Zenoh router (a session in router mode) until ``stop`` is set."""
    session = open_session(ZenohSettings("router", settings.connect, settings.listen,
                                         settings.lease_ms))
    try:
        if on_ready is not None:
            on_ready()
        while not stop.wait(0.2):
            pass
    finally:
        close_session(session)


# --- the vehicle side -------------------------------------------------------------------------

class VehiclePublisher:
    """Publishers of one vehicle (CongestionControl.DROP: a full link drops, never blocks),
    its liveliness token and its queryables. ``put`` may be called from one thread only."""

    def __init__(self, settings: ZenohSettings, sysid: int, express: bool = False) -> None:
        self.sysid = sysid
        self.session = open_session(settings)
        self._pubs: dict[str, Any] = {}
        self._queryables: list[Any] = []
        try:
            for s in (*STREAMS.values(), TICK):
                self._pubs[s.name] = self.session.declare_publisher(
                    key(sysid, s.suffix), encoding=zenoh.Encoding(s.encoding),
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA, express=express)
            self._token = self.session.liveliness().declare_token(key(sysid, "alive"))
        except Exception:
            close_session(self.session)
            raise

    def put(self, stream: str, payload: bytes) -> None:
        self._pubs[stream].put(payload)

    def answer(self, suffix: str, reply: Callable[[], tuple[bytes, str]]) -> None:
        """Declare a queryable on ``uav/<sysid>/<suffix>``; ``reply()`` -> (payload, encoding).
        It runs on a zenoh thread: it must only read."""
        k = key(self.sysid, suffix)

        def on_query(q: Any) -> None:
            try:
                payload, enc = reply()
                q.reply(k, payload, encoding=zenoh.Encoding(enc))
            except Exception as exc:  # noqa: BLE001 (an answer, not a crash of the FC)
                q.reply_err(repr(exc).encode())

        self._queryables.append(self.session.declare_queryable(k, on_query))

    def close(self) -> None:
        try:
            self._token.undeclare()
        finally:
            close_session(self.session)


def encode(values: list[Any] | tuple[Any, ...]) -> bytes:
    """A positional sample (the fields of a schema in order) as MessagePack: the same bytes
    as ``msgspec.msgpack.encode`` of the array_like struct, without building it."""
    return msgspec.msgpack.encode(values)


def encode_json(doc: Any) -> bytes:
    return msgspec.json.encode(doc)


# --- the subscriber side -----------------------------------------------------------------------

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
    per_stream: dict[str, int] = field(default_factory=dict)
    lost_per_vehicle: dict[int, int] = field(default_factory=dict)


# Samples held between zenoh and the reader thread. Full (the reader starved of CPU for
# seconds): the oldest go, and the gap shows in the tick seq (counters.lost), never silent
# for the per-tick streams. A ring rather than a blocking FIFO: a FIFO would stop zenoh's
# receive task, and with it the keep-alives, so a slow reader would see vehicles "lost".
READER_CAPACITY = 16384
READER_BATCH = 512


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
            stream = _BY_SUFFIX.get(parsed[1]) if parsed else None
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
                raw = sample.payload.to_bytes()
                try:
                    value: Any = (raw if stream.schema is None
                                  else _DECODERS[stream.name].decode(raw))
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


def split_tick(t: Tick) -> dict[str, Any]:
    """The per-tick streams a tick sample carries: {stream: schema struct}. Raises TypeError
    for a body of the wrong length."""
    out: dict[str, Any] = {}
    for name, schema in _TICK_SCHEMAS:
        body = getattr(t, name)
        if body is not None:
            assert schema is not None
            out[name] = schema(t.tick, t.t_us, t.pub_ns, *body)
    return out


def decode(stream: str, raw: bytes) -> Any:
    """Decode one stored payload of a stream (schema struct; bytes for raw frames)."""
    schema = STREAMS[stream].schema
    return raw if schema is None else _DECODERS[stream].decode(raw)


def schema_types(stream: str) -> list[tuple[str, type]]:
    """(field, Python type) of a stream's schema in wire order (empty for raw frames)."""
    schema = STREAMS[stream].schema
    if schema is None:
        return []
    return [(f.name, f.type) for f in msgspec.structs.fields(schema)]
