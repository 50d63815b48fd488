"""How often this machine itself takes a loop's CPU away: the floor under the real-time
FC's overrun count (issue 4's "no overruns on an idle machine").

A bare 500 Hz loop on absolute deadlines (what common.clock.FixedRateClock does, with no
control work at all), pinned to one CPU, for --seconds:

- ``sleep``: sleeps until each deadline (the FC's way);
- ``spin``: polls the clock until each deadline (never sleeps, so its CPU never idles);
- each again at SCHED_FIFO --rt-priority (nothing of the guest's ordinary work can preempt).

For every overrun (a tick more than one period late) it reads the run-queue wait the guest
kernel accounted to the thread over that tick (/proc/thread-self/schedstat) and the steal
time of the machine (/proc/stat, 10 ms resolution). A late tick with (almost) no run-queue
wait, under RUNQ_NONE_MS, was not the guest's scheduler giving the CPU to someone else: the
thread was runnable (spin) or its timer was due (sleep) and the virtual CPU did not run.

    PYTHONPATH=. python bench/bench_vm_timing.py [--seconds 60] [--cpu 1] [--rt-priority 50]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

PERIOD_S = 0.002
RUNQ_NONE_MS = 0.1  # an overrun with less run-queue wait than this: not the guest's doing


def _run_delay_ns(f) -> int:  # type: ignore[no-untyped-def]
    f.seek(0)
    return int(f.read().split()[1])


def _steal_ticks() -> int:
    """Steal time of every CPU (clock ticks): the hypervisor running something else."""
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])


def loop(seconds: float, spin: bool) -> str:
    """The loop itself (in a child process, pinned); one summary line."""
    n = int(seconds / PERIOD_S)
    mono = time.monotonic
    lateness = []
    late_runq: list[tuple[float, float]] = []  # (lateness ms, run-queue wait ms) per overrun
    steal0 = _steal_ticks()
    with open("/proc/thread-self/schedstat") as f:
        r0 = _run_delay_ns(f)
        nxt = mono() + PERIOD_S
        for _ in range(n):
            if spin:
                while mono() < nxt:
                    pass
            else:
                left = nxt - mono()
                if left > 0:
                    time.sleep(left)
            now = mono()
            r = _run_delay_ns(f)
            late = now - nxt
            lateness.append(late)
            if late > PERIOD_S:
                late_runq.append((late * 1e3, (r - r0) * 1e-6))
                nxt = now + PERIOD_S  # re-anchor, as FixedRateClock does
            else:
                nxt += PERIOD_S
            r0 = r
    lateness.sort()
    unexplained = [lt for lt, rq in late_runq if rq < RUNQ_NONE_MS]
    steal_ms = (_steal_ticks() - steal0) * 1e3 / os.sysconf("SC_CLK_TCK")
    return (f"{len(late_runq)} overruns in {n} ticks; lateness p50 {lateness[n // 2] * 1e3:.3f} "
            f"p99 {lateness[int(n * 0.99)] * 1e3:.3f} max {lateness[-1] * 1e3:.1f} ms; "
            f"{len(unexplained)} overruns with run-queue wait under {RUNQ_NONE_MS} ms (late "
            f"{min(unexplained, default=0):.1f}-{max(unexplained, default=0):.1f} ms); "
            f"steal time {steal_ms:.0f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--cpu", type=int, default=1, help="the CPU the loop is pinned to")
    ap.add_argument("--rt-priority", type=int, default=50)
    ap.add_argument("--child", choices=("sleep", "spin"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(loop(a.seconds, a.child == "spin"), flush=True)
        return
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[a.cpu % len(cpus)]
    for prio in (0, a.rt_priority):
        for way in ("sleep", "spin"):
            if way == "spin" and prio > 0:
                continue  # a FIFO thread that never sleeps is throttled by the kernel
            cmd = [sys.executable, __file__, "--child", way, "--seconds", str(a.seconds)]
            if prio > 0:
                cmd = ["chrt", "-f", str(prio), *cmd]
            out = subprocess.run(["taskset", "-c", str(cpu), *cmd], capture_output=True,
                                 text=True, timeout=a.seconds * 3 + 30)
            label = f"{way}, " + (f"SCHED_FIFO {prio}" if prio else "normal")
            print(f"{label:22s} {out.stdout.strip() or out.stderr.strip()}", flush=True)


if __name__ == "__main__":
    main()
