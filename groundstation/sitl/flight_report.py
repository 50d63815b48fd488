"""`quad-sitl fly` after the flight: the FC's log set against the offline run of the same
scenario on the same window, and the report (Table III layout, the ISE agreement, plots,
report.json).

The comparison window starts at the first tick flown in the scenario's mode and lasts the
scenario's duration, or ends at the disarm after the landing if that comes first; the
offline run is scored on the same window, with the disturbance the plant applied (its clock
had run to the scenario's start before it). Flown on sensors, the offline run is the whole
timeline from sim t = 0 on the same sensor streams (groundstation.sitl.compare).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt
from rich.console import Console

from common.errors import QuadError
from common.mavlink.modes import MISSION, OFFBOARD
from fc.core.config import VehicleConfig
from groundstation.report.table3 import divergence_message, record, table3
from groundstation.sitl.compare import (
    FlightLog,
    estimation_rms,
    fly_sensing,
    ise_agreement,
    read_flight_log,
    sensed_offline,
    to_trace,
    trace_metrics,
)
from groundstation.tuning.metrics import M_EST_ATT, M_EST_POS, M_EST_VEL
from groundstation.tuning.scenarios import Scenario
from groundstation.tuning.sim import simulate
from sim_plant.params import Disturbance

FloatArray = npt.NDArray[np.float64]

ISE_AGREEMENT = 0.05
"""The largest relative ISE difference on any axis for SITL and offline to agree."""


@dataclass(frozen=True)
class FlySetup:
    """What `quad-sitl fly` was asked to fly: the gain file and every parameter it sets, the
    vehicle they configure (fc.core.config), the scenario and its mission file (the hover's
    shipped one is not flown), the disturbance, what the FC flies on, where the report goes."""

    gains_path: str
    params: dict[str, float]
    vehicle: VehicleConfig
    scenario: Scenario
    mission: Path
    disturbance: str
    sensors: str
    estimator: str
    sensor_seed: int
    wind: str | None
    turbulence: str
    report_dir: Path

    @property
    def is_hover(self) -> bool:
        """The hover: flown as an offboard step, not as a mission."""
        return self.scenario.name == "hover"


@dataclass(frozen=True)
class Flown:
    """What a SITL flight left: the FC's log (.tlog), its status texts (and those at
    CRITICAL or worse: failsafes, crashes), the wall time (s) of the whole run and of the
    scenario's run to the disarm, and the lockstep wait used."""

    log_path: str
    statustexts: list[str]
    wall_s: float
    flight_wall_s: float
    lockstep_wait: str
    alerts: tuple[str, ...] = ()


@dataclass(frozen=True)
class Comparison:
    """The flight's log and its metrics on the comparison window (``n`` ticks from tick
    ``start``, ``window_s`` long) beside the offline run's, and their ISE agreement per axis
    (name, SITL ISE, offline ISE, relative difference)."""

    log: FlightLog
    start: int
    window_s: float
    trace: FloatArray
    sitl: FloatArray
    offline: FloatArray
    agreement: list[tuple[str, float, float, float]]

    @property
    def t0_s(self) -> float:
        """Sim time of the scenario's start (the plant's clock had run this long)."""
        return float(self.log.t_s[self.start])

    @property
    def worst(self) -> float:
        return max(rel for *_, rel in self.agreement)

    @property
    def verdict(self) -> str:
        return "agree" if self.worst <= ISE_AGREEMENT else "DISAGREE"


def compare_with_offline(setup: FlySetup, flown: Flown) -> Comparison:
    """Read the flight's log, score its comparison window, and fly the offline run that
    meets it on the same window."""
    log = read_flight_log(flown.log_path)
    start = log.first_tick(*(OFFBOARD if setup.is_hover else MISSION))
    if start is None:
        raise QuadError(f"{flown.log_path}: the flight never entered its scenario mode")
    scn, vc = setup.scenario, setup.vehicle
    dt = vc.ctrl.dt_s
    armed = log.column("armed")[start:, 0] > 0.5
    flown_ticks = int(np.argmin(armed)) if not armed.all() else armed.size
    n = min(int(round(scn.duration_s / dt)), flown_ticks)
    t0 = float(log.t_s[start])
    sensing = fly_sensing(setup.sensors, setup.estimator, setup.sensor_seed, setup.wind,
                          setup.turbulence, setup.params, t0)
    trace = to_trace(log, start, n, truth=sensing is not None)
    window_s = n * dt
    sitl_m = trace_metrics(trace, scn.step, window_s, dt)
    dist = scn.disturbance
    if sensing is None:
        offline = simulate(replace(scn, duration_s=window_s, disturbance=Disturbance(
            dist.kind, dist.amplitude, dist.freq_radps, t0)), vc.gains, vc.ctrl, vc.plant)
    else:  # on sensors: the whole timeline from sim t = 0, the sensors' streams with it
        if setup.estimator == "ekf":
            estimation_rms(log, start, n, sitl_m)
        offline = sensed_offline(scn, log, start, window_s, setup.params, sensing,
                                 None if scn.plan is None else setup.mission)
    return Comparison(log, start, window_s, trace, sitl_m, offline.metrics,
                      ise_agreement(sitl_m, offline.metrics))


