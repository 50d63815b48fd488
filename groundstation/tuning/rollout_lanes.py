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
from common.jit import inline_kernel, kernel, noalloc_kernel, parallel_kernel
from common.state_layout import N_STATE
from fc.core.control import (
    N_CSTATE,
    N_GAINS,
    N_OUT,
    N_REF,
    O_ERR,
    O_OMEGA,
    O_SAT,
    controller_update,
)
from fc.core.guidance import reference_at
from groundstation.tuning.control_lanes import N_CONTROL_WORK, control_lanes
from groundstation.tuning.metrics import (
    A_ENERGY,
    A_ISE,
    A_MP,
    A_N,
    A_PREV,
    A_RES,
    A_SAT,
    A_TS,
    A_TV,
    MC_DT,
    MC_DURATION,
    MC_STEP,
    N_ACC,
    N_METRICS,
    SETTLING_BAND,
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
def _check_lanes(b, live, ref, t_end_s, xl, acc, ab, vector, mc, out):  # type: ignore[no-untyped-def]
    """Finish the lanes that left the flight by ``t_end_s`` (rollout.state_diverged); the
    number still live. ``ab``: the accumulators' rows, which a ``vector`` tick keeps."""
    n_live = 0
    for j in range(LANES):
        if not live[j]:
            continue
        for i in range(N_STATE):
            xl[j, i] = b[(B_X + i) * LANES + j]
        if state_diverged(xl[j], ref):
            live[j] = False
            if vector:
                for i in range(N_ACC):
                    acc[j, i] = ab[i * LANES + j]
            metrics_finish(acc[j], mc, True, t_end_s, out[j])
        else:
            n_live += 1
    return n_live


@noalloc_kernel
def _park(b, live, gains, g):  # type: ignore[no-untyped-def]
    """Each finished lane flies on as a copy of a live one (its plant rows and gains), so no
    lane's numbers run off into the ground's or libm's slow paths. A lane's numbers are its
    own alone, so the copy changes nobody's."""
    src = -1
    for j in range(LANES):
        if live[j]:
            src = j
    if src < 0:
        return
    for j in range(LANES):
        if live[j]:
            continue
        for r in range(N_BLOCK_ROWS):
            b[r * LANES + j] = b[r * LANES + src]
        for i in range(gains.shape[1]):
            gains[j, i] = gains[src, i]
            g[i * LANES + j] = g[i * LANES + src]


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


@inline_kernel
def _metrics_lanes(a, mc, t_s, ob, b):  # type: ignore[no-untyped-def]
    """groundstation.tuning.metrics.metrics_update for every lane, on rows: the
    accumulators ``a[A_* * LANES + lane]``, the errors, rotor speeds and clip flag from the
    outputs' block ``ob``. A finished lane's rows are updated too and never read again."""
    dt = mc[MC_DT]
    late = t_s >= 0.5 * mc[MC_DURATION]
    for i in range(6):
        step = mc[MC_STEP + i]
        band = SETTLING_BAND * abs(step)
        for j in range(LANES):
            e = ob[(O_ERR + i) * LANES + j]
            a[(A_ISE + i) * LANES + j] += e * e * dt
            if step != 0.0:
                if abs(e) > band:
                    a[(A_TS + i) * LANES + j] = t_s + dt
                v = e if step > 0.0 else -e
                if v > a[(A_MP + i) * LANES + j]:
                    a[(A_MP + i) * LANES + j] = v
            if late and abs(e) > a[(A_RES + i) * LANES + j]:
                a[(A_RES + i) * LANES + j] = abs(e)
    for j in range(LANES):
        d = b[(B_P + P_D) * LANES + j]
        power = 0.0
        for r in range(4):
            w = ob[(O_OMEGA + r) * LANES + j]
            if a[A_N * LANES + j] > 0.0:
                a[A_TV * LANES + j] += abs(w - a[(A_PREV + r) * LANES + j])
            a[(A_PREV + r) * LANES + j] = w
            power += d * w * w * w
        a[A_ENERGY * LANES + j] += power * dt
        a[A_SAT * LANES + j] += ob[O_SAT * LANES + j] * dt
        a[A_N * LANES + j] += 1.0


@noalloc_kernel
def _control_tick(b, live, gains, g, vector, cfg, ref, t_s, work, mc):  # type: ignore[no-untyped-def]
    """The control tick at ``t_s``: the paper's controller and the metrics on the lanes'
    rows (``vector``, groundstation.tuning.control_lanes), or controller_update and the
    metrics lane by lane."""
    xl, cstate, o, acc, ref_, ob, cw, ab = work
    if vector:
        control_lanes(b, g, cfg, ref, ob, cw)
        _metrics_lanes(ab, mc, t_s, ob, b)
    else:
        _control_lanes(b, live, gains, cfg, ref, t_s, xl, cstate, o, acc, mc)


@noalloc_kernel
def _lane_rows(b, ob, ab, vector, xl, o, acc, lanes):  # type: ignore[no-untyped-def]
    """After a vector tick: the state, outputs and accumulators of the first ``lanes``
    lanes as rows of xl, o and acc (the trace's, and metrics_finish's)."""
    if not vector:
        return
    for j in range(lanes):
        for i in range(N_STATE):
            xl[j, i] = b[(B_X + i) * LANES + j]
        for i in range(N_OUT):
            o[j, i] = ob[i * LANES + j]
        for i in range(N_ACC):
            acc[j, i] = ab[i * LANES + j]


@noalloc_kernel
def _fly_block(b, live, gains, g, vector, cfg, table, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
               work, out, trace):
    """Fly the block's live lanes; metrics rows into ``out[j]``, lane 0's trace into
    ``trace`` (its rows, if any). ``gains``: (LANES, N_GAINS), ``g`` the same as a block of
    rows; ``vector``: the paper's controller (control_lanes.lanes_control_fits);
    ``work``: :func:`_block_work`'s scratch. Returns the control ticks lane 0 flew."""
    xl, cstate, o, acc, ref, ob, cw, ab = work
    dt_ctrl = steps_per_ctrl * dt_phys_s
    n_ctrl = int(round(mc[MC_DURATION] / dt_ctrl))
    shared = _shared_scale(b)
    k_done = 0
    for k in range(n_ctrl):
        t = k * dt_ctrl
        reference_at(table, t, ref)
        _control_tick(b, live, gains, g, vector, cfg, ref, t, work, mc)
        if k < trace.shape[0]:
            _lane_rows(b, ob, ab, vector, xl, o, acc, 1)
            _trace_row(trace, k, t, xl, ref, o)
        if live[0]:
            k_done = k + 1
        for j in range(steps_per_ctrl):
            rk4_lanes(b, t + j * dt_phys_s, dt_phys_s, shared)
        n_live = _check_lanes(b, live, ref, t + dt_ctrl, xl, acc, ab, vector, mc, out)
        if n_live == 0:
            break
        if n_live < LANES:
            _park(b, live, gains, g)
    _lane_rows(b, ob, ab, vector, xl, o, acc, LANES)
    for j in range(LANES):
        if live[j]:
            metrics_finish(acc[j], mc, False, math.nan, out[j])
    return k_done


@kernel
def _block_work():  # type: ignore[no-untyped-def]
    """A block's scratch: the plant block, the live flags, the gains as rows and as a block,
    and (xl, cstate, o, acc, ref, the outputs' block, control_lanes' scratch, the
    accumulators' block)."""
    return (np.zeros(N_BLOCK_ROWS * LANES), np.zeros(LANES, dtype=np.bool_),
            np.zeros((LANES, N_GAINS)), np.zeros(N_GAINS * LANES),
            (np.zeros((LANES, N_STATE)), np.zeros((LANES, N_CSTATE)), np.zeros((LANES, N_OUT)),
             np.zeros((LANES, N_ACC)), np.zeros(N_REF), np.zeros(N_OUT * LANES),
             np.zeros(N_CONTROL_WORK * LANES), np.zeros(N_ACC * LANES)))


@noalloc_kernel
def _fill_gains(gains, g, j, row):  # type: ignore[no-untyped-def]
    """Lane j flies the gains ``row`` (N_GAINS)."""
    for i in range(N_GAINS):
        gains[j, i] = row[i]
        g[i * LANES + j] = row[i]


@kernel
def rollout_one_lanes(gains, cfg, p, dist, table, x0, mc, steps_per_ctrl, dt_phys_s, vector,  # type: ignore[no-untyped-def]
                      out, trace):
    """:func:`groundstation.tuning.rollout.rollout_one` in lane 0 of a block (the other
    lanes its copies), ``vector`` as :func:`_fly_block` takes it: the candidate's batch
    numbers."""
    b, live, g2, g, work = _block_work()
    for j in range(LANES):
        _fill_lane(b, j, x0, p, dist)
        _fill_gains(g2, g, j, gains)
    live[0] = True
    rows = np.zeros((LANES, N_METRICS))
    n = _fly_block(b, live, g2, g, vector, cfg, table, mc, steps_per_ctrl, dt_phys_s, work,
                   rows, trace)
    out[:] = rows[0]
    return n


@parallel_kernel
def rollout_lanes_batch(gains_n, cfg, p_n, dist_n, table, x0, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
                        vector, rows, out_n):
    """Rows ``rows`` of gains_n (N, 18) flown LANES at a time, each with its airframe
    p_n[i] and disturbance dist_n[i]; metrics into out_n[i]. Blocks run in parallel."""
    no_trace = np.zeros((0, N_TRACE))
    n_blocks = (rows.shape[0] + LANES - 1) // LANES
    for blk in prange(n_blocks):
        first = blk * LANES
        n = min(LANES, rows.shape[0] - first)
        b, live, g2, g, work = _block_work()
        for j in range(LANES):
            i = rows[first + min(j, n - 1)]  # the spare lanes: copies
            _fill_lane(b, j, x0, p_n[i], dist_n[i])
            _fill_gains(g2, g, j, gains_n[i])
            live[j] = j < n
        block_out = np.zeros((LANES, N_METRICS))
        _fly_block(b, live, g2, g, vector, cfg, table, mc, steps_per_ctrl, dt_phys_s, work,
                   block_out, no_trace)
        for j in range(n):
            out_n[rows[first + j]] = block_out[j]
