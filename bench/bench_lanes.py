"""The batched rollout's pieces per particle, one candidate at a time against LANES side by
side (sim_plant.lanes, groundstation.tuning.control_lanes, rollout_lanes), interleaved in
one run and the best of ``--repeat`` rounds each (the machine is noisy):

- the physics step: ``rk4_step`` for one vehicle, ``rk4_lanes`` per lane;
- the control tick: reference, ``controller_update`` and ``metrics_update`` for one
  vehicle; per lane its reference and clock, the paper's controller on the lanes' rows and
  the lanes' metrics;

then ns per particle-step (a physics step and half a control tick at 1 kHz / 500 Hz) and
what that gives per core. Hover, the paper's SMC, candidates drawn as bench_core's.

    PYTHONPATH=. python bench/bench_lanes.py [--repeat 25]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from numba import njit

from bench.bench_core import candidates
from common.airframe import P_D, QuadParams
from fc.core.control import (
    N_CSTATE,
    N_OUT,
    N_REF,
    O_ERR,
    O_OMEGA,
    O_SAT,
    ControllerConfig,
    controller_update,
)
from fc.core.guidance import reference_at
from groundstation.tuning import rollout_lanes as lanes_rollout
from groundstation.tuning.metrics import N_ACC, metrics_update
from groundstation.tuning.scenarios import hover
from groundstation.tuning.sim import _prepare, as_gains18
from sim_plant.dynamics import new_work, rk4_step
from sim_plant.lanes import B_T, LANES, rk4_lanes

CALLS = 2000  # per timing


@njit
def _one_physics(x, omega, p, dist, work, n):  # type: ignore[no-untyped-def]
    for k in range(n):
        rk4_step(x, omega, (k % 5000) * 1e-3, 1e-3, p, dist, work)


@njit
def _one_control(g, cfg, table, x, cstate, o, ref, acc, mc, drag, n):  # type: ignore[no-untyped-def]
    for k in range(n):
        t = (k % 5000) * 2e-3
        reference_at(table, t, ref)
        controller_update(g, cfg, ref, x, cstate, o)
        metrics_update(acc, mc, t, o[O_ERR:O_ERR + 6], o[O_OMEGA:O_OMEGA + 4], o[O_SAT], drag)


@njit
def _lanes_physics(w, n):  # type: ignore[no-untyped-def]
    b = w[lanes_rollout.W_B]
    for k in range(n):
        for j in range(LANES):
            b[B_T * LANES + j] = (k % 5000) * 1e-3
        rk4_lanes(b, 1e-3)


@njit
def _lanes_control(w, cfg, refs, mc, n):  # type: ignore[no-untyped-def]
    for _ in range(n):
        lanes_rollout._refs_and_clocks(w, refs, 2e-3)
        lanes_rollout._control_tick(w, True, cfg, refs, mc)


@njit
def _lanes_fly(w, cfg, refs, mc, n):  # type: ignore[no-untyped-def]
    for _ in range(n):
        lanes_rollout._refs_and_clocks(w, refs, 2e-3)
        lanes_rollout._control_tick(w, True, cfg, refs, mc)
        lanes_rollout._physics(w, 2, 2e-3, 1e-3)


def _airborne_block(cfg: np.ndarray, mc: np.ndarray, refs: np.ndarray) -> tuple:
    """A block of LANES candidates 3 s into the hover step (airborne, as in a rollout)."""
    scn = hover()
    gains = as_gains18(candidates(LANES, np.random.default_rng(2)))
    p_n = np.tile(QuadParams().as_array(), (LANES, 1))
    d_n = np.tile(scn.disturbance.as_array(), (LANES, 1))
    w = lanes_rollout._block_work()
    for j in range(LANES):
        lanes_rollout._take(w, j, j, gains, p_n, d_n, scn.x0)
    _lanes_fly(w, cfg, refs, mc, 1500)
    return w, gains[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=25)
    a = ap.parse_args()
    scn = hover()
    cfg, mc, _, _ = _prepare(scn, ControllerConfig(), 1000.0)
    refs = lanes_rollout.reference_table(scn.table, mc, 2e-3)
    w, gains = _airborne_block(cfg, mc, refs)
    x = np.ascontiguousarray(w[lanes_rollout.W_B][:16 * LANES].reshape(16, LANES)[:, 0])
    p, dist = QuadParams().as_array(), scn.disturbance.as_array()
    omega = np.full(4, 380.0)
    cstate, o, ref, acc = np.zeros(N_CSTATE), np.zeros(N_OUT), np.zeros(N_REF), np.zeros(N_ACC)
    cases: dict[str, tuple[Callable[..., None], tuple, int]] = {
        "one: physics step": (_one_physics, (x, omega, p, dist, new_work()), 1),
        "one: control tick": (_one_control, (gains, cfg, scn.table, x.copy(), cstate, o, ref,
                                             acc, mc, p[P_D]), 1),
        "lanes: physics step": (_lanes_physics, (w,), LANES),
        "lanes: control tick": (_lanes_control, (w, cfg, refs, mc), LANES),
    }
    best = {name: np.inf for name in cases}
    for f, args, _ in cases.values():
        f(*args, 10)
    for _ in range(a.repeat):
        for name, (f, args, per) in cases.items():
            t = time.perf_counter()
            f(*args, CALLS)
            best[name] = min(best[name], (time.perf_counter() - t) / CALLS / per * 1e9)
    for name, ns in best.items():
        print(f"{name}: {ns:.1f} ns per candidate")
    for side in ("one", "lanes"):
        step = best[f"{side}: physics step"] + best[f"{side}: control tick"] / 2
        print(f"{side}: {step:.1f} ns per particle-step, {1e3 / step:.1f} M/s per core")


if __name__ == "__main__":
    main()
