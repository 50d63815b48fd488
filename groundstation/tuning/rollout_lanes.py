"""Closed-loop rollouts of the paper's loop, LANES candidates side by side (sim_plant.lanes).

The same flight as :func:`groundstation.tuning.rollout.rollout_one` (its reference, its
divergence test, its metrics, in its order), with the plant (sim_plant.lanes), the paper's
controller (groundstation.tuning.control_lanes) and the metrics stepped for a block of
candidates at once; any other controller runs controller_update lane by lane.

Each lane flies its own candidate on its own clock: when one is lost or done, the next
candidate of the block's share of the batch takes its lane from t = 0, so a batch in which
most candidates diverge early (a tuner's first generations) keeps its lanes full. A
finished lane with none left to take flies on as a copy of a live one (never reaching the
ground's or libm's slow paths) until the block is done.

A candidate flies the same numbers alone (:func:`rollout_one_lanes`, the tuner's single
flight with its trace) or in any batch, in any order (:func:`rollout_lanes_batch`): nothing
of its neighbours reaches its numbers. Airframes outside the lanes (sim_plant.lanes
lane_fits) fly :mod:`groundstation.tuning.rollout`'s kernels; groundstation.tuning.sim
chooses.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from common.airframe import N_PARAMS, P_D
from common.jit import inline_kernel, kernel, noalloc_kernel, parallel_kernel
from common.state_layout import N_STATE, X_PHI, X_THETA, X_X, X_Y, X_Z
from fc.core.control import (
    N_CSTATE,
    N_GAINS,
    N_OUT,
    N_REF,
    O_ERR,
    O_OMEGA,
    O_SAT,
    R_POS,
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
from groundstation.tuning.rollout import ANGLE_LIMIT_RAD, N_TRACE, POSITION_ERROR_LIMIT_M
from sim_plant.lanes import B_DIST, B_OMEGA_CMD, B_P, B_T, B_X, LANES, N_BLOCK_ROWS, rk4_lanes
from sim_plant.params import N_DIST

BLOCKS_PER_THREAD = 1
"""Blocks per thread a batch is shared out into: fewer leave a block with more candidates
behind its tail (lanes idle while the last fly), more balance the threads."""

# The block's scratch (:func:`_block_work`), a tuple: the plant block; per lane its live
# flag, candidate (row of the batch; -1: none) and control tick; the gains as rows and as a
# block; the reference's block; per lane the state, controller state, outputs and
# accumulators as rows (controller_update's and metrics_finish's); the outputs' and the
# accumulators' blocks; control_lanes' scratch; per lane 1.0 if it left the flight.
W_B, W_LIVE, W_CAND, W_TICK, W_G2, W_G, W_R = 0, 1, 2, 3, 4, 5, 6
W_XL, W_CSTATE, W_O, W_ACC, W_OB, W_AB, W_CW, W_LOST = 7, 8, 9, 10, 11, 12, 13, 14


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
def _take(w, j, i, gains_n, p_n, dist_n, x0):  # type: ignore[no-untyped-def]
    """Candidate ``i`` of the batch takes lane j from t = 0: its plant, gains, a fresh
    controller state and fresh accumulators."""
    b, g2, g, ab = w[W_B], w[W_G2], w[W_G], w[W_AB]
    _fill_lane(b, j, x0, p_n[i], dist_n[i])
    for k in range(N_GAINS):
        g2[j, k] = gains_n[i, k]
        g[k * LANES + j] = gains_n[i, k]
    for k in range(N_CSTATE):
        w[W_CSTATE][j, k] = 0.0
    for k in range(N_ACC):
        w[W_ACC][j, k] = 0.0
        ab[k * LANES + j] = 0.0
    w[W_LIVE][j] = True
    w[W_CAND][j] = i
    w[W_TICK][j] = 0


@noalloc_kernel
def _park(w):  # type: ignore[no-untyped-def]
    """Each lane without a candidate flies on as a copy of a live one (its plant rows, gains
    and clock); nobody's numbers change, a lane's being its own."""
    b, live, tick, g2, g = w[W_B], w[W_LIVE], w[W_TICK], w[W_G2], w[W_G]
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
        for k in range(N_GAINS):
            g2[j, k] = g2[src, k]
            g[k * LANES + j] = g[k * LANES + src]
        tick[j] = tick[src]


@noalloc_kernel
def _refs_and_clocks(w, ref_table, dt_ctrl):  # type: ignore[no-untyped-def]
    """Each lane's reference (its row of ``ref_table``, the reference per control tick) into
    the reference's block and its time at this tick into the plant block's B_T row."""
    r, b, tick = w[W_R], w[W_B], w[W_TICK]
    last = ref_table.shape[0] - 1
    for j in range(LANES):
        k = min(tick[j], last)
        for i in range(N_REF):
            r[i * LANES + j] = ref_table[k, i]
        b[B_T * LANES + j] = tick[j] * dt_ctrl


@inline_kernel
def _metrics_lanes(a, mc, ob, b):  # type: ignore[no-untyped-def]
    """groundstation.tuning.metrics.metrics_update for every lane at its time (row B_T), on
    rows: the accumulators ``a[A_* * LANES + lane]``, the errors, rotor speeds and clip flag
    from the outputs' block ``ob``. A finished lane's rows are updated too and never read."""
    dt = mc[MC_DT]
    for i in range(6):
        step = mc[MC_STEP + i]
        band = SETTLING_BAND * abs(step)
        for j in range(LANES):
            t_s = b[B_T * LANES + j]
            e = ob[(O_ERR + i) * LANES + j]
            a[(A_ISE + i) * LANES + j] += e * e * dt
            if step != 0.0:
                if abs(e) > band:
                    a[(A_TS + i) * LANES + j] = t_s + dt
                v = e if step > 0.0 else -e
                if v > a[(A_MP + i) * LANES + j]:
                    a[(A_MP + i) * LANES + j] = v
            if t_s >= 0.5 * mc[MC_DURATION] and abs(e) > a[(A_RES + i) * LANES + j]:
                a[(A_RES + i) * LANES + j] = abs(e)
    for j in range(LANES):
        d = b[(B_P + P_D) * LANES + j]
        power = 0.0
        for k in range(4):
            w = ob[(O_OMEGA + k) * LANES + j]
            if a[A_N * LANES + j] > 0.0:
                a[A_TV * LANES + j] += abs(w - a[(A_PREV + k) * LANES + j])
            a[(A_PREV + k) * LANES + j] = w
            power += d * w * w * w
        a[A_ENERGY * LANES + j] += power * dt
        a[A_SAT * LANES + j] += ob[O_SAT * LANES + j] * dt
        a[A_N * LANES + j] += 1.0


@noalloc_kernel
def _control_one_by_one(w, cfg, ref_table, mc):  # type: ignore[no-untyped-def]
    """controller_update and metrics_update lane by lane (any controller), on each live
    lane's state gathered into its row."""
    b, live, tick = w[W_B], w[W_LIVE], w[W_TICK]
    xl, cstate, o, acc = w[W_XL], w[W_CSTATE], w[W_O], w[W_ACC]
    last = ref_table.shape[0] - 1
    for j in range(LANES):
        if not live[j]:
            continue
        for i in range(N_STATE):
            xl[j, i] = b[(B_X + i) * LANES + j]
        controller_update(w[W_G2][j], cfg, ref_table[min(tick[j], last)], xl[j], cstate[j],
                          o[j])
        metrics_update(acc[j], mc, b[B_T * LANES + j], o[j, O_ERR:O_ERR + 6],
                       o[j, O_OMEGA:O_OMEGA + 4], o[j, O_SAT], b[(B_P + P_D) * LANES + j])
        for i in range(4):
            b[(B_OMEGA_CMD + i) * LANES + j] = o[j, O_OMEGA + i]


