"""`quad-sitl`: start plant and FC processes, and fly the paper's scenarios end to end.

    quad-sitl up [--speed F | --unpaced] [--gains FILE.parm] [--vehicles N]
                 [--gcs-target H:P] [--api-base PORT] [--listen-base PORT]
                 [--telemetry zenoh|off] [--zenoh-hub tcp/127.0.0.1:7447|none]
                 [FC telemetry options]
    quad-sitl fly hover|circle_land|FILE.plan --gains FILE.parm [--disturbance paper]
                  [--report DIR]
    quad-sitl campaign hover|circle_land|FILE.plan --gains FILE.parm --seeds 0-63
                  [--wind E,N,U] [--turbulence ...] [--sensors ...] [--jobs N]
                  [--dask tcp://SCHEDULER:8786] [--report DIR]

``up`` runs lockstep paced to wall time (``--speed``, as PX4_SIM_SPEED_FACTOR) so people and
ground stations can attach; with telemetry on (the default) it first starts the Zenoh hub
on tcp/127.0.0.1:7447 (groundstation.telemetry.hub) that every FC connects to. ``fly`` runs
unpaced, flies the scenario through a real MAVLink client, and compares the metrics of the
FC's own log with the offline rollout. ``campaign`` flies ``fly``'s flight once per seed, on
a local process pool or a Dask cluster, into one table (groundstation.sitl.campaign).

``--gains FILE.parm`` is loaded the way ``quad-gcs params load`` loads it: every parameter of
the file set over MAVLink (PARAM_SET, each read back) once the FC is up, before anything arms.
The plant is started with the same parameters (``--param``: its rotor limit and state rate),
and the offline run of ``fly`` flies them through the same mapping (fc.core.config).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from rich.console import Console

from common import mavlink as ml
from common.argv import given_options
from common.clock import LOCKSTEP_LOOPS
from common.errors import CommandRefused, GcsTimeout, QuadError
from common.mavlink.modes import OFFBOARD
from common.signing import key_from_file
from common.telemetry import fc_options as fc_telemetry
from fc.core.config import configs_from_params
from fc.core.controllers import with_controller
from groundstation.gcs import signing as launcher_signing
from groundstation.gcs.client import MavClient
from groundstation.gcs.transfers import request_home
from groundstation.sitl import runner as procs
from groundstation.sitl import sensor_cli
from groundstation.sitl.flight_report import (
    Flown,
    FlySetup,
    compare_with_offline,
    print_comparison,
    write_report,
)
from groundstation.sitl.setup import (
    gain_file,
    load_params,
    resume_plant,
    wait_armable,
    wait_disarmed,
)
from groundstation.telemetry import hub as telemetry_hub
from groundstation.tuning.scenarios import HOVER_TARGET_ENU_M, HOVER_YAW_RAD, scenario_named
from missions import (
    LOOP_NAMES,
    GainFileError,
    Loop,
    MissionError,
    mission_path,
    moved,
    read_airframe,
    read_mission_file,
)
from sim_plant.params import DISTURBANCE_KINDS

# How a lockstep plant and its FC wait for each other (bench/RESULTS.md, SITL slice):
# "block": both on one CPU, sleeping in select (a same-CPU wake-up is cheap; cores left
# free for other work); "spin": each on a CPU of its own, polling for up to SPIN_US before
# sleeping (no wake-ups and warm caches: faster unpaced, but two busy cores).
# "auto": spin when unpaced and the machine has two CPUs per vehicle, else block. Asked
# for with fewer CPUs, spin is refused: two pollers on one CPU wait out each other's poll.
LOCKSTEP_WAITS = ("auto", "spin", "block")
# Set (to anything but 0) when other SITLs run beside this one on the machine (the test
# suite's xdist workers: tests/conftest.py): "auto" then blocks, and a blocking pair is not
# pinned, since every one of them would pin CPU 0, and pollers would take the cores the
# others wait for. A wait asked for by name is kept.
SIDE_BY_SIDE_ENV = "QUAD_SITL_SIDE_BY_SIDE"
SIMULATOR_READY_S = 180.0  # an FC waits for its simulator to listen before it is READY
# `fly` on the EKF: our plant holds its clock here (--hold-at-s), the EKF aligned by then
# (about 3 s on px4-gazebo), and the scenario starts at this sim time: the same tick every
# run, so the flight is the same bit for bit (it started when the vehicle was seen ready,
# which a machine's load moved by a few ticks).
EKF_HOLD_S = 5.0
# `up` at --speed: sim s run unpaced on the ground first. The EKF aligns by about 3.1 s of
# sim time (bench/RESULTS.md, issue 23 item 3); 5 s leaves it margin for another seed or
# sensor profile, at a cost of a few tenths of a second of wall time.
UP_GROUND_UNPACED_S = 5.0
HOLD_SEEN_S = 60.0  # wall s for the FC's clock to reach EKF_HOLD_S
HELD_READY_S = 3.0  # wall s, the clock held, for the pre-arm check to be seen healthy
SPIN_US = 1000


def side_by_side() -> bool:
    return os.environ.get(SIDE_BY_SIDE_ENV, "0") not in ("", "0")


def lockstep_wait(wanted: str, pacing: list[str], vehicles: int) -> str:
    """The wait "auto" stands for here; "block" in real time (no lockstep to wait in)."""
    if wanted not in LOCKSTEP_WAITS:
        raise QuadError(f"lockstep wait {wanted!r}: choose {', '.join(LOCKSTEP_WAITS)}")
    if "--realtime" in pacing:
        return "block"
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    if wanted == "spin" and cpus < 2 * vehicles:
        raise QuadError(f"lockstep wait spin: {vehicles} vehicle(s) need {2 * vehicles} CPUs, "
                        f"this process may use {cpus}; use block")
    if wanted != "auto":
        return wanted
    spin = "--unpaced" in pacing and cpus >= 2 * vehicles and not side_by_side()
    return "spin" if spin else "block"


class Sitl:
    """Plant and FC pairs as child processes; ended by PID on exit."""

    def __init__(self, workdir: Path, pacing: list[str], disturbance: str = "off",
                 start_paused: bool = False, fc_args: list[str] | None = None,
                 wait: str = "auto", vehicles: int = 1, sensors: str = "ideal",
                 estimator: str = "truth", sensor_seed: int = 0,
                 plant_args: list[str] | None = None, simulator: str | None = None,
                 pin_cpus: bool = True) -> None:
        """``simulator``: tcp:HOST:PORT of a simulator behind PX4's interface that is already
        running (RotorPy, Gazebo, ...): no plant is started, vehicle i's FC connects to
        PORT + i - 1 (PX4's instance ports). ``pin_cpus`` False: no pair is pinned to a CPU
        (several SITLs side by side on one machine would all pin CPU 0)."""
        self.workdir = workdir.resolve()  # the children run in the repository root
        self.simulator = None if simulator is None else ml.parse_tcp_url(simulator)
        # Sensors and estimator: by default the paper's idealised loop, which the
        # cross-checks need; `quad-sitl up` passes px4-gazebo and ekf (sensor_cli).
        self.fc_args = ["--estimator", estimator, *(fc_args or [])]  # every vehicle's
        self.plant_args = ["--sensors", sensors, *(plant_args or [])]
        self.sensor_seed = sensor_seed  # vehicle i: + i - 1
        self.pacing = pacing
        self.disturbance = disturbance
        self.start_paused = start_paused
        self.realtime = "--realtime" in pacing
        self.wait = lockstep_wait(wait, pacing, vehicles)
        self.pin_cpus = pin_cpus and not (self.wait == "block" and side_by_side())
        self.children: list[procs.Child] = []
        self.vehicles: list[dict[str, Any]] = []

    def add_vehicle(self, sysid: int, gcs_target: str, api_target: str,
                    params: dict[str, float] | None = None,
                    fc_args: list[str] | None = None, listen: int = 0) -> dict[str, Any]:
        """Start one plant+FC pair and wait for both. ``params`` (a `.parm` file's) go to the
        plant here; the caller loads them into the FC over MAVLink (:func:`load_params`)
        once it is up."""
        return self.vehicle_ready(self.spawn_vehicle(sysid, gcs_target, api_target, params,
                                                     fc_args, listen))

    def spawn_vehicle(self, sysid: int, gcs_target: str, api_target: str,
                      params: dict[str, float] | None = None,
                      fc_args: list[str] | None = None, listen: int = 0) -> dict[str, Any]:
        """Start one plant+FC pair side by side (the plant on a port chosen here, so the FC
        need not wait for its READY) and return without waiting: :meth:`vehicle_ready`."""
        vdir = self.workdir / f"vehicle{sysid}"
        vdir.mkdir(parents=True, exist_ok=True)
        if self.simulator is not None:
            return self._spawn_fc(sysid, gcs_target, api_target, fc_args, listen, vdir)
        plant_cpu, fc_cpu, spin = self._placement(sysid)
        plant_port = ml.free_udp_port()
        plant_params = [f"--param={name}={value!r}" for name, value in (params or {}).items()]
        paused = ["--start-paused"] if self.start_paused else []
        plant = procs.launch(f"plant{sysid}", ["sim_plant", "--port", str(plant_port),
                                               *self.pacing, *paused, "--disturbance",
                                               self.disturbance, *spin, *self.plant_args,
                                               "--sensor-seed",
                                               str(self.sensor_seed + sysid - 1),
                                               *plant_params], vdir, cpu=plant_cpu)
        self.children.append(plant)
        fc = procs.launch(f"fc{sysid}", ["fc", "--plant", f"127.0.0.1:{plant_port}",
                                         "--sysid", str(sysid), "--gcs-target", gcs_target,
                                         "--api-target", api_target, "--listen", str(listen),
                                         "--state-dir", str(vdir), *spin, *self.fc_args,
                                         *(fc_args or [])], vdir, cpu=fc_cpu)
        self.children.append(fc)
        return {"sysid": sysid, "plant": plant, "plant_port": plant_port, "fc": fc,
                "dir": vdir, "gcs": gcs_target, "api": api_target}

    def vehicle_ready(self, v: dict[str, Any]) -> dict[str, Any]:
        """Wait for a spawned vehicle's children to say READY; the vehicle, now listed."""
        if v["plant"] is not None:
            v["plant"].wait_ready()
        timeout_s = SIMULATOR_READY_S if v["plant"] is None else procs.READY_TIMEOUT_S
        ready = v["fc"].wait_ready(timeout_s)
        v.update(log=ready["log"], listen=ready["listen"])
        self.vehicles.append(v)
        return v

    def _placement(self, sysid: int) -> tuple[int | None, int | None, list[str]]:
        """(the plant's CPU, the FC's CPU, the spin options): a CPU each when they poll, one
        for the pair when they sleep, none in real time (bench/RESULTS.md)."""
        if self.realtime or not self.pin_cpus:
            return None, None, []
        if self.wait == "spin":
            return 2 * (sysid - 1), 2 * (sysid - 1) + 1, ["--spin-us", str(SPIN_US)]
        return sysid - 1, sysid - 1, []

    def _spawn_fc(self, sysid: int, gcs_target: str, api_target: str,
                  fc_args: list[str] | None, listen: int, vdir: Path) -> dict[str, Any]:
        """An FC for the simulator's instance ``sysid`` (no plant of ours)."""
        assert self.simulator is not None
        host, port = self.simulator
        sim = f"tcp:{host}:{port + sysid - 1}"
        fc = procs.launch(f"fc{sysid}", ["fc", "--simulator", sim, "--sysid", str(sysid),
                                         "--gcs-target", gcs_target, "--api-target",
                                         api_target, "--listen", str(listen), "--state-dir",
                                         str(vdir), *self.fc_args, *(fc_args or [])], vdir)
        self.children.append(fc)
        return {"sysid": sysid, "plant": None, "plant_port": None, "simulator": sim, "fc": fc,
                "dir": vdir, "gcs": gcs_target, "api": api_target}

    def __enter__(self) -> Sitl:
        return self

    def __exit__(self, *exc: object) -> None:
        procs.stop_all(self.children)


def _with_airframe(params: dict[str, float] | None, airframe: str | None
                   ) -> dict[str, float] | None:
    """The vehicle's parameters with ``--airframe``'s over the gain file's (None: neither)."""
    if airframe is None:
        return params
    return {**(params or {}), **read_airframe(airframe)}


def _add_airframe(p: argparse.ArgumentParser) -> None:
    p.add_argument("--airframe", metavar="NAME|FILE.parm",
                   help="the vehicle (missions/airframes/: paper-quad, the default, "
                        "rotorpy-hummingbird, px4-sih-quadx; or a .parm of CA_ROTOR*, AF_*): "
                        "the plant flies it, the FC's model is it")


def _add_simulator(p: argparse.ArgumentParser) -> None:
    p.add_argument("--simulator", metavar="tcp:HOST:PORT",
                   help="fly a simulator behind PX4's simulator interface that is already "
                        "listening (RotorPy, Gazebo, ...) instead of our plant: vehicle i's "
                        "FC connects to PORT + i - 1; pass the simulator's airframe too "
                        "(--airframe)")


def _pids(v: dict[str, Any]) -> str:
    if v["plant"] is None:
        return f"simulator {v['simulator']}; pid fc={v['fc'].pid}"
    return f"pids plant={v['plant'].pid} fc={v['fc'].pid}"


# --- up ---------------------------------------------------------------------------------------

def _up_pacing(a: argparse.Namespace) -> list[str]:
    """The plants' pacing for `up`: unpaced, or at --speed after the unpaced start on the
    ground (sim_plant --ground-unpaced-s); ValueError for a ground start that would do
    nothing as combined."""
    if "ground_unpaced_s" in a.given and (a.unpaced or a.simulator):
        why = "--unpaced runs unpaced throughout" if a.unpaced else \
            "--simulator: that simulator keeps its own pace"
        raise ValueError(f"--ground-unpaced-s: {why}")
    if not math.isfinite(a.ground_unpaced_s) or a.ground_unpaced_s < 0:
        raise ValueError(f"--ground-unpaced-s {a.ground_unpaced_s!r}: a sim time >= 0 s")
    if a.unpaced:
        return ["--unpaced"]
    return ["--speed", str(a.speed), "--ground-unpaced-s", str(a.ground_unpaced_s)]


def cmd_up(a: argparse.Namespace, console: Console) -> int:
    pacing = _up_pacing(a)
    params = _with_airframe(with_controller(gain_file(a.gains) if a.gains else None,
                                            a.controller), a.airframe)
    workdir = Path(a.state_dir)
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    telemetry_hub.refuse_unused(a)  # no telemetry option silently unused
    key = key_from_file(a.signing_key) if a.signing_key else None
    # With a key, each FC gets it in SETUP_SIGNING on its own setup port (not on a command
    # line that every process on the machine can read).
    setup = ["--setup-port", "0"] if key is not None else []
    with Sitl(workdir, pacing, a.disturbance, fc_args=setup, wait=a.lockstep_wait,
              vehicles=a.vehicles, simulator=a.simulator,
              **sensor_cli.sitl_options(a)) as sitl:
        # Every child starts at once (none needs another's READY): the hub, then each
        # vehicle's plant and FC; then each is waited for in turn.
        hub_started = _spawn_up_hub(a, sitl)
        spawned = [_spawn_up_vehicle(a, sitl, i, params) for i in range(1, a.vehicles + 1)]
        if hub_started is not None:
            hub, router = hub_started
            telemetry_hub.hub_ready(router, hub)
            print(f"telemetry hub: Zenoh router on {hub}, pid {router.pid}", flush=True)
        for i, pending in enumerate(spawned, start=1):
            _up_vehicle_ready(a, sitl, i, pending, params, key)
        print("SITL up; Ctrl-C stops every process", flush=True)
        while not stop["flag"]:
            for c in sitl.children:
                if c.proc.poll() is not None:
                    console.print(f"[red]{c.name} exited ({c.proc.returncode})[/]\n"
                                  f"{c.stderr_tail()}")
                    return 1
            time.sleep(0.2)
    return 0


def _spawn_up_hub(a: argparse.Namespace, sitl: Sitl) -> tuple[str, procs.Child] | None:
    """The Zenoh hub's endpoints (with --zenoh-listen) and its router child, started; None
    with no hub."""
    hub = telemetry_hub.hub_endpoints(a)
    if hub is None:
        return None
    router = telemetry_hub.launch_hub(hub, sitl.workdir)
    sitl.children.insert(0, router)  # stopped last, after the vehicles
    return hub, router


def _spawn_up_vehicle(a: argparse.Namespace, sitl: Sitl, i: int,
                      params: dict[str, float] | None) -> dict[str, Any]:
    """Vehicle ``i``'s children started, as PX4 SITL instance i-1: the GCS port shared
    (vehicles told apart by sysid), the API port and the listen port offset by i - 1.
    A stored key --no-signing drops goes before its FC starts (and reads it)."""
    listen = a.listen_base + i - 1 if a.listen_base else 0
    dropped = launcher_signing.drop_if_asked(sitl.workdir / f"vehicle{i}", a.no_signing)
    pending = sitl.spawn_vehicle(i, a.gcs_target, f"127.0.0.1:{a.api_base + i - 1}", params,
                                 listen=listen, fc_args=fc_telemetry.forward_argv(a, i - 1)
                                 + telemetry_hub.fc_connect(a))
    pending["dropped"] = dropped
    return pending


def _up_vehicle_ready(a: argparse.Namespace, sitl: Sitl, i: int, pending: dict[str, Any],
                      params: dict[str, float] | None, key: bytes | None) -> None:
    """Vehicle ``i`` waited for, given its key and gains, and said (one plain line each:
    scripts read them)."""
    v = sitl.vehicle_ready(pending)
    if key is not None:
        launcher_signing.hand_over_key(int(v["fc"].ready["setup"]), i, key)
    print(launcher_signing.vehicle_line(i, v["dir"], v["fc"].ready.get("signing", "?"),
                                        a.signing_key, v["dropped"]), flush=True)
    if params is not None:
        with ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", int(v["listen"])),
                        sysid=255, compid=190) as lk:
            if key is not None:
                lk.enable_signing(key)
            client = MavClient(lk, i)
            client.wait_heartbeat(30.0)
            load_params(client, params)
    print(f"vehicle {i}: sysid {i}; sends to GCS {v['gcs']} (quad-gcs --connect "
          f"udpin:{v['gcs']}) and API {v['api']}; listens on "
          f"udpout:127.0.0.1:{v['listen']}; log {v['log']}; {_pids(v)}"
          f"{telemetry_hub.note(a, i - 1)}"
          + (f"; {len(params)} parameters of {a.gains} loaded" if params else ""),
          flush=True)


# --- fly --------------------------------------------------------------------------------------

def _fly_mission(client: MavClient, plan_path: Path, timeout_s: float,
                 resume: Any = None, at_vehicle_home: bool = False) -> None:
    """Upload, arm, start, wait for the disarm; ``at_vehicle_home``: the plan moved to the
    vehicle's home first (a simulator's reference point is not the plan's)."""
    mission, plan_home = read_mission_file(plan_path)
    if at_vehicle_home and plan_home is not None:
        hp = request_home(client, time.monotonic() + 5.0)
        if hp is None:
            raise QuadError("the vehicle sent no HOME_POSITION: cannot move the plan to it")
        mission = moved(mission, plan_home, (hp.latitude * 1e-7, hp.longitude * 1e-7,
                                             hp.altitude * 1e-3))
    client.mission_upload(mission)
    client.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
    client.command_long(ml.MAV_CMD_MISSION_START, (0.0, 0.0), require_accepted=True)
    if resume is not None:
        resume()
    wait_disarmed(client, timeout_s)


def _fly_hover(client: MavClient, duration_s: float, timeout_s: float,
               resume: Any = None) -> None:
    e, n, u = HOVER_TARGET_ENU_M
    target_ned = (n, e, -u)
    yaw_ned = math.pi / 2 - HOVER_YAW_RAD
    client.param_set("OFB_SHAPE", 0.0)  # the paper's hover scenario is a raw step
    client.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), require_accepted=True)
    for _ in range(5):
        client.goto_local_ned(target_ned, yaw_ned)
        time.sleep(0.02)
    client.set_mode(*OFFBOARD)
    if resume is not None:
        resume()
    t_switch = None
    deadline = time.monotonic() + timeout_s
    sim_t = 0.0
    while time.monotonic() < deadline:
        client.goto_local_ned(target_ned, yaw_ned)
        m = client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0,
                            "local position")
        sim_t = m.time_boot_ms * 1e-3
        t_switch = sim_t if t_switch is None else t_switch
        if sim_t >= t_switch + duration_s + 1.0:
            break
        time.sleep(0.02)
    else:
        raise QuadError(f"hover not finished within {timeout_s:g} s wall (sim t {sim_t:.1f} s)")
    client.command_long(ml.MAV_CMD_NAV_LAND, (), require_accepted=True)
    wait_disarmed(client, timeout_s)


