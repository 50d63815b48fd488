"""Closed-loop rollouts of the paper's loop, LANES candidates side by side (sim_plant.lanes).

The same flight as :func:`groundstation.tuning.rollout.rollout_one` (the reference, the
controller, the metrics and the divergence test are its functions, in its order), with
the plant stepped for a block of candidates at once. The controller and the metrics run
one candidate at a time, in a loop whose candidates do not depend on each other, so the
core overlaps them.

A candidate flies the same numbers alone (:func:`rollout_one_lanes`, the tuner's single
flight with its trace) or in any batch (:func:`rollout_lanes_batch`): the lanes it shares
a block with never reach its numbers. Airframes outside the lanes (sim_plant.lanes
lane_fits) fly :mod:`groundstation.tuning.rollout`'s kernels; groundstation.tuning.sim
chooses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from common.airframe import N_PARAMS, P_D
from common.jit import kernel, noalloc_kernel, parallel_kernel
from common.state_layout import N_STATE
from fc.core.control import N_CSTATE, N_OUT, N_REF, O_ERR, O_OMEGA, O_SAT, controller_update
from fc.core.guidance import reference_at
from groundstation.tuning.metrics import (
    MC_DURATION,
    N_ACC,
    N_METRICS,
    metrics_finish,
    metrics_update,
)
from groundstation.tuning.rollout import N_TRACE, state_diverged
from sim_plant.lanes import B_DIST, B_OMEGA_CMD, B_P, B_X, LANES, N_BLOCK_ROWS, rk4_lanes
from sim_plant.params import D_FREQ, D_KIND, D_T0, N_DIST


@noalloc_kernel
def _fill_lane(b, j, x0, p, dist):  # type: ignore[no-untyped-def]
    """Lane j of the block ``b`` starts from ``x0`` with the airframe ``p`` and the
    disturbance ``dist``, its rotors stopped."""
    for i in range(N_STATE):
        b[(B_X + i) * LANES + j] = x0[i]
    for i in range(4):
        b[(B_OMEGA_CMD + i) * LANES + j] = 0.0
    for i in range(N_PARAMS):
        b[(B_P + i) * LANES + j] = p[i]
    for i in range(N_DIST):
        b[(B_DIST + i) * LANES + j] = dist[i]


@noalloc_kernel
def _shared_scale(b):  # type: ignore[no-untyped-def]
    """True if every lane's disturbance has lane 0's factor (kind, frequency, phase)."""
    for i in (D_KIND, D_FREQ, D_T0):
        for j in range(1, LANES):
            if b[(B_DIST + i) * LANES + j] != b[(B_DIST + i) * LANES]:
                return False
    return True


@noalloc_kernel
def _control_lanes(b, live, gains, cfg, ref, t_s, xl, cstate, o, acc, mc):  # type: ignore[no-untyped-def]
    """The control tick at ``t_s`` of every live lane: its state gathered from the block
    into ``xl[j]``, the controller, the metrics, its rotor commands back into the block."""
    for j in range(LANES):
        if not live[j]:
            continue
        for i in range(N_STATE):
            xl[j, i] = b[(B_X + i) * LANES + j]
        controller_update(gains[j], cfg, ref, xl[j], cstate[j], o[j])
        metrics_update(acc[j], mc, t_s, o[j, O_ERR:O_ERR + 6], o[j, O_OMEGA:O_OMEGA + 4],
                       o[j, O_SAT], b[(B_P + P_D) * LANES + j])
        for i in range(4):
            b[(B_OMEGA_CMD + i) * LANES + j] = o[j, O_OMEGA + i]


@noalloc_kernel
def _check_lanes(b, live, ref, t_end_s, x0, xl, acc, mc, out):  # type: ignore[no-untyped-def]
    """Finish the lanes that left the flight by ``t_end_s`` (rollout.state_diverged) and
    park them on the ground at ``x0`` with the rotors stopped; the number still live."""
    n_live = 0
    for j in range(LANES):
        if not live[j]:
            continue
        for i in range(N_STATE):
            xl[j, i] = b[(B_X + i) * LANES + j]
        if state_diverged(xl[j], ref):
            live[j] = False
            metrics_finish(acc[j], mc, True, t_end_s, out[j])
            for i in range(N_STATE):
                b[(B_X + i) * LANES + j] = x0[i]
            for i in range(4):
                b[(B_OMEGA_CMD + i) * LANES + j] = 0.0
        else:
            n_live += 1
    return n_live


@noalloc_kernel
def _trace_row(trace, k, t_s, xl, ref, o):  # type: ignore[no-untyped-def]
    """Row k of lane 0's trace (rollout's TR_* layout)."""
    trace[k, 0] = t_s
    for i in range(N_STATE):
        trace[k, 1 + i] = xl[0, i]
    for i in range(N_REF):
        trace[k, 1 + N_STATE + i] = ref[i]
    for i in range(N_OUT):
        trace[k, 1 + N_STATE + N_REF + i] = o[0, i]


@noalloc_kernel
def _fly_block(b, live, gains, cfg, table, x0, mc, steps_per_ctrl, dt_phys_s, work, out,  # type: ignore[no-untyped-def]
               trace):
    """Fly the block's live lanes; metrics rows into ``out[j]``, lane 0's trace into
    ``trace`` (its rows, if any). ``work``: (xl, cstate, o, acc, ref) scratch. Returns the
    control ticks lane 0 flew."""
    xl, cstate, o, acc, ref = work
    dt_ctrl = steps_per_ctrl * dt_phys_s
    n_ctrl = int(round(mc[MC_DURATION] / dt_ctrl))
    shared = _shared_scale(b)
    k_done = 0
    for k in range(n_ctrl):
        t = k * dt_ctrl
        reference_at(table, t, ref)
        _control_lanes(b, live, gains, cfg, ref, t, xl, cstate, o, acc, mc)
        if k < trace.shape[0]:
            _trace_row(trace, k, t, xl, ref, o)
        if live[0]:
            k_done = k + 1
        for j in range(steps_per_ctrl):
            rk4_lanes(b, t + j * dt_phys_s, dt_phys_s, shared)
        if _check_lanes(b, live, ref, t + dt_ctrl, x0, xl, acc, mc, out) == 0:
            break
    for j in range(LANES):
        if live[j]:
            metrics_finish(acc[j], mc, False, math.nan, out[j])
    return k_done


@kernel
def _block_work():  # type: ignore[no-untyped-def]
    """A block's scratch: the block, the live flags and (xl, cstate, o, acc, ref)."""
    return (np.zeros(N_BLOCK_ROWS * LANES), np.zeros(LANES, dtype=np.bool_),
            (np.zeros((LANES, N_STATE)), np.zeros((LANES, N_CSTATE)), np.zeros((LANES, N_OUT)),
             np.zeros((LANES, N_ACC)), np.zeros(N_REF)))