@noalloc_kernel
def _control_tick(w, vector, cfg, ref_table, mc):  # type: ignore[no-untyped-def]
    """The control tick of every lane at its time: the paper's controller and the metrics on
    the lanes' rows (``vector``, control_lanes.lanes_control_fits), or any controller and
    the metrics lane by lane."""
    if vector:
        control_lanes(w[W_B], w[W_G], cfg, w[W_R], w[W_OB], w[W_CW])
        _metrics_lanes(w[W_AB], mc, w[W_OB], w[W_B])
    else:
        _control_one_by_one(w, cfg, ref_table, mc)


@noalloc_kernel
def _rows_of_lane(w, vector, j):  # type: ignore[no-untyped-def]
    """Lane j's state, outputs and accumulators as its rows of xl, o and acc (after a
    vector tick, which keeps them as blocks)."""
    b, xl, o, acc = w[W_B], w[W_XL], w[W_O], w[W_ACC]
    for i in range(N_STATE):
        xl[j, i] = b[(B_X + i) * LANES + j]
    if vector:
        for i in range(N_OUT):
            o[j, i] = w[W_OB][i * LANES + j]
        for i in range(N_ACC):
            acc[j, i] = w[W_AB][i * LANES + j]


@noalloc_kernel
def _trace_row(trace, w, vector, ref_table, dt_ctrl):  # type: ignore[no-untyped-def]
    """Lane 0's row of its trace at this tick (rollout's TR_* layout), while it has one."""
    k = w[W_TICK][0]
    if w[W_CAND][0] != 0 or k >= trace.shape[0]:
        return
    _rows_of_lane(w, vector, 0)
    trace[k, 0] = k * dt_ctrl
    for i in range(N_STATE):
        trace[k, 1 + i] = w[W_XL][0, i]
    for i in range(N_REF):
        trace[k, 1 + N_STATE + i] = ref_table[k, i]
    for i in range(N_OUT):
        trace[k, 1 + N_STATE + N_REF + i] = w[W_O][0, i]


