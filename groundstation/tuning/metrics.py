"""Flight metrics (docs/architecture.md section 6) as streaming accumulators, written once.

The batched rollout feeds :func:`metrics_update` one control tick at a time (no trace kept),
and :func:`metrics_from_trace` replays a recorded flight (an FC log) through the very same
function, so offline and SITL numbers are computed identically.

Per axis (roll, pitch, yaw, x, y, z): ISE = sum e^2 dt (rad^2 s or m^2 s), RMS =
sqrt(ISE / duration), 2 % settling time and overshoot Mp (%) for axes given a step, and the
residual error (peak |e| over the second half of the run). Whole run: control total variation
(sum of |change| of the four rotor commands, rad/s: chattering), rotor energy (integral of
d omega^3 over the four rotors, J), time with a rotor command clipped (s). Fitness F = sum of
the six ISEs (eq 53), plus the graded divergence penalty of docs/architecture.md section 7.

Chattering beyond the control TV, from a recorded trace: :func:`chattering_from_trace`
(share of rotor-command power above 20 Hz; sign changes of the sliding surfaces per second).

Flown on an estimate (groundstation.tuning.rollout_sensors), the errors above are those of
the TRUE state (:func:`true_errors`: the controller's own are against its estimate), and
:func:`estimation_update` adds the estimation error each tick: RMS over the scored window
of the position error (m), the velocity error (m/s) and the attitude error (deg: the angle
of the rotation from the estimated to the true attitude). NaN when flown on the truth.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from common.jit import kernel, noalloc_kernel
from common.state_layout import X_DX, X_PHI, X_PSI, X_THETA, X_X, X_Y, X_Z
from fc.core.control import (
    AX_PHI,
    AX_PSI,
    AX_THETA,
    AX_X,
    AX_Y,
    AX_Z,
    O_PHI_D,
    O_THETA_D,
    R_POS,
    R_YAW,
    quat_from_euler,
    wrap_pi,
)

FloatArray = npt.NDArray[np.float64]

AXIS_NAMES = ("roll", "pitch", "yaw", "x", "y", "z")
SETTLING_BAND = 0.02
DIVERGENCE_PENALTY = 1000.0
"""F of a run that diverges at once is 2x this, one that diverges at the very end ~1x: a graded
penalty, so a swarm in an almost everywhere unstable space still has a slope to follow."""

# Metric configuration: step size per axis (0 = no step), run duration, control period.
MC_STEP, MC_DURATION, MC_DT = 0, 6, 7
N_MC = 8

# Accumulator layout.
A_ISE, A_TS, A_MP, A_RES = 0, 6, 12, 18
A_TV, A_ENERGY, A_SAT, A_N, A_PREV = 24, 25, 26, 27, 28
A_EST, A_N_EST = 32, 35  # squared estimation errors (position, velocity, attitude); count
N_ACC = 36

# Result layout (one row per run).
M_ISE, M_RMS, M_TS, M_MP, M_RES = 0, 6, 12, 18, 24
M_TV, M_ENERGY, M_SAT, M_DIVERGED, M_T_DIV, M_F, M_DURATION = 30, 31, 32, 33, 34, 35, 36
M_EST_POS, M_EST_VEL, M_EST_ATT = 37, 38, 39  # estimation RMS: m, m/s, deg (NaN: truth)
N_METRICS = 40


def metric_config(step: npt.ArrayLike, duration_s: float, dt_s: float) -> FloatArray:
    mc = np.zeros(N_MC, dtype=np.float64)
    mc[MC_STEP:MC_STEP + 6] = step
    mc[MC_DURATION] = duration_s
    mc[MC_DT] = dt_s
    return mc


@noalloc_kernel
def metrics_update(acc, mc, t_s, err, omega, saturated, drag_coeff):  # type: ignore[no-untyped-def]
    """Add one control tick at time ``t_s``: errors ``err`` (6), rotor commands ``omega`` (4,
    rad/s), ``saturated`` (1 if a rotor was clipped), rotor drag coefficient d (N m s^2)."""
    dt = mc[MC_DT]
    late = t_s >= 0.5 * mc[MC_DURATION]
    for i in range(6):
        e = err[i]
        acc[A_ISE + i] += e * e * dt
        step = mc[MC_STEP + i]
        if step != 0.0:
            if abs(e) > SETTLING_BAND * abs(step):
                acc[A_TS + i] = t_s + dt
            v = e if step > 0.0 else -e
            if v > acc[A_MP + i]:
                acc[A_MP + i] = v
        if late and abs(e) > acc[A_RES + i]:
            acc[A_RES + i] = abs(e)
    power = 0.0
    for j in range(4):
        w = omega[j]
        if acc[A_N] > 0.0:
            acc[A_TV] += abs(w - acc[A_PREV + j])
        acc[A_PREV + j] = w
        power += drag_coeff * w * w * w
    acc[A_ENERGY] += power * dt
    acc[A_SAT] += saturated * dt
    acc[A_N] += 1.0


@noalloc_kernel
def metrics_finish(acc, mc, diverged, t_div_s, out):  # type: ignore[no-untyped-def]
    """Fill a result row ``out`` (N_METRICS) from the accumulators."""
    dt = mc[MC_DT]
    duration = acc[A_N] * dt
    t_end = duration
    f = 0.0
    for i in range(6):
        ise = acc[A_ISE + i]
        out[M_ISE + i] = ise
        out[M_RMS + i] = math.sqrt(ise / duration) if duration > 0.0 else math.nan
        step = mc[MC_STEP + i]
        if step != 0.0:
            ts = acc[A_TS + i]
            # Still outside the band at the last sample: it never settled.
            out[M_TS + i] = math.inf if (ts >= t_end - 0.5 * dt or diverged) else ts
            out[M_MP + i] = 100.0 * acc[A_MP + i] / abs(step)
        else:
            out[M_TS + i] = math.nan
            out[M_MP + i] = math.nan
        out[M_RES + i] = acc[A_RES + i]
        f += ise
    out[M_TV] = acc[A_TV]
    out[M_ENERGY] = acc[A_ENERGY]
    out[M_SAT] = acc[A_SAT]
    out[M_DIVERGED] = 1.0 if diverged else 0.0
    out[M_T_DIV] = t_div_s if diverged else math.nan
    total = mc[MC_DURATION]
    if diverged:
        f += DIVERGENCE_PENALTY * (1.0 + max(total - t_div_s, 0.0) / total)
    out[M_F] = f
    out[M_DURATION] = duration
    n_est = acc[A_N_EST]
    out[M_EST_POS] = math.sqrt(acc[A_EST] / n_est) if n_est > 0.0 else math.nan
    out[M_EST_VEL] = math.sqrt(acc[A_EST + 1] / n_est) if n_est > 0.0 else math.nan
    out[M_EST_ATT] = math.degrees(math.sqrt(acc[A_EST + 2] / n_est)) if n_est > 0.0 else math.nan


@noalloc_kernel
def true_errors(x, ref, o, err):  # type: ignore[no-untyped-def]
    """The tracking errors of the true state ``x`` (12+) against the reference ``ref`` and the
    desired roll and pitch the controller formed (``o``, fc.core.control's output), into
    ``err`` (6): as fc.core.control forms its own from the state it is given."""
    err[AX_PHI] = x[X_PHI] - o[O_PHI_D]
    err[AX_THETA] = x[X_THETA] - o[O_THETA_D]
    err[AX_PSI] = wrap_pi(x[X_PSI] - ref[R_YAW])
    err[AX_X] = x[X_X] - ref[R_POS]
    err[AX_Y] = x[X_Y] - ref[R_POS + 1]
    err[AX_Z] = x[X_Z] - ref[R_POS + 2]


@noalloc_kernel
def attitude_error_rad(x_true, x_est):  # type: ignore[no-untyped-def]
    """The angle (rad) of the rotation between two Euler ZYX attitudes (x[X_EULER])."""
    a0, a1, a2, a3 = quat_from_euler(x_true[X_PHI], x_true[X_THETA], x_true[X_PSI])
    b0, b1, b2, b3 = quat_from_euler(x_est[X_PHI], x_est[X_THETA], x_est[X_PSI])
    d = abs(a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3)
    return 2.0 * math.acos(1.0 if d > 1.0 else d)


@noalloc_kernel
def estimation_update(acc, x_true, x_est):  # type: ignore[no-untyped-def]
    """Add one tick's estimation error: ``x_est`` (12, the controller's state) against the
    true state ``x_true`` (12+): position (x[X_POS]), velocity (x[X_VEL]), attitude."""
    dp = 0.0
    dv = 0.0
    for i in range(3):
        e = x_est[X_X + i] - x_true[X_X + i]
        dp += e * e
        e = x_est[X_DX + i] - x_true[X_DX + i]
        dv += e * e
    da = attitude_error_rad(x_true, x_est)
    acc[A_EST] += dp
    acc[A_EST + 1] += dv
    acc[A_EST + 2] += da * da
    acc[A_N_EST] += 1.0


@kernel
def metrics_from_trace(t_s, err, omega, saturated, mc, drag_coeff, out):  # type: ignore[no-untyped-def]
    """Metrics of a recorded run: t_s (n), err (n, 6), omega (n, 4), saturated (n)."""
    acc = np.zeros(N_ACC)
    for k in range(t_s.shape[0]):
        metrics_update(acc, mc, t_s[k], err[k], omega[k], saturated[k], drag_coeff)
    metrics_finish(acc, mc, False, math.nan, out)


@kernel
def estimation_from_trace(x_true, x_est, out):  # type: ignore[no-untyped-def]
    """The estimation columns (M_EST_*) of a recorded run: x_true, x_est (n, 12)."""
    acc = np.zeros(N_ACC)
    for k in range(x_true.shape[0]):
        estimation_update(acc, x_true[k], x_est[k])
    n = acc[A_N_EST]
    out[M_EST_POS] = math.sqrt(acc[A_EST] / n) if n > 0.0 else math.nan
    out[M_EST_VEL] = math.sqrt(acc[A_EST + 1] / n) if n > 0.0 else math.nan
    out[M_EST_ATT] = math.degrees(math.sqrt(acc[A_EST + 2] / n)) if n > 0.0 else math.nan


def metrics_dict(row: FloatArray) -> dict[str, float | dict[str, float]]:
    """A result row as a readable mapping (angles also in deg^2 s, as the paper's yaw row)."""
    out: dict[str, float | dict[str, float]] = {}
    deg2 = (180.0 / math.pi) ** 2
    for i, name in enumerate(AXIS_NAMES):
        ax = {"ise": float(row[M_ISE + i]), "rms": float(row[M_RMS + i]),
              "ts_s": float(row[M_TS + i]), "mp_pct": float(row[M_MP + i]),
              "residual": float(row[M_RES + i])}
        if i < AX_X:  # an angle
            ax["ise_deg2s"] = ax["ise"] * deg2
            ax["residual_deg"] = math.degrees(ax["residual"])
        out[name] = ax
    out["tv_radps"] = float(row[M_TV])
    out["energy_j"] = float(row[M_ENERGY])
    out["saturated_s"] = float(row[M_SAT])
    out["diverged"] = float(row[M_DIVERGED])
    out["t_diverged_s"] = float(row[M_T_DIV])
    out["F"] = float(row[M_F])
    out["duration_s"] = float(row[M_DURATION])
    out["est_pos_rms_m"] = float(row[M_EST_POS])
    out["est_vel_rms_mps"] = float(row[M_EST_VEL])
    out["est_att_rms_deg"] = float(row[M_EST_ATT])
    return out


# Chattering columns, computed from a flight's per-tick trace, not in the batched
# kernels (they keep no trace): one row of N_CHATTER beside the metrics row.
CH_HF_SHARE = 0  # share of the rotor commands' fluctuation power above the cut-off (0..1)
CH_SW_RATE = 1  # 6: sign changes of the sliding surface per second, roll .. z
N_CHATTER = 7
HF_CUTOFF_HZ = 20.0


def chattering_from_trace(t_s: npt.ArrayLike, omega: npt.ArrayLike, surface: npt.ArrayLike | None,
                          cutoff_hz: float = HF_CUTOFF_HZ, window: str = "late") -> FloatArray:
    """Chattering as the sliding-mode literature measures it, from a recorded run.

    ``t_s`` (n, control ticks, uniform), ``omega`` (n, 4) the rotor commands (rad/s),
    ``surface`` (n, 6) the sliding surfaces s = de + lambda e (None: not a sliding-mode
    controller, the rates are NaN). ``window``: "late", the second half of the run (the
    residual error's window: the steady state, not the start's transient), or "all".

    - High-frequency share: each rotor command over the window, its mean removed, times a
      Hann window; its periodogram |rfft|^2; the share is the power in bins above
      ``cutoff_hz``, summed over the four rotors, over the power in every bin but DC,
      summed likewise (0: all below the cut-off; NaN: a constant command). Frequency
      resolution 1 / window length; the Nyquist frequency is half the control rate.
    - Switching rate: per axis, the number of ticks at which sign(s) differs from its last
      non-zero sign, over the window's duration (sign changes per second)."""
    if cutoff_hz <= 0 or not math.isfinite(cutoff_hz):
        raise ValueError(f"chattering cut-off {cutoff_hz!r} Hz: expected a finite frequency > 0")
    if window not in ("late", "all"):
        raise ValueError(f"chattering window {window!r}: expected late or all")
    t = np.asarray(t_s, dtype=np.float64)
    w = np.asarray(omega, dtype=np.float64)
    out = np.full(N_CHATTER, math.nan)
    if t.shape[0] < 4:
        return out
    dt = float(t[1] - t[0])
    first = int(np.searchsorted(t, 0.5 * (t[0] + t[-1] + dt))) if window == "late" else 0
    seg = w[first:] - w[first:].mean(axis=0)
    n = seg.shape[0]
    spec = np.abs(np.fft.rfft(seg * np.hanning(n)[:, None], axis=0)) ** 2
    freq = np.fft.rfftfreq(n, dt)
    total = float(spec[1:].sum())
    if total > 0.0:
        out[CH_HF_SHARE] = float(spec[freq > cutoff_hz].sum()) / total
    if surface is not None:
        s = np.sign(np.asarray(surface, dtype=np.float64)[first:])
        span = n * dt
        for i in range(6):
            nz = s[:, i][s[:, i] != 0.0]
            out[CH_SW_RATE + i] = float(np.count_nonzero(nz[1:] != nz[:-1])) / span
    return out


def chattering_dict(row: FloatArray) -> dict[str, float | dict[str, float]]:
    """A chattering row as a readable mapping (hf_share; sign changes per second per axis)."""
    return {"hf_share": float(row[CH_HF_SHARE]), "hf_cutoff_hz": HF_CUTOFF_HZ,
            "switch_rate_hz": {name: float(row[CH_SW_RATE + i])
                               for i, name in enumerate(AXIS_NAMES)}}