class _PlantClock:
    """The clock of the plant a flight was started with paused (lockstep), run and held over
    MAVLink; ``resumed_wall_s``: when it last started (monotonic s)."""

    def __init__(self, link: ml.UdpLink, plant_port: int | None) -> None:
        self.link = link
        self.plant_port = plant_port
        self.resumed_wall_s = math.nan

    def resume(self) -> None:
        # Sim time was held at 0 while the flight was set up: it starts now, at t = 0,
        # so the flight is reproducible and meets the offline run's disturbance.
        if self.plant_port is not None:  # a simulator's clock runs on its own
            resume_plant(self.link, self.plant_port)
        self.resumed_wall_s = time.monotonic()

    def pause(self) -> None:
        if self.plant_port is not None:
            resume_plant(self.link, self.plant_port, pause=True)


def cmd_fly(a: argparse.Namespace, console: Console) -> int:
    """Set up, fly in SITL, compare with the offline run, write the report; 4 if they
    disagree (on our plant: on a simulator the difference is reported, not judged)."""
    if (note := sensor_cli.pick_estimator(a)) is not None:
        console.print(note)
    setup = set_up_fly(a)
    flown = fly_sitl(a, setup, console)
    comparison = compare_with_offline(setup, flown)
    print_comparison(setup, comparison, console)
    write_report(setup, flown, comparison, console)
    if a.rerun:
        _write_rerun(a.rerun, setup, flown, console)
    if a.simulator is not None:
        # Another simulator is another model: the difference is the model mismatch, reported.
        console.print(f"flown on the simulator at {a.simulator}; offline: our plant, the same "
                      f"airframe. Worst ISE difference {comparison.worst:.1%} (model "
                      "mismatch, not a failure)")
        return 0
    return 0 if comparison.verdict == "agree" else 4


