"""Per-controller cost (issue 14): every controller of CTRL_TYPE (fc.core.controllers).

1. One ``controller_update`` from Python, as the FC process calls it each tick (us per call,
   the numba dispatch included).
2. The same update inside a compiled loop (us per call: the law's own arithmetic).
3. Batched rollout throughput: N = 200 candidates of the 20 s hover with the paper's
   disturbance, each controller's shipped gains (missions/gains/<name>.parm) scaled by
   U(0.9, 1.1) (particle-steps/s: physics steps of one candidate).

    PYTHONPATH=. python bench/bench_controllers.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time
import timeit

import numpy as np

from common.jit import kernel
from fc.core.config import configs_from_params
from fc.core.control import N_CSTATE, N_OUT, controller_update
from fc.core.controllers import CONTROLLERS
from groundstation.tuning.metrics import M_DIVERGED
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import evaluate_batch
from missions import Loop, read_parm
from missions.gains import gains_dir
from sim_plant.params import initial_state

SETS = {"smc": "paper-pso", "smc-adapt": "smc-adapt", "pid": "pid", "sta": "sta",
        "ismc": "ismc"}


@kernel
def _loop(gains, cfg, ref, x, cs, out, n):  # type: ignore[no-untyped-def]
    for k in range(n):
        x[3] = 1e-3 * (k % 7)  # a moving error, so no branch is taken forever
        controller_update(gains, cfg, ref, x, cs, out)
    return out[0]


def per_call(name: str, n: int) -> tuple[float, float]:
    vc = configs_from_params(Loop.PAPER.applied(read_parm(gains_dir() / f"{SETS[name]}.parm")))
    g, cfg = vc.gains, vc.ctrl.as_array()
    x = initial_state((0.0, 0.0, 2.0))
    ref, cs, out = np.zeros(12), np.zeros(N_CSTATE), np.zeros(N_OUT)
    ref[0:3] = (0.1, -0.1, 2.1)
    controller_update(g, cfg, ref, x, cs, out)
    t_py = timeit.timeit(lambda: controller_update(g, cfg, ref, x, cs, out), number=n) / n
    _loop(g, cfg, ref, x, cs, out, 10)
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        _loop(g, cfg, ref, x, cs, out, n)
        best = min(best, (time.perf_counter() - t) / n)
    return t_py * 1e6, best * 1e6


def batched(name: str, n: int) -> float:
    params = Loop.PAPER.applied(read_parm(gains_dir() / f"{SETS[name]}.parm"))
    vc = configs_from_params(params)
    scn = scenario_named("hover", "paper", vc.guidance)
    spec = CONTROLLERS[vc.ctrl.kind]
    rng = np.random.default_rng(0)
    g = np.tile(vc.gains, (n, 1))
    g[:, list(spec.slots)] *= rng.uniform(0.9, 1.1, (n, len(spec.slots)))
    evaluate_batch(scn, g[:2], vc.ctrl, vc.plant)
    best = math.inf
    for _ in range(2):
        t = time.perf_counter()
        m = evaluate_batch(scn, g, vc.ctrl, vc.plant)
        best = min(best, time.perf_counter() - t)
    lost = int(m[:, M_DIVERGED].sum())
    steps = n * int(scn.duration_s * 1000)
    return steps / best / 1e6 if not lost else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    n_calls = 20_000 if a.quick else 200_000
    n_batch = 50 if a.quick else 200
    print(f"{'controller':10s} {'update from Python':>20s} {'update in a loop':>18s} "
          f"{'batched N=' + str(n_batch):>16s}")
    for name in SETS:
        t_py, t_loop = per_call(name, n_calls)
        rate = batched(name, n_batch)
        print(f"{name:10s} {t_py:17.2f} us {t_loop:15.3f} us {rate:10.2f} M steps/s")


if __name__ == "__main__":
    main()
