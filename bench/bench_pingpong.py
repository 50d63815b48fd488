"""What one lockstep hand-over costs on this machine, without the MAVLink and the control:
two Python processes bouncing a 300-byte UDP datagram on loopback.

    PYTHONPATH=. python bench/bench_pingpong.py [--round-trips 50000]

Four placements: both on one CPU sleeping in select ("block, one CPU": the scheduler
switches between them), a CPU each sleeping in select ("block, a CPU each": every hand-over
wakes the other CPU), a CPU each polling a non-blocking socket ("spin, a CPU each"), both
polling on one CPU ("spin, one CPU": each polls until the scheduler takes its CPU away;
fewer round trips, it is slow). This is why groundstation.sitl.launcher pins a sleeping pair to
one CPU and a polling pair to two.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import time


def _bounce(sock: socket.socket, peer: tuple[str, int], n: int, spin: bool, first: bool,
            deadline: float) -> None:
    sock.setblocking(not spin)
    if first:
        sock.sendto(b"x" * 300, peer)
    for _ in range(n):
        while True:
            if time.monotonic() > deadline:
                raise TimeoutError("ping-pong stalled")
            if spin:
                try:
                    data = sock.recv(2048)
                    break
                except BlockingIOError:
                    continue
            if select.select([sock], [], [], 1.0)[0]:
                data = sock.recv(2048)
                break
        sock.sendto(data, peer)


def round_trip_us(n: int, spin: bool, cpus: tuple[int, int], timeout_s: float = 120.0) -> float:
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    deadline = time.monotonic() + timeout_s
    saved = os.sched_getaffinity(0)
    pid = os.fork()
    if pid == 0:  # the peer: bounces n datagrams back, then exits
        code = 0
        try:
            os.sched_setaffinity(0, {cpus[1]})
            _bounce(b, a.getsockname(), n, spin, False, deadline)
        except BaseException:  # noqa: BLE001 (a child must exit, whatever happened)
            code = 1
        os._exit(code)
    try:
        os.sched_setaffinity(0, {cpus[0]})
        t0 = time.perf_counter()
        _bounce(a, b.getsockname(), n, spin, True, deadline)
        dt = time.perf_counter() - t0
    finally:
        if os.waitpid(pid, os.WNOHANG) == (0, 0):  # still there (this side failed)
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        os.sched_setaffinity(0, saved)
        a.close()
        b.close()
    return dt / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--round-trips", type=int, default=50_000)
    a = ap.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        ap.error("needs two CPUs (the placements compare one CPU with two)")
    one, two = (cpus[0], cpus[0]), (cpus[0], cpus[1])
    for label, spin, pair, n in (("block, one CPU", False, one, a.round_trips),
                                 ("block, a CPU each", False, two, a.round_trips),
                                 ("spin, a CPU each", True, two, a.round_trips),
                                 ("spin, one CPU", True, one, max(1, a.round_trips // 100))):
        us = round_trip_us(n, spin, pair)
        print(f"{label:18s} {us:6.1f} us a round trip ({1e6 / us:8.0f} /s)", flush=True)


if __name__ == "__main__":
    main()