def _write_rerun(path: str, setup: FlySetup, flown: Flown, console: Console) -> None:
    """The flight's log as a Rerun recording, drawn as ``quad-gcs view`` draws it live."""
    from common.frames import DEFAULT_HOME
    from groundstation.telemetry import scene, view

    plan = None if setup.is_hover else scene.plan_from_file(str(setup.mission), DEFAULT_HOME)
    n = view.write_tlog(flown.log_path, path, plan)
    console.print(f"Rerun recording: {path} ({n} ticks; open it with `rerun {path}`)")


def set_up_fly(a: argparse.Namespace) -> FlySetup:
    """The gain file read and checked, the scenario planned with its parameters, the report
    directory made (an earlier flight's processes' directory in it removed)."""
    params = _with_airframe(with_controller(gain_file(a.gains), a.controller), a.airframe)
    assert params is not None
    params = Loop(a.loop).applied(params)
    vc = configs_from_params(params)
    scn = scenario_named(a.scenario, a.disturbance, vc.guidance)
    if a.simulator is not None and a.lockstep_loop != "compiled":
        raise ValueError("--lockstep-loop: the compiled loops are our plant's and its FC's "
                         "on UDP; with --simulator every tick is Python's")
    if a.hover_s is not None:
        if scn.name != "hover" or not 1.0 <= a.hover_s <= 600.0:
            raise ValueError(f"--hover-s {a.hover_s:g}: the hover's length, 1..600 s (a "
                             "mission's length is its plan's)")
        scn = replace(scn, duration_s=a.hover_s)
    report = Path(a.report) if a.report else Path(tempfile.mkdtemp(prefix="quad-sitl-"))
    report.mkdir(parents=True, exist_ok=True)
    if (report / "sitl").exists():
        shutil.rmtree(report / "sitl")
    mission = Path(a.scenario) if a.scenario.endswith((".plan", ".waypoints", ".txt")) \
        else mission_path(a.scenario)
    return FlySetup(a.gains, params, vc, scn, mission, a.disturbance, a.sensors, a.estimator,
                    a.sensor_seed, a.wind, a.turbulence, report)