@kernel
def rollout_one_lanes(gains, cfg, p, dist, table, x0, mc, steps_per_ctrl, dt_phys_s, out,  # type: ignore[no-untyped-def]
                      trace):
    """:func:`groundstation.tuning.rollout.rollout_one` in lane 0 of a block (the other
    lanes grounded copies): the same arguments, the candidate's batch numbers."""
    b, live, work = _block_work()
    g = np.zeros((LANES, gains.shape[0]))
    for j in range(LANES):
        _fill_lane(b, j, x0, p, dist)
        g[j] = gains
    live[0] = True
    rows = np.zeros((LANES, N_METRICS))
    n = _fly_block(b, live, g, cfg, table, x0, mc, steps_per_ctrl, dt_phys_s, work, rows, trace)
    out[:] = rows[0]
    return n


@parallel_kernel
def rollout_lanes_batch(gains_n, cfg, p_n, dist_n, table, x0, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
                        rows, out_n):
    """Rows ``rows`` of gains_n (N, 18) flown LANES at a time, each with its airframe
    p_n[i] and disturbance dist_n[i]; metrics into out_n[i]. Blocks run in parallel."""
    no_trace = np.zeros((0, N_TRACE))
    n_blocks = (rows.shape[0] + LANES - 1) // LANES
    for blk in prange(n_blocks):
        first = blk * LANES
        n = min(LANES, rows.shape[0] - first)
        b, live, work = _block_work()
        g = np.zeros((LANES, gains_n.shape[1]))
        for j in range(LANES):
            i = rows[first + min(j, n - 1)]  # the spare lanes: grounded copies
            _fill_lane(b, j, x0, p_n[i], dist_n[i])
            g[j] = gains_n[i]
            live[j] = j < n
        block_out = np.zeros((LANES, N_METRICS))
        _fly_block(b, live, g, cfg, table, x0, mc, steps_per_ctrl, dt_phys_s, work, block_out,
                   no_trace)
        for j in range(n):
            out_n[rows[first + j]] = block_out[j]
