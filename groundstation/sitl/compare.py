"""Reading the FC's on-board log (.tlog) back into metrics and plots, and the offline run that
meets a flight.

The log's DEBUG_FLOAT_ARRAY "SMC" records (layout: fc.core.flightlog) are turned into the same
trace layout the offline rollout produces, and scored by the same metric kernel, so SITL and
offline numbers are computed identically.

Flown on the estimate (EKF2_EN 1), a record's state is the estimate and its errors are the
estimate's; the log also keeps each step's true state (the plant's STATE64, common.hil), so
``to_trace(..., truth=True)`` puts the true state and its errors
(groundstation.tuning.metrics ``true_errors``, as the offline rollouts on sensors score)
in the trace, and :func:`estimation_rms` the estimate's error against it.

The offline run of a flight on sensors (:func:`sensed_offline`) is the same flight to the
rounding: the whole timeline from sim t = 0 on the same sensor streams, the wire's rounding
of every sample and command, and the FC's inputs as MAVLink delivered them (parameters,
the hover's target and the mission items in float32 and integers), a mission planned when
and from where the FC planned it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from common import mavlink as ml
from common.airframe import P_D, QuadParams
from common.frames import Home, yaw_ned_to_enu
from common.hil import STATE64_NAME
from common.mavlink import read_tlog
from common.state_layout import X_PSI, X_X, X_Y, X_Z
from fc.core import flightlog
from fc.core.config import configs_from_params, estimator_config_from_params
from fc.core.control import (
    N_OUT,
    O_ERR,
    O_OMEGA,
    O_PHI_D,
    O_SAT,
    O_SURF,
    O_U,
    O_USW,
    ControllerConfig,
)
from fc.core.guidance import GuidanceConfig, Plan, hold_table, plan_mission, reference_at
from fc.core.mission_nav import nav_items
from groundstation.tuning.metrics import (
    N_METRICS,
    estimation_from_trace,
    metric_config,
    metrics_from_trace,
    true_errors,
)
from groundstation.tuning.rollout import N_TRACE, TR_OUT, TR_REF, TR_X, RunResult
from groundstation.tuning.scenarios import HOVER_TARGET_ENU_M, HOVER_YAW_RAD, Scenario
from groundstation.tuning.sim import Sensing, simulate
from missions import Mission, read_mission_file, validate_mission
from missions.wire import item_fields, item_from_wire
from sim_plant.wind import WindProfile

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FlightLog:
    """Every control tick of a log: sim time (s), the records (n, WIDTH), status texts (sim
    s, text: the record stamps are Unix time, sim time plus the flight's start), and
    the true state of each tick (n, 12; NaN where the log has no STATE64 of that time)."""

    t_s: FloatArray
    rows: FloatArray
    texts: list[tuple[float, str]]
    truth: FloatArray | None = None

    def column(self, name: str) -> FloatArray:
        return self.rows[:, flightlog.OFFSETS[name]]

    def first_tick(self, main_mode: int, sub_mode: int) -> int | None:
        """Index of the first tick flown armed in the given PX4 mode."""
        c = flightlog.columns(self.rows)
        hit = np.nonzero((c["armed"][:, 0] > 0.5) & (c["main_mode"][:, 0] == main_mode)
                         & (c["sub_mode"][:, 0] == sub_mode))[0]
        return int(hit[0]) if hit.size else None


def read_flight_log(path: str | Path) -> FlightLog:
    t: list[float] = []
    rows: list[tuple[float, ...]] = []
    raw_texts: list[tuple[int, str]] = []  # (record stamp, Unix us; text)
    truth_at: dict[int, tuple[float, ...]] = {}
    nan24 = (math.nan,) * 24
    truth: list[tuple[float, ...]] = []  # (hi, lo) float32 pairs, summed below
    epoch_us: int | None = None  # the Unix time of sim time 0 (common.mavlink.TlogWriter)
    for t_us, msg in read_tlog(path, flightlog.TLOG_TYPES):
        kind = msg.get_type()
        if kind == "DEBUG_FLOAT_ARRAY" and msg.name == flightlog.RECORD_NAME:
            if epoch_us is None:  # a record is stamped with its own sim time
                epoch_us = t_us - int(msg.time_usec)
            t.append(msg.time_usec * 1e-6)
            rows.append(msg.data[:flightlog.WIDTH])
            truth.append(truth_at.pop(int(msg.time_usec), nan24))
        elif kind == "DEBUG_FLOAT_ARRAY" and msg.name == STATE64_NAME:
            # (hi, lo) float32 pairs: the plant's float64 state (common.hil)
            truth_at[int(msg.time_usec)] = msg.data[:24]
        elif kind == "STATUSTEXT":
            raw_texts.append((t_us, str(msg.text)))
    if not rows:
        raise ValueError(f"{path}: no controller records ({flightlog.RECORD_NAME}) in this log")
    assert epoch_us is not None
    texts = [((stamp - epoch_us) * 1e-6, text) for stamp, text in raw_texts]  # sim s
    pairs = np.array(truth, dtype=np.float64)
    return FlightLog(np.array(t), np.array(rows, dtype=np.float64), texts,
                     pairs[:, 0::2] + pairs[:, 1::2])


def to_trace(log: FlightLog, start: int, n: int, truth: bool = False) -> FloatArray:
    """Ticks [start, start + n) in the rollout's trace layout, time from the first of them;
    ``truth``: the true state and its errors instead of the state the controller saw (the
    same when it flew the truth). ValueError if a tick has no true state in the log."""
    rows = log.rows[start:start + n]
    c = flightlog.columns(rows)
    tr = np.zeros((rows.shape[0], N_TRACE))
    tr[:, 0] = log.t_s[start:start + n] - log.t_s[start]
    tr[:, TR_X:TR_X + 12] = c["x"]
    tr[:, TR_REF:TR_REF + 12] = c["ref"]
    out = np.zeros((rows.shape[0], N_OUT))
    out[:, O_ERR:O_ERR + 6] = c["err"]
    out[:, O_SURF:O_SURF + 6] = c["surf"]
    out[:, O_USW:O_USW + 6] = c["usw"]
    out[:, O_U:O_U + 4] = c["u"]
    out[:, O_PHI_D:O_PHI_D + 2] = c["angles_d"]
    out[:, O_SAT] = c["sat"][:, 0]
    out[:, O_OMEGA:O_OMEGA + 4] = c["omega"]
    tr[:, TR_OUT:] = out
    if truth:
        x = _truth(log, start, n)
        tr[:, TR_X:TR_X + 12] = x
        ref = np.ascontiguousarray(c["ref"])
        for k in range(rows.shape[0]):
            true_errors(x[k], ref[k], out[k], tr[k, TR_OUT + O_ERR:TR_OUT + O_ERR + 6])
    return tr


def _truth(log: FlightLog, start: int, n: int) -> FloatArray:
    x = None if log.truth is None else log.truth[start:start + n]
    if x is None or not np.isfinite(x).all():
        raise ValueError("the log lacks the true state (STATE64) of some ticks: the plant "
                         "was started with --float32-state, or the log is not the FC's")
    return np.ascontiguousarray(x)


def estimation_rms(log: FlightLog, start: int, n: int, out: FloatArray) -> None:
    """The estimation columns (M_EST_*) of ``out`` for ticks [start, start + n): the state
    the controller saw against the true state."""
    est = np.ascontiguousarray(flightlog.columns(log.rows[start:start + n])["x"])
    estimation_from_trace(_truth(log, start, n), est, out)


def trace_metrics(trace: FloatArray, step: tuple[float, ...], duration_s: float, dt_s: float,
                  plant: QuadParams | None = None) -> FloatArray:
    """Metrics row of a trace (rollout layout), by the same kernel as the offline runs."""
    out = np.zeros(N_METRICS)
    mc = metric_config(step, duration_s, dt_s)
    drag = (plant or QuadParams()).as_array()[P_D]
    metrics_from_trace(np.ascontiguousarray(trace[:, 0]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_ERR:TR_OUT + O_ERR + 6]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_OMEGA:TR_OUT + O_OMEGA + 4]),
                       np.ascontiguousarray(trace[:, TR_OUT + O_SAT]), mc, drag, out)
    return out


def fly_sensing(sensors: str, estimator: str, seed: int, wind: str | None, turbulence: str,
                params: Mapping[str, float], t0_s: float) -> Sensing | None:
    """The offline run that meets a SITL flight on sensors (``quad-sitl --sensors ...``) whose
    scenario started at sim time ``t0_s``: the same profile, estimator (configured by the
    flight's parameters), seed and wind, the sensors' streams from sim t = 0 with the ground
    time ``t0_s`` before the scenario, the wire's rounding; None for the paper's
    idealised loop (ideal sensors, the truth, no wind), which the plain rollout meets."""
    w = tuple(float(v) for v in wind.split(",")) if wind else (0.0, 0.0, 0.0)
    turb: str | float = turbulence if turbulence in ("off", "light", "moderate", "severe") \
        else float(turbulence)
    profile = WindProfile(w, turb)  # type: ignore[arg-type]
    if sensors == "ideal" and estimator == "truth" and profile == WindProfile():
        return None
    return Sensing.from_params(params, profile=sensors, estimator=estimator, seed=seed,
                               wind=profile, align_s=t0_s, wire=True)


def sensed_scenario(scn: Scenario, log: FlightLog, start: int, window_s: float,
                    guidance: GuidanceConfig, sensing: Sensing, mission: Path | None = None,
                    estimate: FloatArray | None = None) -> tuple[Scenario, Sensing]:
    """The offline scenario and sensing that meet a flight on sensors scored over
    ``window_s`` from tick ``start``: flown from sim t = 0 (the disturbance's clock as the
    plant's); the hover's target as quad-sitl sent it; a ``mission`` planned as the FC
    planned it (its items as uploaded, :func:`as_uploaded`), from its estimate at the tick
    before the start, when MISSION_START came (the plant paused there), in sim time.

    That estimate: ``estimate`` (12; the offline run's own, :func:`estimate_before`, which is
    the FC's), else the log's record of it, in float32. A plan's timing can hang on the last
    bit of the yaw (guidance adds a minimum-length hold for a yaw item whose turn is one
    rounding error), so of that yaw and its neighbours the first whose plan reproduces the
    reference the FC logged is taken."""
    out = replace(scn, duration_s=window_s)
    if mission is None:
        if scn.name == "hover":  # its target as quad-sitl sent it: a float32 NED yaw
            yaw = yaw_ned_to_enu(float(np.float32(math.pi / 2 - HOVER_YAW_RAD)))
            out = replace(out, table=hold_table(HOVER_TARGET_ENU_M, yaw))
        return out, sensing
    x = log.column("x")[start - 1] if estimate is None else estimate
    pos = (float(x[X_X]), float(x[X_Y]), float(x[X_Z]))
    n = int(round(window_s / float(log.t_s[start] - log.t_s[start - 1])))
    logged = log.column("ref")[start:start + n]
    times = log.t_s[start:start + n]
    probe = np.linspace(0, logged.shape[0] - 1, min(64, logged.shape[0])).astype(int)
    up = down = float(x[X_PSI])
    yaws = [up]
    for _ in range(2):  # the outcome alternates with the yaw's last bit: both are tried
        up, down = float(np.nextafter(up, math.inf)), float(np.nextafter(down, -math.inf))
        yaws += [up, down]
    items = nav_items(as_uploaded(mission, sensing.home), sensing.home)
    best: tuple[float, Plan] | None = None
    for yaw in yaws:
        plan = plan_mission(items, pos, yaw, float(log.t_s[start - 1]), guidance)
        err = _reference_error(plan.table, logged, times, probe)
        if best is None or err < best[0]:
            best = (err, plan)
        if err < 1e-4:
            break
    assert best is not None
    return replace(out, table=best[1].table, plan=best[1]), replace(sensing, sim_clock=True)


def as_uploaded(path: Path, home: Home) -> Mission:
    """A mission file's items as the FC holds them after an upload: each through
    MISSION_ITEM_INT's bytes (float32 params and altitude, 1e-7 deg) and back (missions.wire,
    the one conversion both sides use), for a vehicle at ``home``."""
    mission, _home = read_mission_file(path)
    validate_mission(mission)
    gcs, fc = ml.MemoryLink.pair(255, 190, 1, 1)
    for seq, item in enumerate(mission):
        gcs.send(ml.mission_item_int(1, 1, seq, **item_fields(item)))
    return tuple(item_from_wire(msg, home.alt_m) for msg, _addr in fc.recv(0.0))


def as_sent(params: Mapping[str, float]) -> dict[str, float]:
    """A parameter set as the FC holds it after a load over MAVLink: each value float32."""
    return {k: float(np.float32(v)) for k, v in params.items()}


def sensed_offline(scn: Scenario, log: FlightLog, start: int, window_s: float,
                   params: Mapping[str, float], sensing: Sensing,
                   mission: Path | None = None) -> RunResult:
    """The offline run that meets a flight on sensors (:func:`fly_sensing`) scored over
    ``window_s`` from tick ``start``: the vehicle as the FC flew it (``params`` loaded over
    MAVLink, so float32), the scenario of :func:`sensed_scenario`."""
    vc = configs_from_params(as_sent(params))
    sensing = replace(sensing, ekf=estimator_config_from_params(as_sent(params)))
    dt = float(log.t_s[start] - log.t_s[start - 1])
    est = None if mission is None else estimate_before(scn, vc.gains, vc.ctrl, vc.plant,
                                                       sensing, dt)
    offline_scn, sensing = sensed_scenario(scn, log, start, window_s, vc.guidance, sensing,
                                           mission, est)
    return simulate(offline_scn, vc.gains, vc.ctrl, vc.plant, sensing=sensing)


def estimate_before(scn: Scenario, gains: FloatArray, ctrl: ControllerConfig,
                    plant: QuadParams, sensing: Sensing, dt_s: float) -> FloatArray:
    """The offline estimate (12, float64) at the tick before the scenario's start, which
    ``sensing`` sets: the state a mission was planned from."""
    before = replace(sensing, align_s=sensing.ground_s - dt_s)
    run = simulate(replace(scn, duration_s=dt_s), gains, ctrl, plant, sensing=before)
    assert run.estimate is not None
    return np.array(run.estimate[0], dtype=np.float64)


def _reference_error(table: FloatArray, logged: FloatArray, times: FloatArray,
                     ticks: npt.NDArray[np.int_]) -> float:
    """Largest difference between ``table``'s reference and the logged one at ``ticks``."""
    ref = np.zeros(logged.shape[1])
    worst = 0.0
    for k in ticks:
        reference_at(table, float(times[k]), ref)
        worst = max(worst, float(np.abs(ref - logged[k]).max()))
    return worst


def ise_agreement(sitl: FloatArray, offline: FloatArray) -> list[tuple[str, float, float, float]]:
    """Per axis (name, SITL ISE, offline ISE, relative difference)."""
    from groundstation.tuning.metrics import AXIS_NAMES, M_ISE

    rows = []
    for i, name in enumerate(AXIS_NAMES):
        a, b = float(sitl[M_ISE + i]), float(offline[M_ISE + i])
        rel = abs(a - b) / b if b > 0 else (0.0 if a == b else math.inf)
        rows.append((name, a, b, rel))
    return rows