def fly_sitl(a: argparse.Namespace, setup: FlySetup, console: Console,
             pin_cpus: bool = True) -> Flown:
    """Start a plant (paused) and an FC, load the gains, fly the scenario from the plant's
    clock start to the disarm; the processes are stopped on the way out. ``pin_cpus``
    False: the pair runs on any CPU (flights side by side, groundstation.sitl.campaign)."""
    t_wall = time.monotonic()
    options = sensor_cli.sitl_options(a)
    loop = [] if a.simulator is not None else ["--lockstep-loop", a.lockstep_loop]
    options["plant_args"] = [*options["plant_args"], *loop]
    if setup.estimator == "ekf":
        options["plant_args"] = [*options["plant_args"], "--hold-at-s", str(EKF_HOLD_S)]
    with ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190) as gcs_link, \
            Sitl(setup.report_dir / "sitl", ["--unpaced"], a.disturbance, start_paused=True,
                 fc_args=loop, wait=a.lockstep_wait, simulator=a.simulator,
                 pin_cpus=pin_cpus, **options) as sitl:
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs_link.port}", "none", setup.params)
        clock = _PlantClock(gcs_link, v["plant_port"])
        client = MavClient(gcs_link)
        client.wait_heartbeat(30.0)
        _load_gains(client, setup, clock if v["plant"] is not None else None)
        console.print(f"gains {a.gains} loaded into the FC over MAVLink (read back)")
        _fly_scenario(client, setup, a.timeout, clock.resume, v["plant"] is None)
        flight_wall = time.monotonic() - clock.resumed_wall_s  # the scenario's run to disarmed
        texts = list(client.statustexts)
        alerts = client.texts_at_most(ml.MAV_SEVERITY_CRITICAL)
    return Flown(str(v["log"]), texts, time.monotonic() - t_wall, flight_wall, sitl.wait,
                 alerts)