@noalloc_kernel
def _physics(w, steps_per_ctrl, dt_ctrl, dt_phys_s):  # type: ignore[no-untyped-def]
    """The plant's steps of one control period, each lane on its own clock."""
    b, tick = w[W_B], w[W_TICK]
    for s in range(steps_per_ctrl):
        for j in range(LANES):
            b[B_T * LANES + j] = tick[j] * dt_ctrl + s * dt_phys_s
        rk4_lanes(b, dt_phys_s)
    for j in range(LANES):
        tick[j] += 1


@inline_kernel
def _diverged_lanes(w):  # type: ignore[no-untyped-def]
    """rollout.state_diverged of every lane against its reference (the reference's block),
    as one vector loop: the flags into W_LOST (1.0: left the flight)."""
    b, r, flags = w[W_B], w[W_R], w[W_LOST]
    lim2 = POSITION_ERROR_LIMIT_M * POSITION_ERROR_LIMIT_M
    for j in range(LANES):
        bad = False
        for i in range(N_STATE):
            if not math.isfinite(b[(B_X + i) * LANES + j]):
                bad = True
        if (abs(b[(B_X + X_PHI) * LANES + j]) > ANGLE_LIMIT_RAD
                or abs(b[(B_X + X_THETA) * LANES + j]) > ANGLE_LIMIT_RAD):
            bad = True
        ex = b[(B_X + X_X) * LANES + j] - r[R_POS * LANES + j]
        ey = b[(B_X + X_Y) * LANES + j] - r[(R_POS + 1) * LANES + j]
        ez = b[(B_X + X_Z) * LANES + j] - r[(R_POS + 2) * LANES + j]
        if ex * ex + ey * ey + ez * ez > lim2:
            bad = True
        flags[j] = 1.0 if bad else 0.0


@noalloc_kernel
def _finish_lanes(w, vector, mc, n_ctrl, dt_ctrl, out_n):  # type: ignore[no-untyped-def]
    """Each live lane's candidate that left the flight in this tick or flew its last: its
    metrics row into ``out_n``, its lane freed. The reference's block still holds the tick
    just flown. Returns (the ticks lane 0's first candidate flew if it finished here, else
    -1; the number finished)."""
    live, cand, tick = w[W_LIVE], w[W_CAND], w[W_TICK]
    _diverged_lanes(w)
    done0 = -1
    n_done = 0
    for j in range(LANES):
        diverged = w[W_LOST][j] > 0.5
        if not live[j] or not (diverged or tick[j] >= n_ctrl):
            continue
        _rows_of_lane(w, vector, j)
        t_div = (tick[j] - 1) * dt_ctrl + dt_ctrl if diverged else math.nan
        metrics_finish(w[W_ACC][j], mc, diverged, t_div, out_n[cand[j]])
        if j == 0 and cand[0] == 0:
            done0 = tick[0]
        live[j] = False
        cand[j] = -1
        n_done += 1
    return done0, n_done


@noalloc_kernel
def _fly_block(w, vector, cfg, ref_table, mc, steps_per_ctrl, dt_phys_s, queue, flight,  # type: ignore[no-untyped-def]
               out_n, trace):
    """Fly the candidates ``queue`` (rows of the batch ``flight`` = (gains_n, p_n, dist_n,
    x0)) through the block ``w``, LANES at a time, each lane taking the next as its last is
    done; metrics rows into ``out_n``; the first candidate's trace, if ``trace`` has rows.
    Returns the ticks the first candidate flew."""
    gains_n, p_n, dist_n, x0 = flight
    dt_ctrl = steps_per_ctrl * dt_phys_s
    n_ctrl = ref_table.shape[0]
    nxt = 0
    for j in range(LANES):
        if nxt < queue.shape[0]:
            _take(w, j, queue[nxt], gains_n, p_n, dist_n, x0)
            nxt += 1
    _park(w)
    k_first = 0
    for _ in range(queue.shape[0] * n_ctrl + 1):  # every pass flies one tick of a live lane
        _refs_and_clocks(w, ref_table, dt_ctrl)
        _control_tick(w, vector, cfg, ref_table, mc)
        if trace.shape[0] > 0:
            _trace_row(trace, w, vector, ref_table, dt_ctrl)
        _physics(w, steps_per_ctrl, dt_ctrl, dt_phys_s)
        done, n_done = _finish_lanes(w, vector, mc, n_ctrl, dt_ctrl, out_n)
        if done >= 0:
            k_first = done
        n_live = 0
        for j in range(LANES):
            if not w[W_LIVE][j] and nxt < queue.shape[0]:
                _take(w, j, queue[nxt], gains_n, p_n, dist_n, x0)
                nxt += 1
            n_live += 1 if w[W_LIVE][j] else 0
        if n_live == 0:
            break
        if n_done > 0 and n_live < LANES:
            _park(w)  # the idle lanes follow a live one (perhaps copies of one just done)
    return k_first


