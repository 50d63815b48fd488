"""``python -m groundstation.telemetry.router``: a Zenoh router, for telemetry across several
machines (no standalone zenohd is packaged here; this is a session opened in router mode).

    python -m groundstation.telemetry.router [--listen tcp/127.0.0.1:7447] [--connect EP,...]
        [--rt-priority N]

Vehicles and subscribers attach as clients (``--zenoh-mode client --zenoh-connect EP``) or
as peers; routers chain with ``--connect``. Prints ``READY listen=...`` and runs until
SIGINT/SIGTERM. Listening on an unspecified address (0.0.0.0) is refused: give the address
of the interface the other machines reach.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from common import telemetry as tm
from common.clock import prepare_realtime, rt_priority_problem


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quad-zenoh-router", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", default=tm.DEFAULT_HUB, help="endpoints (default %(default)s)")
    ap.add_argument("--connect", default="none", help="other routers (default none)")
    ap.add_argument("--lease-ms", type=int, default=10_000)
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="SCHED_FIFO priority 1..99 for the router's threads (0 = normal)")
    a = ap.parse_args(argv)
    why = rt_priority_problem(a.rt_priority)
    if why is not None:
        print(f"zenoh_router: {why}", file=sys.stderr)
        return 2
    try:
        settings = tm.ZenohSettings("router", tm.split_endpoints(a.connect),
                                    tm.split_endpoints(a.listen), a.lease_ms)
    except tm.TelemetryConfigError as exc:
        print(f"zenoh_router: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def on_ready() -> None:
        # Forwarding is zenoh's threads' work: with --rt-priority they run above ordinary
        # work (latency through a router on a busy machine is scheduling, bench/RESULTS.md).
        print(f"zenoh_router: {prepare_realtime(0, others=a.rt_priority)}", file=sys.stderr,
              flush=True)
        print(f"READY listen={','.join(settings.listen)} connect={','.join(settings.connect)}",
              flush=True)

    try:
        tm.run_router(settings, stop, on_ready)
    except Exception as exc:  # noqa: BLE001 (zenoh.ZError: the listen port, mostly)
        taken = "Address already in use" in str(exc)
        why = (f"{','.join(settings.listen)} is taken (another quad-sitl up, router or "
               "zenohd listens there)" if taken else f"cannot start: {exc}")
        print(f"zenoh_router: {why}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