def _load_gains(client: MavClient, setup: FlySetup, clock: _PlantClock | None) -> None:
    """Load the gain file's parameters into the FC (once it may arm, or before the EKF's
    alignment); the plant's clock is left held, for the scenario to start it (None: a
    simulator's, which runs on its own)."""
    if clock is not None and setup.estimator == "ekf":
        # The EKF aligns on sensors that flow: the clock runs (with the parameters the
        # offline run flies from t = 0) to EKF_HOLD_S, where the plant holds it while the
        # flight is set up, so the scenario starts at that logged tick, the rotors off until
        # then. Not ready by then (a slower profile): it runs on until ready, and stops.
        load_params(client, setup.params)
        clock.resume()
        client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and
                        m.time_boot_ms >= EKF_HOLD_S * 1e3, HOLD_SEEN_S,
                        f"the FC's clock at the plant's hold ({EKF_HOLD_S:g} s)")
        try:
            wait_armable(client, HELD_READY_S)
        except GcsTimeout:
            print(f"quad-sitl: not ready to arm by sim t = {EKF_HOLD_S:g} s: the scenario "
                  "starts when it is (not the same tick every run)", file=sys.stderr)
            clock.resume()
            wait_armable(client)
        clock.pause()
    else:
        wait_armable(client)
        load_params(client, setup.params)


