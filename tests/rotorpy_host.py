"""Host RotorPy's own PX4 vehicle (rotorpy.vehicles.px4_multirotor.PX4Multirotor, RotorPy
3.0.0, unmodified) for an autopilot: the simulator side of PX4's simulator interface, a
simulator no one here wrote.

    python tests/rotorpy_host.py --port 4560 --vehicle hummingbird --out truth.npz

PX4Multirotor listens on tcpin:127.0.0.1:PORT, waits for a HEARTBEAT, then each step sends
HIL_STATE_QUATERNION and HIL_SENSOR and waits up to 10 ms for HIL_ACTUATOR_CONTROLS
(../shared/ROTORPY.md). This script only builds it and steps it: ``--vehicle hummingbird``
is RotorPy's own hummingbird_params.py; ``--vehicle paper`` is the paper's quadrotor
(missions/airframes/paper-quad.parm) in RotorPy's parameter dict, its rotors turned from
PX4's FRD positions and KM into RotorPy's FLU positions and rotor directions (RotorPy has no
place for the paper's friction, drag or rotor inertia: they are left out).

``--ground rotorpy`` is RotorPy's ground contact; ``--ground plant`` turns it off and holds
the vehicle at rest on z = 0 while its rotors cannot lift it, as our plant's ground does
(sim_plant.dynamics.ground_contact), so a take-off is compared like with like. Every step's
true state is written to ``--out`` (npz: t_s, x_enu_m, v_enu_mps, q_xyzw, w_flu_radps,
rotor_radps) when the run ends (``--duration-s`` of sim time, SIGTERM, or the autopilot
gone).
"""

from __future__ import annotations

import argparse
import copy
import signal
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.airframe import airframe_from_params  # noqa: E402
from missions import read_airframe  # noqa: E402

INTEGRATORS = {"radau": "Radau", "rk45": "RK45"}  # solve_ivp's names


def paper_params() -> dict:
    """The paper's quadrotor in RotorPy's dict: Table I's mass and inertia, b as k_eta, d as
    k_m, eq 16's + layout turned from FRD into FLU, no aerodynamic coefficients."""
    from rotorpy.vehicles.hummingbird_params import quad_params as hb

    p = airframe_from_params(read_airframe("paper-quad"))
    q = copy.deepcopy(hb)
    q.update(mass=p.mass_kg, Ixx=p.ix_kgm2, Iyy=p.iy_kgm2, Izz=p.iz_kgm2, k_eta=p.b_ns2,
             k_m=p.d_nms2, rotor_speed_max=p.omega_max_radps, rotor_speed_min=0.0,
             c_Dx=0.0, c_Dy=0.0, c_Dz=0.0, k_d=0.0, k_z=0.0, k_h=0.0, k_flap=0.0)
    q["rotor_pos"] = {f"r{i + 1}": np.array([px, -py, 0.0]) for i, (px, py) in
                      enumerate(zip(p.rotor_px_m, p.rotor_py_m, strict=True))}
    # PX4's KM > 0: reaction torque +z FRD; RotorPy's direction +1: torque +z FLU.
    q["rotor_directions"] = np.array([-np.sign(km) for km in p.rotor_km])
    return q


def vehicle_params(name: str, tau_s: float | None) -> dict:
    if name == "paper":
        q = paper_params()
        q["tau_m"] = 1e-6 if tau_s is None else tau_s  # RotorPy divides by it: > 0
    else:
        from rotorpy.vehicles.hummingbird_params import quad_params as hb

        q = copy.deepcopy(hb)
        if tau_s is not None:
            q["tau_m"] = tau_s
    return q


