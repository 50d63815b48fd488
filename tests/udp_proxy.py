"""A fault-injecting UDP proxy on loopback, for the plant link (issue 7).

Run as ``python -m tests.udp_proxy --target 127.0.0.1:PLANT --loss 0.1 --seed 1`` (prints
``READY port=N``, ends on SIGTERM) or start :class:`FaultProxy` in a thread. The first
peer that sends to the proxy is "the client" (the FC); datagrams from the client go to the
target (the plant), the target's go back to the client. Each datagram, each way, may be
dropped (``loss``), held back (a share ``delayed`` of them, by ``delay_s`` fixed plus
``jitter_s`` uniform; a datagram sent after one that left the sender later is counted
reordered) or sent twice (``dup``). Seeded: the same seed, the
same faults. Bounded: at most ``max_held`` datagrams are held.
"""

from __future__ import annotations

import argparse
import heapq
import random
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field


@dataclass
class Faults:
    loss: float = 0.0
    dup: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    delayed: float = 1.0  # the share of datagrams held back by delay_s + jitter
    seed: int = 0


@dataclass
class Counts:
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0
    reordered: int = 0


@dataclass(order=True)
class _Held:
    due: float
    n: int
    data: bytes = field(compare=False)
    dest: tuple[str, int] = field(compare=False)


class FaultProxy:
    def __init__(self, target: tuple[str, int], faults: Faults, max_held: int = 10_000) -> None:
        if not target[0].startswith("127."):
            raise ValueError("the proxy forwards to loopback only")
        self.target = target
        self.faults = faults
        self.rng = random.Random(faults.seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.counts = Counts()
        self.held: list[_Held] = []
        self.max_held = max_held
        self._n = 0
        self._newest_sent: dict[tuple[str, int], int] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _send(self, data: bytes, dest: tuple[str, int], n: int) -> None:
        try:
            self.sock.sendto(data, dest)
            self.counts.forwarded += 1
        except OSError:
            self.counts.dropped += 1
            return
        if n < self._newest_sent.get(dest, 0):
            self.counts.reordered += 1
        self._newest_sent[dest] = max(n, self._newest_sent.get(dest, 0))

    def _route(self, data: bytes, dest: tuple[str, int]) -> None:
        f = self.faults
        if self.rng.random() < f.loss:
            self.counts.dropped += 1
            return
        copies = 2 if self.rng.random() < f.dup else 1
        self.counts.duplicated += copies - 1
        for _ in range(copies):
            self._n += 1
            delay = 0.0
            if f.delayed >= 1.0 or self.rng.random() < f.delayed:
                delay = f.delay_s + (self.rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
            if delay <= 0.0:
                self._send(data, dest, self._n)
            elif len(self.held) < self.max_held:
                self.counts.delayed += 1
                heapq.heappush(self.held, _Held(time.monotonic() + delay, self._n, data, dest))
            else:
                self.counts.dropped += 1

    def run(self) -> None:
        while not self._stop.is_set():
            timeout = 0.05
            if self.held:
                timeout = max(0.0, min(timeout, self.held[0].due - time.monotonic()))
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if ready:
                for _ in range(256):
                    try:
                        data, addr = self.sock.recvfrom(65536)
                    except BlockingIOError:
                        break
                    if addr == self.target:
                        if self.client is not None:
                            self._route(data, self.client)
                    else:
                        self.client = addr
                        self._route(data, self.target)
            now = time.monotonic()
            while self.held and self.held[0].due <= now:
                h = heapq.heappop(self.held)
                self._send(h.data, h.dest, h.n)

    def start(self) -> FaultProxy:
        self._thread = threading.Thread(target=self.run, name="fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.sock.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="udp_proxy", description=__doc__)
    ap.add_argument("--target", required=True, help="127.0.0.1:PORT")
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--dup", type=float, default=0.0)
    ap.add_argument("--delay-s", type=float, default=0.0)
    ap.add_argument("--jitter-s", type=float, default=0.0)
    ap.add_argument("--delayed", type=float, default=1.0, help="share of datagrams held back")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    host, _, port = a.target.rpartition(":")
    proxy = FaultProxy((host, int(port)), Faults(loss=a.loss, dup=a.dup, delay_s=a.delay_s,
                                                 jitter_s=a.jitter_s, delayed=a.delayed,
                                                 seed=a.seed))
    signal.signal(signal.SIGTERM, lambda *_: proxy._stop.set())
    print(f"READY port={proxy.port}", flush=True)
    try:
        proxy.run()
    finally:
        proxy.sock.close()
        print(f"proxy: {proxy.counts}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