def _fly_scenario(client: MavClient, setup: FlySetup, timeout_s: float,
                  go: Callable[[], None], at_vehicle_home: bool = False) -> None:
    """Fly the hover or the mission; ``go`` starts the clock, held until the flight is set
    up, so the scenario runs from its start."""
    try:
        if setup.is_hover:
            _fly_hover(client, setup.scenario.duration_s, timeout_s, go)
        else:
            _fly_mission(client, setup.mission, timeout_s, go, at_vehicle_home)
    except CommandRefused as exc:  # a LAND after a crash, say: tell why, not only that
        said = [t for t in client.statustexts if "crash" in t.lower() or "lost" in t.lower()]
        raise QuadError(f"{exc}; the vehicle said: {'; '.join(said) or 'nothing'}") from exc


# --- campaign ---------------------------------------------------------------------------------

CAMPAIGN_MAX_JOBS = 64


def cmd_campaign(a: argparse.Namespace, console: Console) -> int:
    """One `fly` flight per seed into one table; 4 if any flight failed, diverged or said
    something CRITICAL (a failsafe, a crash)."""
    from groundstation.sitl import campaign  # it builds on this module's fly

    seeds = campaign.parse_seeds(a.seeds)
    if not 1 <= a.jobs <= CAMPAIGN_MAX_JOBS:
        raise ValueError(f"--jobs {a.jobs}: 1..{CAMPAIGN_MAX_JOBS} flights at a time")
    if "sensor_seed" in a.given:
        raise ValueError("--sensor-seed with campaign: each flight's seed is its --seeds entry")
    if a.dask and "jobs" in a.given:
        raise ValueError("--jobs with --dask: the cluster's workers fly side by side")
    if (note := sensor_cli.pick_estimator(a)) is not None:
        console.print(note)
    spec = campaign.CampaignSpec(a.scenario, a.gains, a.controller, a.airframe, a.loop,
                                 a.disturbance, a.sensors, a.estimator, a.wind, a.turbulence,
                                 a.hover_s, a.timeout)
    report = Path(a.report) if a.report else Path(tempfile.mkdtemp(prefix="quad-campaign-"))
    with tempfile.TemporaryDirectory() as check:  # a bad gain file or scenario: refused here
        set_up_fly(spec.fly_args(seeds[0], Path(check)))
    where = f"the Dask cluster at {a.dask}" if a.dask else f"this machine, {a.jobs} at a time"
    console.print(f"campaign: {len(seeds)} flights of {a.scenario} with {a.gains} on {where}")
    count = [0]

    def done(r: campaign.SeedResult) -> None:
        count[0] += 1
        state = r.row["failed"] or ("DIVERGED" if r.row["diverged"] else "flown")
        console.print(f"  [{count[0]}/{len(seeds)}] seed {r.seed}: {state} "
                      f"({r.wall_s:.1f} s wall)")

    results = campaign.fly_dask(spec, seeds, a.dask, done) if a.dask else \
        campaign.fly_local(spec, seeds, report, a.jobs, done)
    table, plots = campaign.write_campaign(spec, results, report, where)
    console.print(table.read_text(), markup=False, highlight=False)
    console.print(f"campaign: {table.resolve()} (and campaign.json"
                  + "".join(f", {p.name}" for p in plots) + ")")
    bad = [r.seed for r in results if r.row["failed"] or r.row["diverged"] or r.row["alerts"]]
    if bad:
        console.print(f"[red]flights that failed, diverged or said CRITICAL: seeds {bad}[/]")
    return 4 if bad else 0