def print_comparison(setup: FlySetup, comparison: Comparison, console: Console) -> None:
    """The Table III layout of both runs, the estimation RMS on the EKF, the ISE per axis
    and the verdict."""
    sitl_m, offline_m = comparison.sitl, comparison.offline
    table3({"SITL (FC log)": sitl_m, "offline": offline_m}, setup.scenario.name, console)
    if setup.estimator == "ekf":
        for label, m in (("SITL", sitl_m), ("offline", offline_m)):
            console.print(f"  {label} estimation RMS: position {m[M_EST_POS]:.4f} m, velocity "
                          f"{m[M_EST_VEL]:.4f} m/s, attitude {m[M_EST_ATT]:.3f} deg")
    for name, s_ise, o_ise, rel in comparison.agreement:
        console.print(f"  ISE {name:5s} SITL {s_ise:.6g}  offline {o_ise:.6g}  "
                      f"difference {100 * rel:.2f} %")
    console.print(f"SITL and offline ISE {comparison.verdict}: worst axis "
                  f"{100 * comparison.worst:.2f} % (bound {100 * ISE_AGREEMENT:.0f} %)",
                  style="bold")


def write_report(setup: FlySetup, flown: Flown, comparison: Comparison,
                 console: Console) -> None:
    """The flight's plots and report.json in the report directory, and the lines saying
    how fast it flew and where the report is."""
    from groundstation.report.plots import plot_flight

    scn, log, report = setup.scenario, comparison.log, setup.report_dir
    files = plot_flight(comparison.trace, report / f"{scn.name}-sitl.png",
                        f"SITL {scn.name}, gains {Path(setup.gains_path).stem}, "
                        f"disturbance {setup.disturbance}")
    (report / "report.json").write_text(json.dumps(_report_doc(setup, flown, comparison),
                                                   indent=2))
    armed_ticks = np.nonzero(log.column("armed")[:, 0] > 0.5)[0]
    # From the scenario's start (after any EKF alignment, not timed) to the disarm:
    sim_flown_s = float(log.t_s[armed_ticks[-1]] - log.t_s[comparison.start]) \
        if armed_ticks.size else 0.0
    console.print(f"flight: {sim_flown_s:.1f} s simulated to the disarm in "
                  f"{flown.flight_wall_s:.2f} s wall ({sim_flown_s / flown.flight_wall_s:.1f} x "
                  f"real time, lockstep {flown.lockstep_wait}; {flown.wall_s:.1f} s with "
                  f"start-up and set-up); compared over {comparison.window_s:.2f} s from "
                  f"t = {comparison.t0_s:.3f} s; log {flown.log_path}")
    console.print(f"report: {report.resolve()} (report.json, " +
                  ", ".join(f.name for f in files) + ")")


def _report_doc(setup: FlySetup, flown: Flown, comparison: Comparison) -> dict[str, object]:
    return {"scenario": setup.scenario.name, "gains": str(setup.gains_path),
            "disturbance": setup.disturbance, "sensors": setup.sensors,
            "estimator": setup.estimator, "sensor_seed": setup.sensor_seed,
            "scenario_start_s": comparison.t0_s, "wall_s": flown.wall_s,
            "flight_wall_s": flown.flight_wall_s, "lockstep_wait": flown.lockstep_wait,
            "sim_s": float(comparison.log.t_s[-1]), "log": flown.log_path,
            "sitl": record(comparison.sitl), "offline": record(comparison.offline),
            "ise_rel_diff": {name: rel for name, _, _, rel in comparison.agreement},
            "verdict": comparison.verdict, "statustexts": flown.statustexts,
            "diverged": divergence_message(comparison.sitl)}