def blocks_for(n: int) -> int:
    """The blocks a batch of ``n`` candidates is shared out into: BLOCKS_PER_THREAD per
    thread, none with fewer than LANES candidates."""
    return max(1, min((n + LANES - 1) // LANES, BLOCKS_PER_THREAD * numba.get_num_threads()))


@kernel
def _block_work():  # type: ignore[no-untyped-def]
    """A block's scratch, the W_* tuple."""
    return (np.zeros(N_BLOCK_ROWS * LANES), np.zeros(LANES, dtype=np.bool_),
            np.full(LANES, -1, dtype=np.int64), np.zeros(LANES, dtype=np.int64),
            np.zeros((LANES, N_GAINS)), np.zeros(N_GAINS * LANES), np.zeros(N_REF * LANES),
            np.zeros((LANES, N_STATE)), np.zeros((LANES, N_CSTATE)), np.zeros((LANES, N_OUT)),
            np.zeros((LANES, N_ACC)), np.zeros(N_OUT * LANES), np.zeros(N_ACC * LANES),
            np.zeros(N_CONTROL_WORK * LANES), np.zeros(LANES))


@kernel
def reference_table(table, mc, dt_ctrl):  # type: ignore[no-untyped-def]
    """The reference at every control tick of the flight (rows k: t = k dt_ctrl), as
    rollout_one reads it tick by tick."""
    n_ctrl = int(round(mc[MC_DURATION] / dt_ctrl))
    refs = np.zeros((n_ctrl, N_REF))
    for k in range(n_ctrl):
        reference_at(table, k * dt_ctrl, refs[k])
    return refs


@kernel
def rollout_one_lanes(gains, cfg, p, dist, table, x0, mc, steps_per_ctrl, dt_phys_s, vector,  # type: ignore[no-untyped-def]
                      out, trace):
    """:func:`groundstation.tuning.rollout.rollout_one` in a block of one candidate (the
    other lanes its copies): the same arguments and ``vector``, the candidate's batch
    numbers; returns the control ticks flown."""
    refs = reference_table(table, mc, steps_per_ctrl * dt_phys_s)
    flight = (gains.reshape((1, gains.shape[0])), p.reshape((1, p.shape[0])),
              dist.reshape((1, dist.shape[0])), x0)
    rows = np.zeros((1, N_METRICS))
    n = _fly_block(_block_work(), vector, cfg, refs, mc, steps_per_ctrl, dt_phys_s,
                   np.zeros(1, dtype=np.int64), flight, rows, trace)
    out[:] = rows[0]
    return n


@parallel_kernel
def rollout_lanes_batch(gains_n, cfg, p_n, dist_n, table, x0, mc, steps_per_ctrl, dt_phys_s,  # type: ignore[no-untyped-def]
                        vector, rows, n_blocks, out_n):
    """Rows ``rows`` of gains_n (N, 18) flown LANES at a time, each with its airframe
    p_n[i] and disturbance dist_n[i]; metrics into out_n[i]. The rows are shared out in
    contiguous parts, one block each (:func:`blocks_for`), over the threads."""
    refs = reference_table(table, mc, steps_per_ctrl * dt_phys_s)
    no_trace = np.zeros((0, N_TRACE))
    n = rows.shape[0]
    part = (n + n_blocks - 1) // n_blocks
    flight = (gains_n, p_n, dist_n, x0)
    for blk in prange(n_blocks):
        queue = rows[min(blk * part, n):min((blk + 1) * part, n)]
        if queue.shape[0] > 0:
            _fly_block(_block_work(), vector, cfg, refs, mc, steps_per_ctrl, dt_phys_s, queue,
                       flight, out_n, no_trace)
