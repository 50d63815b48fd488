"""Fixed-rate loops on absolute monotonic deadlines, and a deadline helper for waits.

A loop that sleeps one period per iteration drifts by its own run time; this one advances
an absolute deadline by exactly one period per tick, so the mean rate is exact, and counts
the ticks it could not keep (overruns). Nothing here reads the wall clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(slots=True)
class JitterStats:
    """Lateness of the wake-ups of a FixedRateClock, in seconds (Welford running moments)."""

    count: int = 0
    mean_s: float = 0.0
    max_s: float = 0.0
    _m2: float = 0.0

    def add(self, late_s: float) -> None:
        self.count += 1
        delta = late_s - self.mean_s
        self.mean_s += delta / self.count
        self._m2 += delta * (late_s - self.mean_s)
        self.max_s = max(self.max_s, late_s)

    @property
    def std_s(self) -> float:
        """Standard deviation of the lateness, s (0 with fewer than two samples)."""
        return math.sqrt(self._m2 / (self.count - 1)) if self.count > 1 else 0.0


class FixedRateClock:
    """Tick at ``period_s`` on absolute deadlines of ``time.monotonic()``.

    ``wait()`` sleeps until the next deadline and returns the monotonic time of the tick.
    When a tick is more than one period late it counts an overrun and re-anchors the
    deadline to now instead of bursting to catch up (a controller wants fresh ticks, not
    a backlog). ``now_fn``/``sleep_fn`` are injectable for tests.
    """

    def __init__(self, period_s: float, now_fn: Callable[[], float] = time.monotonic,
                 sleep_fn: Callable[[float], None] = time.sleep) -> None:
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be a positive finite number, got {period_s!r}")
        self.period_s = float(period_s)
        self._now = now_fn
        self._sleep = sleep_fn
        self._next_s: float | None = None
        self.ticks = 0
        self.overruns = 0
        self.jitter = JitterStats()

    def start(self, now_s: float | None = None) -> None:
        """Anchor the first deadline one period after ``now_s`` (default: now)."""
        self._next_s = (self._now() if now_s is None else now_s) + self.period_s

    @property
    def next_deadline_s(self) -> float:
        """Monotonic time of the next tick, s."""
        if self._next_s is None:
            self.start()
        assert self._next_s is not None
        return self._next_s

    def wait(self) -> float:
        """Sleep until the next deadline; return the monotonic time of this tick, s."""
        deadline = self.next_deadline_s
        now = self._now()
        if now < deadline:
            self._sleep(deadline - now)
            now = self._now()
        late = max(0.0, now - deadline)
        self.jitter.add(late)
        self.ticks += 1
        if late > self.period_s:
            self.overruns += 1
            self._next_s = now + self.period_s
        else:
            self._next_s = deadline + self.period_s
        return now

    def stats(self) -> dict[str, float]:
        """Counters and lateness statistics (s) for reports."""
        return {"ticks": self.ticks, "overruns": self.overruns, "late_mean_s": self.jitter.mean_s,
                "late_std_s": self.jitter.std_s, "late_max_s": self.jitter.max_s}


class Deadline:
    """A point ``timeout_s`` seconds ahead on ``time.monotonic()``; every wait takes one."""

    def __init__(self, timeout_s: float, now_fn: Callable[[], float] = time.monotonic) -> None:
        if not (timeout_s >= 0 and math.isfinite(timeout_s)):
            raise ValueError(f"timeout_s must be a finite number >= 0, got {timeout_s!r}")
        self._now = now_fn
        self.timeout_s = float(timeout_s)
        self.at_s = now_fn() + self.timeout_s

    def remaining(self) -> float:
        """Seconds left, never negative."""
        return max(0.0, self.at_s - self._now())

    def expired(self) -> bool:
        return self._now() >= self.at_s


RT_PRIORITY_MAX = 99  # SCHED_FIFO priorities are 1..99; 0 = ordinary scheduling
SPIN_US_MAX = 10_000.0  # a lockstep poll longer than this is a busy CPU, not a wait


def rt_priority_problem(priority: int, what: str = "--rt-priority") -> str | None:
    """Why ``priority`` is not a real-time priority this project takes; None if it is."""
    if 0 <= priority <= RT_PRIORITY_MAX:
        return None
    return f"{what} {priority}: expected 1..{RT_PRIORITY_MAX} (0 = normal scheduling)"


LOCKSTEP_LOOPS = ("compiled", "python")


def add_loop_arguments(ap: Any, rt_help: str, spin_help: str) -> None:
    """``--rt-priority`` and ``--spin-us`` of a process with a loop (the plant, the FC);
    :func:`check_loop_arguments` checks them after parsing."""
    ap.add_argument("--rt-priority", type=int, default=0, help=rt_help)
    ap.add_argument("--spin-us", type=float, default=0.0,
                    help=f"{spin_help} (0..{SPIN_US_MAX:g} us; default 0)")
    ap.add_argument("--lockstep-loop", default="compiled", choices=LOCKSTEP_LOOPS,
                    help="lockstep on UDP: compiled (default): plain ticks in one compiled "
                         "call (sim_plant.burst, fc.vehicle.burst); python: every tick in "
                         "Python, the same flight, for comparison")


def check_loop_arguments(ap: Any, a: Any) -> None:
    why = rt_priority_problem(a.rt_priority)
    if why is not None:
        ap.error(why)
    if not 0 <= a.spin_us <= SPIN_US_MAX:
        ap.error(f"--spin-us {a.spin_us}: expected 0..{SPIN_US_MAX:g}")


def prepare_realtime(priority: int, others: int = 0) -> str:
    """Make this process a better real-time loop, as PX4 SITL does on Linux; returns what
    was done, for the process's log.

    - ``priority`` > 0: SCHED_FIFO at that priority (1..99) for the calling thread (the
      loop), so no ordinary process on the machine preempts it; refused without
      CAP_SYS_NICE, which is reported, not fatal. The kernel's RT throttling
      (sched_rt_runtime_us) still leaves 5 % to everyone else, so a runaway loop cannot
      lock the machine.
    - ``others`` > 0: every other thread there now at SCHED_FIFO ``others`` (the log
      writer, the telemetry publisher, zenoh's own threads). A thread started later takes
      the policy of the thread that starts it: zenoh's own, that of zenoh's threads; one
      started by the calling thread, the caller's. Telemetry latency on a busy machine is
      scheduling, and this is what moves it (bench/RESULTS.md, telemetry fan-out).
    - Always: the objects that exist after start-up are moved out of the garbage
      collector's sight (``gc.freeze``), so a full collection in flight scans only what the
      loop itself allocates, not every start-up object: one over the FC's start-up objects
      missed many ticks (bench/RESULTS.md has the figures).
    """
    import gc
    import os
    import threading

    for p in (priority, others):
        why = rt_priority_problem(p, "real-time priority")
        if why is not None:
            raise ValueError(why)
    gc.collect()
    gc.freeze()
    done = ["gc frozen"]
    me = threading.get_native_id()
    if priority > 0:
        done.append(_fifo(me, priority, "SCHED_FIFO priority"))
    if others > 0:
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task") if int(t) != me]
        except OSError as exc:
            done.append(f"other threads left at normal priority ({exc})")
        else:
            told = {t: _fifo(t, others, "") for t in tids}
            raised = [t for t, said in told.items() if said == f"{others}"]
            refused = [said for said in told.values() if "refused" in said]
            # The tids are named so that a reader can check these very threads: others
            # may start or end between this report and the look.
            done.append(f"{len(raised)} other threads at SCHED_FIFO {others}"
                        f" (tids {' '.join(map(str, raised)) or 'none'})"
                        + (f" ({len(refused)} refused: {refused[0]})" if refused else ""))
    return ", ".join(done)


def _fifo(tid: int, priority: int, label: str) -> str:
    import os

    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        return f"{label} {priority}".strip()
    except ProcessLookupError:
        return f"{label} {priority} (thread gone)".strip()
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} refused ({exc}); normal priority"
