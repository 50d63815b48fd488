"""How a process joins the Zenoh network: :class:`ZenohSettings`, the command-line options
that make one, and the FC's ``--telem-decimation``. No zenoh here.

Peer mode on loopback by default, multicast scouting off, explicit endpoints only; client
mode (attach to a router) and router mode for several machines. A listen endpoint on an
unspecified address (0.0.0.0, [::]) is refused: bind a real interface.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from common.telemetry.schema import TICK_STREAMS, TelemetryConfigError

DEFAULT_HUB = "tcp/127.0.0.1:7447"
DEFAULT_LEASE_MS = 1000
# A put that meets a full transmit queue waits this long (us) before zenoh drops it. A drop
# inside zenoh is counted nowhere; a wait on the FC's publisher thread (off the control path)
# fills the FC's own queue instead, whose drops it counts. At 100 us a loaded 2-core machine
# lost samples in lockstep through two routers (7 of 14694 in CI); zenoh's default, 1000 us,
# at the FC and 5000 us at a router (a hub: a descheduled hop must not drop) lost none.
WAIT_BEFORE_DROP_US = 1000
ROUTER_WAIT_BEFORE_DROP_US = 5000
# A client opens its session only once it reaches a router; zenoh's default for a client
# is one try (connect.timeout_ms 0), so an FC started beside its hub, as `quad-sitl up`
# starts them, failed whenever it was ready before the router listened. It now retries (the
# retry periods below) for this long before it gives up.
CLIENT_CONNECT_TIMEOUT_MS = 10_000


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
            "connect": {"endpoints": list(self.connect), "retry": retry,
                        "timeout_ms": {"client": CLIENT_CONNECT_TIMEOUT_MS}},
            "listen": {"endpoints": [] if self.mode == "client" else list(self.listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "adminspace": {"enabled": False},
            "transport": {"link": {"tx": {
                "lease": self.lease_ms, "keep_alive": 4,
                "queue": {"congestion_control": {"drop": {
                    "wait_before_drop": (ROUTER_WAIT_BEFORE_DROP_US if self.mode == "router"
                                         else WAIT_BEFORE_DROP_US)}}}}}},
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
