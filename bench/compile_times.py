"""Where a cold compile of one kernel group goes: each numba function's own compile time
(its callees' taken out), from numba's compile events, with an empty cache of its own.

    PYTHONPATH=. python bench/compile_times.py fc|plant|rollouts-truth|rollouts-sensors [--top 25]

Run it in a fresh process per group (numba keeps what one compiled in memory). The groups
are groundstation.warm's; the rollouts' need the plant's and the FC's cached first, as at
install, so that cache is kept in ``--cache DIR`` between runs if given.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import sys
import tempfile
import time
from typing import Any

GROUPS = ("fc", "plant", "rollouts-truth", "rollouts-sensors")


def _run_group(group: str) -> None:
    if group == "fc":
        from fc.warm import main as fc_main
        fc_main()
    elif group == "plant":
        from sim_plant.warm import main as plant_main
        plant_main()
    else:
        from groundstation.warm import _offline_rollouts
        _offline_rollouts(group.split("-")[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("group", choices=GROUPS)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--cache", help="numba's cache directory (default: a new empty one)")
    a = ap.parse_args()
    # Before numba is imported: it reads the variable once.
    cache = a.cache or tempfile.mkdtemp(prefix="numba-cold-")
    os.environ["NUMBA_CACHE_DIR"] = cache
    try:
        _time_group(a.group, a.top)
    finally:
        if a.cache is None:
            shutil.rmtree(cache, ignore_errors=True)
    return 0


def _time_group(group: str, top: int) -> None:
    from numba.core import event

    own: collections.Counter[str] = collections.Counter()
    copies: collections.Counter[str] = collections.Counter()
    stack: list[list[Any]] = []  # [name, start, callees' time]

    class Timer(event.Listener):
        def on_start(self, ev: Any) -> None:
            f = ev.data["dispatcher"].py_func
            stack.append([f"{f.__module__}.{f.__qualname__}", time.perf_counter(), 0.0])

        def on_end(self, ev: Any) -> None:
            name, t0, inner = stack.pop()
            took = time.perf_counter() - t0
            own[name] += took - inner
            copies[name] += 1
            if stack:
                stack[-1][2] += took

    event.register("numba:compile", Timer())  # type: ignore[no-untyped-call]
    t0 = time.perf_counter()
    _run_group(group)
    print(f"{group}: {time.perf_counter() - t0:.1f} s in all, compiling "
          f"{sum(own.values()):.1f} s")
    print(f"{'own s':>7}  copies  function")
    for name, s in own.most_common(top):
        print(f"{s:7.2f}  {copies[name]:6d}  {name}")


if __name__ == "__main__":
    sys.exit(main())