def _add_campaign_parser(sub: Any) -> None:
    camp = sub.add_parser("campaign", help="fly a scenario once per seed (locally or over "
                                           "Dask) into one table")
    camp.add_argument("scenario", help="hover, circle_land or a mission file")
    camp.add_argument("--gains", required=True)
    camp.add_argument("--seeds", required=True, metavar="0-63",
                      help="the flights' seeds (sensor noise and turbulence): N-M, N,M,...")
    _add_airframe(camp)
    camp.add_argument("--loop", default=Loop.PAPER.value, choices=LOOP_NAMES,
                      help="as for fly (default paper)")
    camp.add_argument("--disturbance", default="off", choices=DISTURBANCE_KINDS)
    camp.add_argument("--hover-s", type=float, default=None, metavar="S",
                      help="hover: the step's length and metric window, s")
    camp.add_argument("--jobs", type=int, default=1,
                      help="flights side by side on this machine (default 1)")
    camp.add_argument("--dask", metavar="tcp://HOST:PORT",
                      help="fly on the Dask cluster of this scheduler instead (needs the "
                           "cluster extra)")
    camp.add_argument("--report", help="directory for the table and plots (default: a temp "
                                       "dir)")
    camp.add_argument("--timeout", type=float, default=180.0,
                      help="wall-time limit of each flight, s")
    sensor_cli.add_arguments(camp, "ideal", "truth")
    camp.set_defaults(func=cmd_campaign)


