"""Our FC on a simulator no one here wrote: RotorPy 3.0.0's own PX4Multirotor, unmodified,
hosted by tests/rotorpy_host.py, over PX4's simulator interface (TCP, HIL_SENSOR and
HIL_STATE_QUATERNION in, HIL_ACTUATOR_CONTROLS out, lockstep), driven by the tools a user
drives it with (`quad-sitl`, `quad-gcs`, MAVSDK).

- The paper's quadrotor in RotorPy (aerodynamics off, our plant's ground, 1 ms motor lag on
  both sides) flies the hover step with Table II's PSO gains: its ISE per position axis is
  within 10 % of our plant's offline run of the same airframe: the first check of plant,
  FC and wire by code no one here wrote.
- RotorPy's hummingbird, aerodynamics on, its own ground and 5 ms motor lag, stepping at
  250 Hz (PX4 Gazebo's rate): `quad-sitl up` with the airframe, the FC ticking at the
  simulator's rate, the circle mission through `quad-gcs` (moved to the simulator's home),
  landed within 0.5 m of the mission's landing point, never past 35 deg of tilt.
- MAVSDK takes the hummingbird off to 2 m and lands it.

RotorPy runs at a fraction of real time (bench/RESULTS.md): these are few, short and marked
``rotorpy``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home, geodetic_to_enu
from fc.core import flightlog
from groundstation.sitl import runner
from groundstation.sitl.compare import read_flight_log
from missions import read_airframe, read_mission_file, write_parm
from tests.sitl_helpers import PSO, ROOT, quad_gcs, wait_until

pytestmark = [pytest.mark.process, pytest.mark.rotorpy, pytest.mark.timeout(420),
              pytest.mark.usefixtures("kernels_warm")]
pytest.importorskip("rotorpy")

HOVER_S = 6.0  # the hover's window: the step settles in ~2.5 s
ISE_WITHIN = 0.10
MAX_TILT_DEG = 35.0
LANDED_WITHIN_M = 0.5
# The hummingbird steps at 250 Hz, PX4 Gazebo's rate (its models' 4 ms max_step_size), and
# the FC follows it (CTRL_RATE_HZ): a simulator rate other than our plant's 500 Hz, at half
# RotorPy's cost per simulated second.
HUMMINGBIRD_RATE_HZ = 250.0
HUMMINGBIRD_ARGS = ("--vehicle", "hummingbird", "--integrator", "rk45", "--sim-rate-hz",
                    f"{HUMMINGBIRD_RATE_HZ:g}")


class Host:
    """tests/rotorpy_host.py as a child (READY before RotorPy listens), stopped by PID."""

    def __init__(self, tmp: Path, *args: str) -> None:
        self.port = ml.free_tcp_port()
        self.child = runner.start("rotorpy", ["tests.rotorpy_host", "--port", str(self.port),
                                              "--duration-s", "600", *args], tmp)

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.child.stop()

    def __enter__(self) -> Host:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def test_the_paper_quad_on_rotorpy_flies_the_hover_step_within_10pct_of_our_plant(
        tmp_path: Path) -> None:
    airframe = tmp_path / "paper-quad-1ms.parm"
    write_parm(airframe, {**read_airframe("paper-quad"), "AF_MOT_TAU": 0.001})
    report = tmp_path / "report"
    with Host(tmp_path, "--vehicle", "paper", "--no-aero", "--ground", "plant", "--tau-s",
              "0.001", "--integrator", "rk45") as host:
        r = runner.run(["groundstation.sitl.launcher", "fly", "hover", "--gains", str(PSO),
                        "--simulator", host.url, "--airframe", str(airframe), "--hover-s",
                        str(HOVER_S), "--report", str(report), "--timeout", "300"], 360)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "model mismatch" in r.stdout
    doc = json.loads((report / "report.json").read_text())
    for axis in ("x", "y", "z"):
        sitl, offline = doc["sitl"][axis]["ise"], doc["offline"][axis]["ise"]
        assert offline > 0.05, doc["offline"]  # a step was flown
        assert abs(sitl - offline) <= ISE_WITHIN * offline, (axis, sitl, offline)


def _up(tmp: Path, host: Host, api_port: int) -> tuple[runner.Child, str]:
    """`quad-sitl up` on the hummingbird in RotorPy (no plant of ours, the FC on the
    simulator's truth) and the vehicle's listen address, once it is up."""
    up = runner.spawn("sitl", ["groundstation.sitl.launcher", "up", "--simulator", host.url,
                               "--airframe", "rotorpy-hummingbird", "--gains", str(PSO),
                               "--estimator", "truth", "--telemetry", "off",
                               "--state-dir", str(tmp / "sitl"), "--api-base", str(api_port)],
                      stderr_path=tmp / "sitl.stderr")
    try:
        line, _ = up.wait_line("vehicle 1:", 240)
        up.wait_line("SITL up", 60)
    except BaseException:
        up.stop()
        raise
    return up, line.split("listens on ")[1].split(";")[0]


def _armed_truth(log_path: str) -> tuple[np.ndarray, np.ndarray]:
    log = read_flight_log(log_path)
    c = flightlog.columns(log.rows)
    armed = c["armed"][:, 0] > 0.5
    return c["x"][armed], log.t_s[armed]


def test_rotorpys_hummingbird_flies_the_circle_mission_through_quad_gcs(tmp_path: Path) -> None:
    plan = ROOT / "missions" / "circle_land.plan"
    with Host(tmp_path, *HUMMINGBIRD_ARGS) as host:
        up, listen = _up(tmp_path, host, ml.free_tcp_port())
        try:
            gcs = ["--connect", listen, "--timeout", "300"]
            for cmd in (["mission", "upload", str(plan), "--at-home"], ["arm"],
                        ["mission", "start"], ["wait-landed"]):
                r = quad_gcs(*gcs, *cmd, timeout=330)
                assert r.returncode == 0, (cmd, r.stdout, r.stderr)
            log_path = next((tmp_path / "sitl" / "vehicle1" / "logs").glob("*.tlog"))
        finally:
            up.stop()
    x, t = _armed_truth(str(log_path))
    # The FC ticked at the simulator's rate, one tick a sample (PX4's lockstep). On a loaded
    # machine RotorPy steps past a sample whose answer has not come within its 10 ms wait,
    # with the rotors at 0 (tests/rotorpy_host.py counts them), and the FC does not answer
    # it late (fc.process take_plant): a gap of whole periods, rare (2 of 7510 in a CI run).
    periods = np.diff(t) * HUMMINGBIRD_RATE_HZ
    whole = np.abs(periods - np.round(periods)) < 1e-3
    assert whole.all() and np.all(np.round(periods) >= 1), np.unique(np.round(periods, 3))
    assert np.mean(np.round(periods) > 1) < 0.01, np.unique(np.round(periods), return_counts=True)
    tilt = np.degrees(np.arccos(np.cos(x[:, 0]) * np.cos(x[:, 1])))
    assert tilt.max() < MAX_TILT_DEG, tilt.max()
    mission, home = read_mission_file(plan)
    land = next(i for i in reversed(mission) if i.name == "NAV_LAND")
    assert home is not None
    e, n, _ = geodetic_to_enu(land.lat_deg, land.lon_deg, home[2], Home(*home))
    assert math.dist((x[-1, 3], x[-1, 4]), (e, n)) < LANDED_WITHIN_M
    assert x[:, 5].max() > 1.5  # it flew the mission's altitude
    from tests.figures import record

    record("rotorpy_hummingbird_circle", rate_hz=HUMMINGBIRD_RATE_HZ,
           max_tilt_deg=round(float(tilt.max()), 2),
           landed_from_point_m=round(math.dist((x[-1, 3], x[-1, 4]), (e, n)), 3))


def test_mavsdk_takes_rotorpys_hummingbird_off_and_lands_it(tmp_path: Path) -> None:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    with Host(tmp_path, *HUMMINGBIRD_ARGS) as host:
        api = ml.free_tcp_port()
        up, _listen = _up(tmp_path, host, api)
        try:
            cfg = mavsdk.Configuration.create_with_component_type(
                mavsdk.ComponentType.GROUND_STATION)
            m = mavsdk.Mavsdk(cfg)
            assert m.add_any_connection(f"udpin://127.0.0.1:{api}") == \
                mavsdk.ConnectionResult.SUCCESS
            system = wait_until(lambda: next((s for s in m.get_systems() if s.has_autopilot()),
                                        None), 60, "MAVSDK to discover the vehicle")
            tel, action = Telemetry(system), Action(system)
            wait_until(lambda: tel.health().is_armable, 60, "armable")
            action.set_takeoff_altitude(2.0)
            action.arm()
            action.takeoff()
            wait_until(lambda: tel.position().relative_altitude_m > 1.8, 120, "at 2 m")
            action.land()
            wait_until(lambda: not tel.armed(), 120, "landed and disarmed")
            log_path = next((tmp_path / "sitl" / "vehicle1" / "logs").glob("*.tlog"))
        finally:
            up.stop()
    x, _t = _armed_truth(str(log_path))
    assert 1.8 < x[:, 5].max() < 2.6 and x[-1, 5] < 0.1

