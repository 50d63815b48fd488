"""Compile and cache every group of numba kernels once, at install (`make` runs it), so that
no command pays the JIT on first use: `quad-sitl up` would otherwise spend its first half
minute compiling, and a test's first flight its deadline (common.jit: ``cache=True`` keeps
the machine code on disk beside the sources).

Two stages of processes side by side, one line per group as it ends:

1. the plant's and the FC's groups (``sim_plant.warm``, ``fc.warm``: what those processes
   run first);
2. the offline rollouts', on the truth and on sensors and the EKF (the tuner's batches
   among them). They call the plant's, the controller's and the filter's kernels, which
   stage 1 has cached by then: run beside stage 1, each process compiled those again
   itself (bench/RESULTS.md has the times).

    python -m groundstation.warm
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import threading
import time

import numpy as np

GROUP_DEADLINE_S = 900.0  # a cold compile on a loaded 2-core machine takes minutes
TICK_S = 10.0  # a line this often until every group has ended: a cold install is not silent
ROLLOUT_SENSING = {"the offline rollouts'": "truth",
                   "the offline rollouts' on sensors and the EKF": "sensors"}
STAGES: tuple[tuple[tuple[str, tuple[str, ...]], ...], ...] = (
    (("the plant's", ("-m", "sim_plant.warm")),
     ("the flight controller's", ("-m", "fc.warm"))),
    tuple((name, ("-m", "groundstation.warm", "--rollouts", sensing))
          for name, sensing in ROLLOUT_SENSING.items()),
)
"""Each stage's groups: (name, the Python arguments of the process that compiles it)."""
GROUPS = tuple(name for stage in STAGES for name, _ in stage)


def _offline_rollouts(sensing_name: str) -> None:
    from common.airframe import QuadParams
    from groundstation.tuning.scenarios import scenario_named
    from groundstation.tuning.sim import Sensing, evaluate_batch, simulate
    from missions import PAPER_PSO

    scn = dataclasses.replace(scenario_named("hover"), duration_s=0.1)
    gains = PAPER_PSO.as_array()
    sensing = None if sensing_name == "truth" else Sensing("px4-gazebo", "ekf", align_s=0.0)
    simulate(scn, gains, sensing=sensing)
    evaluate_batch(scn, np.stack([gains, gains]), sensing=sensing)
    if sensing is None:  # the paper's loop flies in lanes, any other airframe one at a time
        rigid = QuadParams(rigid_body=True)
        simulate(scn, gains, plant=rigid)
        evaluate_batch(scn, np.stack([gains, gains]), plants=rigid)


def _said(name: str, t0: float) -> None:
    print(f"compiling {name} kernels ... {time.perf_counter() - t0:.1f} s", flush=True)


def _ticker(t0: float, done: threading.Event) -> None:
    while not done.wait(TICK_S):
        print(f"still compiling ... {time.perf_counter() - t0:.0f} s", flush=True)


def _run_stage(stage: tuple[tuple[str, tuple[str, ...]], ...], t0: float) -> int:
    """The stage's groups side by side, each in a process of its own; 1 if one failed."""
    children = [(name, subprocess.Popen([sys.executable, *args])) for name, args in stage]
    rc = 0
    try:
        for name, child in children:
            code = child.wait(timeout=max(1.0, GROUP_DEADLINE_S - (time.perf_counter() - t0)))
            if code != 0:
                print(f"compiling {name} kernels failed: exit {code}", flush=True)
                rc = 1
            else:
                _said(name, t0)
    finally:
        for _, child in children:
            if child.poll() is None:
                child.kill()
                child.wait(timeout=10.0)
    return rc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rollouts", choices=tuple(ROLLOUT_SENSING.values()),
                    help="compile only this group of offline rollouts, here (a stage's process)")
    a = ap.parse_args([] if argv is None else argv)
    if a.rollouts is not None:
        _offline_rollouts(a.rollouts)
        return 0
    t0 = time.perf_counter()
    print(f"compiling the numba kernels: {', '.join(GROUPS)}", flush=True)
    done = threading.Event()
    threading.Thread(target=_ticker, args=(t0, done), daemon=True).start()
    rc = 0
    try:
        for stage in STAGES:  # a stage that failed does not stop the next
            rc = max(rc, _run_stage(stage, t0))
    finally:
        done.set()
    print(f"kernels compiled and cached in {time.perf_counter() - t0:.1f} s")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