def _add_up_parser(sub: Any) -> None:
    up = sub.add_parser("up", help="start plant+FC pairs for ground stations to attach")
    pace = up.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="sim speed factor (lockstep)")
    pace.add_argument("--unpaced", action="store_true", help="as fast as possible")
    up.add_argument("--ground-unpaced-s", type=float, default=UP_GROUND_UNPACED_S,
                    metavar="T", help="at --speed: the first T s of sim time run unpaced "
                    "while the vehicle is disarmed on the ground (default %(default)g: its "
                    "EKF aligns in a fraction of a second of wall time, not in 3 s); "
                    "0: paced from the start")
    up.add_argument("--gains", help=".parm gain set for every vehicle")
    _add_airframe(up)
    _add_simulator(up)
    sign = up.add_mutually_exclusive_group()
    sign.add_argument("--signing-key", help="MAVLink 2 signing key file for every FC")
    sign.add_argument("--no-signing", action="store_true",
                      help="remove the signing key an earlier --signing-key run left in the "
                           "state dir (the FCs would use it again), and start unsigned")
    up.add_argument("--vehicles", type=int, default=1)
    up.add_argument("--disturbance", default="off", choices=DISTURBANCE_KINDS)
    up.add_argument("--gcs-target", default="127.0.0.1:14550")
    up.add_argument("--api-base", type=int, default=14540, help="API port of vehicle 1")
    up.add_argument("--listen-base", type=int, default=0,
                    help="client listen port of vehicle 1 (vehicle i: +i-1); 0 = any free port")
    up.add_argument("--state-dir", default="sitl-state")
    up.add_argument("--lockstep-wait", default="auto", choices=LOCKSTEP_WAITS,
                    help="block: plant and FC share a CPU and sleep; spin: a CPU each, "
                         "polling (faster, two busy cores); auto (default): spin when "
                         "unpaced with two CPUs per vehicle")
    # The FC's own telemetry options, passed through to every FC (a fixed listen port is
    # offset per vehicle like --listen-base: vehicle i listens on PORT + i - 1); on here by
    # default, through the hub.
    fc_telemetry.add_arguments(up, telemetry="zenoh")
    telemetry_hub.add_arguments(up)
    sensor_cli.add_arguments(up, "px4-gazebo", "ekf")
    up.set_defaults(func=cmd_up)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="quad-sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    _add_up_parser(sub)
    fly = sub.add_parser("fly", help="fly a scenario end to end and report its metrics")
    fly.add_argument("scenario", help="hover, circle_land or a mission file")
    fly.add_argument("--gains", required=True)
    _add_airframe(fly)
    _add_simulator(fly)
    fly.add_argument("--loop", default=Loop.PAPER.value, choices=LOOP_NAMES,
                     help="paper (default): the paper's loop as printed, "
                          "missions/params/paper-loop.parm over the gains; envelope: the "
                          "declared defaults, PX4's limits in every mode (as `up` flies)")
    fly.add_argument("--disturbance", default="off", choices=DISTURBANCE_KINDS)
    fly.add_argument("--hover-s", type=float, default=None, metavar="S",
                     help="hover: the step's length and metric window, s (default the "
                          "paper's 20 s; shorter for a slow simulator)")
    fly.add_argument("--report", help="directory for the report (default: a temp dir)")
    fly.add_argument("--timeout", type=float, default=180.0, help="wall-time limit, s")
    fly.add_argument("--lockstep-wait", default="auto", choices=LOCKSTEP_WAITS,
                     help="as for up (default auto: spin on a machine with two CPUs)")
    fly.add_argument("--lockstep-loop", default="compiled", choices=LOCKSTEP_LOOPS,
                     help="compiled (default): the plant's and the FC's plain ticks in "
                          "compiled loops; python: every tick in Python, the same flight "
                          "(for comparison; not with --simulator)")
    sensor_cli.add_arguments(fly, "ideal", "truth")
    fly.add_argument("--rerun", metavar="FILE.rrd",
                     help="also write the flight as a Rerun recording (as quad-gcs view)")
    fly.set_defaults(func=cmd_fly)
    _add_campaign_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    a.given = given_options(ap, argv)  # what the user asked for, not the defaults
    console = Console(soft_wrap=True)  # a line piped to a script stays one line
    try:
        return int(a.func(a, console))
    except (GainFileError, MissionError, ValueError, OSError) as exc:
        print(f"quad-sitl: error: {exc}", file=sys.stderr)
        return 2
    except QuadError as exc:
        print(f"quad-sitl: failed: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