def count_missed_answers(vehicle) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Count the steps RotorPy flew without the autopilot's answer (its 10 ms wait ran out)
    and the time spent waiting, by wrapping its own fetch (its behaviour unchanged)."""
    missed = {"late": 0, "wait_s": 0.0}
    fetch = vehicle._fetch_latest_px4_control

    def counted(blocking: bool = True):  # type: ignore[no-untyped-def]
        t0 = time.monotonic()
        got = fetch(blocking)
        missed["wait_s"] += time.monotonic() - t0
        if got is None:
            missed["late"] += 1
        return got

    vehicle._fetch_latest_px4_control = counted
    return missed


def hold_on_ground(vehicle, state: dict, cmd_radps: np.ndarray) -> dict:  # type: ignore[no-untyped-def]
    """Our plant's ground: on or below z = 0, pushed back up; while the rotors cannot lift
    the vehicle, at rest and level where it stands."""
    if state["x"][2] > 0.0:
        return state
    state["x"][2] = 0.0
    state["v"][2] = max(state["v"][2], 0.0)
    w = np.clip(cmd_radps, 0.0, vehicle.rotor_speed_max)
    if vehicle.k_eta * float(np.sum(w * w)) <= vehicle.mass * vehicle.g:
        state["v"][:] = 0.0
        state["w"][:] = 0.0
        state["q"] = np.array([0.0, 0.0, 0.0, 1.0])
    return state


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, default=4560)
    ap.add_argument("--vehicle", choices=("hummingbird", "paper"), default="hummingbird")
    ap.add_argument("--aero", action=argparse.BooleanOptionalAction, default=True,
                    help="RotorPy's aerodynamics (parasitic and rotor drag, induced inflow, "
                         "translational lift)")
    ap.add_argument("--ground", choices=("rotorpy", "plant"), default="rotorpy")
    ap.add_argument("--tau-s", type=float, default=None, help="motor lag (default: the "
                    "vehicle's; the paper's: 1e-6 s, the shortest RotorPy accepts)")
    ap.add_argument("--integrator", choices=tuple(INTEGRATORS), default="radau",
                    help="PX4Multirotor's solve_ivp method: radau (its default: rtol 1e-3, "
                         "max_step 0.01) or rk45 (same tolerances; 4 x faster here, for "
                         "motor lags of 1 ms and more)")
    ap.add_argument("--sim-rate-hz", type=float, default=500.0)
    ap.add_argument("--duration-s", type=float, default=120.0, help="sim time to run")
    ap.add_argument("--out", type=Path, help="npz of the true state of every step")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    from rotorpy.vehicles.px4_multirotor import PX4Multirotor

    stop = {"flag": False, "connected": False}

    def on_term(*_: object) -> None:
        # Before an autopilot connects, RotorPy blocks in wait_heartbeat(): leave at once.
        if not stop["connected"]:
            raise SystemExit(0)
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_term)
    q = vehicle_params(a.vehicle, a.tau_s)
    print(f"READY port={a.port} vehicle={a.vehicle} aero={a.aero} ground={a.ground} "
          f"tau_m={q['tau_m']:g} integrator={a.integrator}", flush=True)
    vehicle = PX4Multirotor(q, aero=a.aero, enable_ground=a.ground == "rotorpy",
                            mavlink_url=f"tcpin:127.0.0.1:{a.port}",
                            integrator_kwargs={"method": INTEGRATORS[a.integrator], "rtol": 1e-3,
                                               "atol": 1e-6, "max_step": 0.01})
    missed = count_missed_answers(vehicle)
    stop["connected"] = True
    state = copy.deepcopy(vehicle.initial_state)
    dt = 1.0 / a.sim_rate_hz
    n = int(round(a.duration_s * a.sim_rate_hz))
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "v", "q", "w", "rotor_speeds")}
    times: list[float] = []
    zero = {"cmd_motor_speeds": np.zeros(vehicle.num_rotors)}
    wall0 = time.monotonic()
    print(f"HOST connected: {n} steps of {dt * 1e3:g} ms", flush=True)
    for _ in range(n):
        if stop["flag"]:
            break
        try:
            state = vehicle.step(state, zero, dt)
        except (ConnectionError, OSError) as exc:
            print(f"HOST autopilot gone: {exc!r}", flush=True)
            break
        if a.ground == "plant":
            state = hold_on_ground(vehicle, state, state["rotor_speeds"])
        times.append(vehicle.t)
        for k in rows:
            rows[k].append(np.array(state[k], dtype=float))
    wall = time.monotonic() - wall0
    print(f"HOST done: {len(times)} steps, {vehicle.t:.2f} s sim in {wall:.1f} s wall "
          f"({vehicle.t / max(wall, 1e-9):.2f} x real time); {missed['late']} steps without an "
          f"answer within RotorPy's 10 ms (flown with rotors at 0), answers waited "
          f"{missed['wait_s'] * 1e3:.0f} ms in all", flush=True)
    if a.out is not None:
        np.savez(a.out, t_s=np.array(times), x_enu_m=np.array(rows["x"]),
                 v_enu_mps=np.array(rows["v"]), q_xyzw=np.array(rows["q"]),
                 w_flu_radps=np.array(rows["w"]), rotor_radps=np.array(rows["rotor_speeds"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
