"""Compile and cache every group of numba kernels once, at install (`make` runs it), so that
no command pays the JIT on first use: `quad-sitl up` would otherwise spend its first half
minute compiling, and a test's first flight its deadline (common.jit: ``cache=True`` keeps
the machine code on disk beside the sources).

The plant's and the FC's groups run as their own processes (``sim_plant.warm``,
``fc.warm``: what those processes run first), beside this one's offline rollouts, so the
cores compile side by side; one line per group as it ends:

    python -m groundstation.warm
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
import time

import numpy as np

GROUP_DEADLINE_S = 900.0  # a cold compile on a loaded 2-core machine takes minutes
TICK_S = 10.0  # a line this often until every group has ended: a cold install is not silent
PROCESS_GROUPS = (("the plant's", "sim_plant.warm"), ("the flight controller's", "fc.warm"))
ROLLOUTS = "the offline rollouts' and the tuner's"
GROUPS = (*(name for name, _ in PROCESS_GROUPS), ROLLOUTS)


def _offline_rollouts() -> None:
    from groundstation.tuning.scenarios import scenario_named
    from groundstation.tuning.sim import Sensing, evaluate_batch, simulate
    from missions import PAPER_PSO

    scn = dataclasses.replace(scenario_named("hover"), duration_s=0.1)
    gains = PAPER_PSO.as_array()
    for sensing in (None, Sensing("px4-gazebo", "ekf", align_s=0.0)):
        simulate(scn, gains, sensing=sensing)
        evaluate_batch(scn, np.stack([gains, gains]), sensing=sensing)


def _said(name: str, t0: float) -> None:
    print(f"compiling {name} kernels ... {time.perf_counter() - t0:.1f} s", flush=True)


def _ticker(t0: float, done: threading.Event) -> None:
    while not done.wait(TICK_S):
        print(f"still compiling ... {time.perf_counter() - t0:.0f} s", flush=True)


def main() -> int:
    t0 = time.perf_counter()
    print(f"compiling the numba kernels: {', '.join(GROUPS)}", flush=True)
    children = [(name, subprocess.Popen([sys.executable, "-m", module]))
                for name, module in PROCESS_GROUPS]
    done = threading.Event()
    threading.Thread(target=_ticker, args=(t0, done), daemon=True).start()
    rc = 0
    try:
        _offline_rollouts()
        _said(ROLLOUTS, t0)
        for name, child in children:
            code = child.wait(timeout=max(1.0, GROUP_DEADLINE_S - (time.perf_counter() - t0)))
            if code != 0:
                print(f"compiling {name} kernels failed: exit {code}", flush=True)
                rc = 1
            else:
                _said(name, t0)
    finally:
        done.set()
        for _, child in children:
            if child.poll() is None:
                child.kill()
                child.wait(timeout=10.0)
    print(f"kernels compiled and cached in {time.perf_counter() - t0:.1f} s")
    return rc


if __name__ == "__main__":
    sys.exit(main())
