"""No option silently unused (issue 24): every option of `quad-sitl up`, `quad-sitl fly`,
`quad-sitl campaign`, `quad-fc` and `quad-tune envelope` changes what the processes get,
or is refused in the combination given with a message naming it.

Table-driven: each program has a table, option string -> rows; a row is the option's
arguments, the other options of the combination (``with_``), and either nothing (it must
change what the processes get) or the refusal's text. A test fails when the program has an
option its table lacks, so a new option gets a row here.

What the processes get, recorded without starting any (groundstation.sitl.runner.start is
replaced by a recorder, the launcher's MAVLink client by a stub):

- `up`: every child's command line (plants, FCs, the Zenoh hub), the parameters loaded
  into each FC over MAVLink, the signing keys handed over, and what `up` prints (a state
  dir's stored key removed, say);
- `fly`: the children's command lines, what the offline cross-check runs with (the
  FlySetup), the flight's wall-time limit and what `fly` prints;
- `campaign`: what every flight flies (the CampaignSpec), the seeds, where they fly (the
  jobs of the local pool or the Dask scheduler; none flown) and the report dir;
- `quad-fc`: the FC process as built (fc.process.FcProcess, sockets on 127.0.0.1, its
  Zenoh publisher replaced by a recorder of its settings; for --simulator a stand-in
  simulator on TCP that sends the first state): its plant link and ground-station
  addresses, listen port, state and log files, log queue, home, clock, loop priority and
  spin, setup port, signing, estimator (EKF2_EN) and telemetry settings;
- `quad-tune envelope`: the corner flights it asks for (the set, the speed, the leg and the
  altitude; none flown), what it prints and the files it writes.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from groundstation.sitl import launcher, runner
from groundstation.telemetry import hub as telemetry_hub

ROOT = Path(__file__).resolve().parents[2]
GAINS = str(ROOT / "missions/gains/paper-pso.parm")
OTHER_GAINS = str(ROOT / "missions/gains/tuned-pso.parm")
KEY = "KEYFILE"  # a key file the test writes (64 hex digits)
TWO_CPUS = hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2


@dataclass(frozen=True)
class Row:
    args: tuple[str, ...]  # the option and its value
    with_: tuple[str, ...] = ()  # the rest of the combination (also in the baseline)
    refused: str | None = None  # None: it changes what the processes get


def rows(*r: Row) -> tuple[Row, ...]:
    return r


# --- quad-sitl up ------------------------------------------------------------------------------

ZENOH_NONE = ("--zenoh-hub", "none")
UP: dict[str, tuple[Row, ...]] = {
    "--speed": rows(Row(("--speed", "3"))),
    "--unpaced": rows(Row(("--unpaced",))),
    "--ground-unpaced-s": rows(Row(("--ground-unpaced-s", "0")),
                               Row(("--ground-unpaced-s", "3"), ("--unpaced",),
                                   refused="--ground-unpaced-s: --unpaced"),
                               Row(("--ground-unpaced-s", "3"),
                                   ("--simulator", "tcp:127.0.0.1:4561"),
                                   refused="--ground-unpaced-s: --simulator"),
                               Row(("--ground-unpaced-s", "-1"),
                                   refused="--ground-unpaced-s -1.0")),
    "--gains": rows(Row(("--gains", GAINS))),
    "--airframe": rows(Row(("--airframe", "rotorpy-hummingbird"))),
    # A simulator of someone else's: no plant of ours, the FC connects to it.
    "--simulator": rows(Row(("--simulator", "tcp:127.0.0.1:4561"))),
    "--signing-key": rows(Row(("--signing-key", KEY))),
    "--no-signing": rows(Row(("--no-signing",))),
    "--vehicles": rows(Row(("--vehicles", "2"))),
    "--disturbance": rows(Row(("--disturbance", "paper"))),
    "--gcs-target": rows(Row(("--gcs-target", "127.0.0.1:15550"))),
    "--api-base": rows(Row(("--api-base", "15540"))),
    "--listen-base": rows(Row(("--listen-base", "15600"))),
    "--state-dir": rows(Row(("--state-dir", "OTHER_DIR"))),
    "--lockstep-wait": rows(Row(("--lockstep-wait", "spin"), ("--unpaced",))
                            if not TWO_CPUS else Row(("--lockstep-wait", "spin"))),
    "--telemetry": rows(Row(("--telemetry", "off"))),
    "--zenoh-mode": rows(Row(("--zenoh-mode", "peer"), refused="--zenoh-mode peer"),
                         Row(("--zenoh-mode", "client"), ZENOH_NONE)),
    "--zenoh-connect": rows(Row(("--zenoh-connect", "tcp/127.0.0.1:7490"),
                                refused="--zenoh-connect"),
                            Row(("--zenoh-connect", "tcp/127.0.0.1:7490"), ZENOH_NONE)),
    "--zenoh-listen": rows(Row(("--zenoh-listen", "tcp/127.0.0.1:7450")),
                           Row(("--zenoh-listen", "tcp/127.0.0.1:7450"), ZENOH_NONE),
                           Row(("--zenoh-listen", "tcp/127.0.0.1:7450"), ("--telemetry", "off"),
                               refused="--zenoh-listen")),
    "--zenoh-lease-ms": rows(Row(("--zenoh-lease-ms", "3000")),
                             Row(("--zenoh-lease-ms", "3000"), ("--telemetry", "off"),
                                 refused="--zenoh-lease-ms")),
    "--telem-decimate": rows(Row(("--telem-decimate", "all=2"))),
    "--telem-queue": rows(Row(("--telem-queue", "100"))),
    "--telem-layout": rows(Row(("--telem-layout", "tick"))),
    "--telem-stream-decimate": rows(Row(("--telem-stream-decimate", "5"))),
    "--telem-express": rows(Row(("--telem-express",)),
                            Row(("--telem-express",), ("--telemetry", "off"),
                                refused="--telem-express")),
    "--zenoh-hub": rows(Row(("--zenoh-hub", "tcp/127.0.0.1:7491")),
                        Row(("--zenoh-hub", "tcp/127.0.0.1:7491"), ("--telemetry", "off"),
                            refused="--zenoh-hub")),
    "--controller": rows(Row(("--controller", "pid"))),
    "--sensors": rows(Row(("--sensors", "ideal"))),
    "--sensor-seed": rows(Row(("--sensor-seed", "3"))),
    "--estimator": rows(Row(("--estimator", "truth"))),
    "--wind": rows(Row(("--wind", "1,0,0"))),
    "--turbulence": rows(Row(("--turbulence", "light"))),
}

# --- quad-sitl fly -----------------------------------------------------------------------------

FLY: dict[str, tuple[Row, ...]] = {
    "--gains": rows(Row(("--gains", OTHER_GAINS))),
    "--airframe": rows(Row(("--airframe", "rotorpy-hummingbird"))),
    "--simulator": rows(Row(("--simulator", "tcp:127.0.0.1:4561"))),
    "--hover-s": rows(Row(("--hover-s", "6"))),
    "--rerun": rows(Row(("--rerun", "OTHER_DIR/flight.rrd"))),
    "--loop": rows(Row(("--loop", "envelope"))),
    "--disturbance": rows(Row(("--disturbance", "paper"))),
    "--report": rows(Row(("--report", "OTHER_DIR"))),
    "--timeout": rows(Row(("--timeout", "30"))),
    "--lockstep-wait": rows(Row(("--lockstep-wait", "block"))),
    "--lockstep-loop": rows(Row(("--lockstep-loop", "python")),
                            Row(("--lockstep-loop", "python"),
                                ("--simulator", "tcp:127.0.0.1:4561"),
                                refused="--lockstep-loop")),
    "--controller": rows(Row(("--controller", "pid"))),
    # Sensors alone: flown on the EKF, as `up` does, and the offline run with it.
    "--sensors": rows(Row(("--sensors", "px4-gazebo"))),
    "--sensor-seed": rows(Row(("--sensor-seed", "3"))),
    "--estimator": rows(Row(("--estimator", "ekf"))),
    "--wind": rows(Row(("--wind", "1,0,0"))),
    "--turbulence": rows(Row(("--turbulence", "light"))),
}

# --- quad-sitl campaign ------------------------------------------------------------------------

CAMPAIGN: dict[str, tuple[Row, ...]] = {
    "--gains": rows(Row(("--gains", OTHER_GAINS)),
                    Row(("--gains", "OTHER_DIR/none.parm"), refused="none.parm")),
    "--seeds": rows(Row(("--seeds", "3-4")), Row(("--seeds", "5-2"), refused="--seeds 5-2"),
                    Row(("--seeds", "x"), refused="--seeds x")),
    "--airframe": rows(Row(("--airframe", "rotorpy-hummingbird"))),
    "--loop": rows(Row(("--loop", "envelope"))),
    "--disturbance": rows(Row(("--disturbance", "paper"))),
    "--hover-s": rows(Row(("--hover-s", "6")), Row(("--hover-s", "0.5"), refused="--hover-s")),
    "--jobs": rows(Row(("--jobs", "2")), Row(("--jobs", "0"), refused="--jobs 0"),
                   Row(("--jobs", "2"), ("--dask", "tcp://127.0.0.1:8786"),
                       refused="--jobs with --dask")),
    "--dask": rows(Row(("--dask", "tcp://127.0.0.1:8786"))),
    "--report": rows(Row(("--report", "OTHER_DIR"))),
    "--timeout": rows(Row(("--timeout", "30"))),
    "--controller": rows(Row(("--controller", "pid"))),
    "--sensors": rows(Row(("--sensors", "px4-gazebo"))),
    "--sensor-seed": rows(Row(("--sensor-seed", "3"), refused="--sensor-seed with campaign")),
    "--estimator": rows(Row(("--estimator", "ekf"))),
    "--wind": rows(Row(("--wind", "1,0,0"))),
    "--turbulence": rows(Row(("--turbulence", "light"))),
}

# --- quad-fc -----------------------------------------------------------------------------------

TELEM = ("--telemetry", "zenoh", "--zenoh-connect", "none", "--zenoh-listen", "none")
FC: dict[str, tuple[Row, ...]] = {
    "--plant": rows(Row(("--plant", "127.0.0.1:4999"))),
    # SIMULATOR: a stand-in simulator the test runs (PX4's simulator interface, TCP).
    "--simulator": rows(Row(("--simulator", "SIMULATOR")),
                        Row(("--simulator", "tcp:127.0.0.1:4561"), ("--realtime",),
                            refused="--realtime with --simulator")),
    "--sysid": rows(Row(("--sysid", "7"))),
    "--gcs-target": rows(Row(("--gcs-target", "none"))),
    "--api-target": rows(Row(("--api-target", "127.0.0.1:15541"))),
    "--listen": rows(Row(("--listen", "none"))),
    "--state-dir": rows(Row(("--state-dir", "OTHER_DIR"))),
    "--log-file": rows(Row(("--log-file", "OTHER_DIR/x.tlog"))),
    "--log-queue": rows(Row(("--log-queue", "100"))),
    "--home": rows(Row(("--home", "47.0,8.0,400"))),
    "--realtime": rows(Row(("--realtime",))),
    "--tick-times": rows(Row(("--tick-times", "OTHER_DIR/ticks.f64"), ("--realtime",)),
                         Row(("--tick-times", "OTHER_DIR/ticks.f64"), refused="--tick-times")),
    "--rt-priority": rows(Row(("--rt-priority", "5"))),
    "--spin-us": rows(Row(("--spin-us", "200")),
                      Row(("--spin-us", "200"), ("--realtime",), refused="--spin-us")),
    "--lockstep-loop": rows(Row(("--lockstep-loop", "python")),
                            Row(("--lockstep-loop", "python"), ("--realtime",),
                                refused="--lockstep-loop"),
                            Row(("--lockstep-loop", "python"),
                                ("--simulator", "tcp:127.0.0.1:4561"),
                                refused="--lockstep-loop")),
    "--setup-port": rows(Row(("--setup-port", "0"))),
    "--signing-key": rows(Row(("--signing-key", KEY))),
    "--estimator": rows(Row(("--estimator", "ekf"))),  # EKF2_EN is 0 (truth) by default
    "--telemetry": rows(Row(("--telemetry", "zenoh"))),
    "--zenoh-mode": rows(Row(("--zenoh-mode", "client"),
                             ("--telemetry", "zenoh", "--zenoh-connect", "tcp/127.0.0.1:7492")),
                         Row(("--zenoh-mode", "client"), refused="--zenoh-mode")),
    "--zenoh-connect": rows(Row(("--zenoh-connect", "tcp/127.0.0.1:7492"), TELEM[:2]),
                            Row(("--zenoh-connect", "tcp/127.0.0.1:7492"),
                                refused="--zenoh-connect")),
    "--zenoh-listen": rows(Row(("--zenoh-listen", "tcp/127.0.0.1:7493"), TELEM[:4]),
                           Row(("--zenoh-listen", "tcp/127.0.0.1:7493"),
                               refused="--zenoh-listen")),
    "--zenoh-lease-ms": rows(Row(("--zenoh-lease-ms", "3000"), TELEM),
                             Row(("--zenoh-lease-ms", "3000"), refused="--zenoh-lease-ms")),
    "--telem-decimate": rows(Row(("--telem-decimate", "all=2"), TELEM),
                             Row(("--telem-decimate", "all=2"), refused="--telem-decimate")),
    "--telem-queue": rows(Row(("--telem-queue", "100"), TELEM),
                          Row(("--telem-queue", "100"), refused="--telem-queue")),
    "--telem-layout": rows(Row(("--telem-layout", "tick"), TELEM),
                           Row(("--telem-layout", "tick"), refused="--telem-layout")),
    "--telem-stream-decimate": rows(Row(("--telem-stream-decimate", "5"), TELEM),
                                    Row(("--telem-stream-decimate", "5"),
                                        refused="--telem-stream-decimate")),
    "--telem-express": rows(Row(("--telem-express",), TELEM),
                            Row(("--telem-express",), refused="--telem-express")),
}

# --- quad-tune envelope ------------------------------------------------------------------------

# Flights are recorded, not flown (groundstation.tuning.envelope.fly_corner replaced): a set
# "passes" up to 6 m/s, so the bisection's flights depend on --tolerance.
ENVELOPE: dict[str, tuple[Row, ...]] = {
    "--gains": rows(Row(("--gains", OTHER_GAINS)), Row(("--gains", "no-such-set"),
                                                       refused="no shipped gain set")),
    "--tolerance": rows(Row(("--tolerance", "1")), Row(("--tolerance", "0"),
                                                       refused="--tolerance")),
    "--leg-m": rows(Row(("--leg-m", "60")), Row(("--leg-m", "-1"), refused="--leg-m")),
    "--alt-m": rows(Row(("--alt-m", "10")), Row(("--alt-m", "0"), refused="--alt-m")),
    "--sensors": rows(Row(("--sensors", "px4-gazebo")), Row(("--sensors", "no-such-profile"),
                                                           refused="no-such-profile")),
    "--sensor-seed": rows(Row(("--sensors", "px4-gazebo", "--sensor-seed", "3")),
                          Row(("--sensor-seed", "-1"), refused="--sensor-seed")),
    "--json": rows(Row(("--json", "OTHER_DIR/e.json"))),
    "--markdown": rows(Row(("--markdown", "OTHER_DIR/e.md"))),
}


# --- the recorders -----------------------------------------------------------------------------

class Stop(Exception):
    """Raised by the stubs once what a flight would get is recorded."""


class FakeChild:
    def __init__(self, name: str, args: list[str], n: int) -> None:
        self.name, self.args, self.pid = name, args, 10_000 + n
        self.ready = {"port": "4560", "listen": "14600", "log": "LOG.tlog", "setup": "14700",
                      "signing": "off"}
        self.proc = self  # poll(): exited, so `up` stops at once after starting everything
        self.returncode = 0

    def poll(self) -> int:
        return 0

    def wait_ready(self, timeout_s: float = 0.0) -> dict[str, str]:
        return self.ready

    def stop(self, timeout_s: float = 5.0) -> None:
        pass

    def stderr_tail(self) -> str:
        return ""


class Recorder:
    """What the launcher hands its children, through stubs in place of processes."""

    def __init__(self, mp: pytest.MonkeyPatch) -> None:
        self.got: list[Any] = []
        mp.setattr(runner, "start", self.start)
        mp.setattr(runner, "launch", self.start)
        mp.setattr(launcher.ml, "free_udp_port", lambda: 4560)
        mp.setattr(telemetry_hub, "check_free", lambda endpoint: None)
        mp.setattr(launcher.signal, "signal", lambda *a: None)
        mp.setattr(launcher, "MavClient", self.client)
        mp.setattr(launcher, "load_params", lambda c, params: self.got.append(
            ("params", sorted(params.items()))))
        mp.setattr(launcher.launcher_signing, "hand_over_key", lambda port, i, key:
                   self.got.append(("key", i, bytes(key).hex())))
        mp.setattr(launcher, "_load_gains", lambda client, setup, clock: None)
        mp.setattr(launcher, "_fly_scenario", self.fly)

    def start(self, name: str, args: list[str], log_dir: Path, **kw: Any) -> FakeChild:
        self.got.append(("child", name, tuple(args), kw.get("cpu")))
        return FakeChild(name, args, len(self.got))

    def client(self, link: Any, *a: Any, **kw: Any) -> Any:
        stub = argparse.Namespace(statustexts=[], wait_heartbeat=lambda timeout_s=0: None)
        return stub

    def fly(self, client: Any, setup: Any, timeout_s: float, go: Callable[[], None],
            at_vehicle_home: bool = False) -> None:
        self.got.append(("offline", setup.params, setup.scenario.name,
                         setup.scenario.duration_s, setup.mission,
                         setup.disturbance, setup.sensors, setup.estimator, setup.sensor_seed,
                         setup.wind, setup.turbulence, str(setup.report_dir)))
        self.got.append(("timeout", timeout_s, at_vehicle_home))
        raise Stop


def _normalise(text: str, tmp: Path) -> str:
    return text.replace(str(tmp), "TMP")


def _paths(argv: list[str], tmp: Path) -> list[str]:
    """The placeholders of the tables made real: OTHER_DIR, KEYFILE."""
    key = tmp / "signing.key"
    key.write_text("ab" * 32)
    return [a.replace("OTHER_DIR", str(tmp / "other")).replace("KEYFILE", str(key))
            for a in argv]


def run_launcher(argv: list[str], tmp: Path, mp: pytest.MonkeyPatch,
                 capsys: pytest.CaptureFixture[str]) -> tuple[int | None, list[Any], str]:
    """(exit code, None when a stub stopped it; what the children got; what it printed)."""
    rec = Recorder(mp)
    argv = _paths(argv, tmp)
    try:
        code: int | None = launcher.main(argv)
    except Stop:
        code = None
    out = capsys.readouterr()
    said = _normalise(out.out + out.err, tmp)
    got = [tuple(_normalise(str(x), tmp) for x in item) for item in rec.got]
    return code, got, said


def fc_record(argv: list[str], tmp: Path, mp: pytest.MonkeyPatch) -> dict[str, Any]:
    """What an FC process built from ``argv`` has (fc.process.FcProcess, not run)."""
    from common import telemetry as tm
    from fc import process

    published: list[Any] = []

    class Publisher:
        def __init__(self, settings: Any, sysid: int, express: bool = False) -> None:
            published.append((settings.config_json(), sysid, express))

        def answer(self, suffix: str, reply: Any) -> None:
            pass

        def close(self) -> None:
            pass

    mp.setattr(tm, "VehiclePublisher", Publisher)
    for state in (tmp / "fc", tmp / "other"):  # each run from a new state (params.json)
        shutil.rmtree(state, ignore_errors=True)
    argv = _paths(argv, tmp)
    p = process.FcProcess(process.parse_args(argv))
    try:
        obs = [(o.decimation, o.layout, o.stream_every, o.q.maxsize) for o in p.observers]
        return {
            "plant": (type(p.plant).__name__, getattr(p.plant, "remote", None)),
            "sysid": p.vehicle.sysid,
            "gcs": [lk.remote for lk in p.gcs.links if lk is not p.listen],
            "listen": None if p.listen is None else (p.listen.port if "--listen" in argv
                                                     else "any"),
            "state": _normalise(str(p.state_dir), tmp),
            "tick_times": p.tick_times_path and _normalise(p.tick_times_path, tmp),
            "log": _normalise(str(p.log_path.parent if "--log-file" not in argv
                                  else p.log_path), tmp),
            "log_queue": p.tlog.max_queued, "home": p.vehicle.home,
            "clock": None if p.clock is None else p.clock.period_s,
            "rt_priority": p.a.rt_priority, "spin_s": p.spin_s,
            "compiled_loop": p.burst is not None,
            "setup": p.setup is not None, "signing": p.signing_from,
            "ekf": p.vehicle.registry.get("EKF2_EN"), "telemetry": (obs, published),
        }
    finally:
        for ob in p.observers:
            ob.close = lambda: None  # the stub publisher has nothing to close
        p.shutdown()


# --- the tests ---------------------------------------------------------------------------------

def _options(ap: argparse.ArgumentParser) -> set[str]:
    return {a.option_strings[0] for a in ap._actions
            if a.option_strings and a.option_strings[0] not in ("-h", "--help")}


def _subparser(name: str) -> argparse.ArgumentParser:
    ap = launcher.build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]  # type: ignore[no-any-return]


def _tune_subparser(name: str) -> argparse.ArgumentParser:
    from groundstation.tuning import cli

    sub = next(a for a in cli.build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]  # type: ignore[no-any-return]


def test_every_option_has_a_row(capsys: pytest.CaptureFixture[str]) -> None:
    from fc import process

    # quad-fc's parser is built inside parse_args: its options are read from its --help.
    with pytest.raises(SystemExit):
        process.parse_args(["--help"])
    fc_options = set(re.findall(r"(--[a-z][a-z0-9-]+)", capsys.readouterr().out)) - {"--help"}
    for name, table, options in (("quad-sitl up", UP, _options(_subparser("up"))),
                                 ("quad-sitl fly", FLY, _options(_subparser("fly"))),
                                 ("quad-sitl campaign", CAMPAIGN,
                                  _options(_subparser("campaign"))),
                                 ("quad-fc", FC, fc_options),
                                 ("quad-tune envelope", ENVELOPE, _options(_tune_subparser(
                                     "envelope")))):
        assert set(table) == options, (name, "no row for", sorted(options - set(table)),
                                       "rows for no option", sorted(set(table) - options))


def _cases(table: dict[str, tuple[Row, ...]]) -> list[Any]:
    return [pytest.param(opt, row, id=f"{opt} {' '.join(row.args[1:])}"
                         f"{' with ' + ' '.join(row.with_) if row.with_ else ''}"
                         f"{' refused' if row.refused else ''}")
            for opt, rs in table.items() for row in rs]


@pytest.mark.parametrize(("option", "row"), _cases(UP))
def test_up_option(option: str, row: Row, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                   capsys: pytest.CaptureFixture[str]) -> None:
    base = ["up", "--state-dir", str(tmp_path / "s"), *row.with_]
    _check(option, row, base, lambda argv: run_launcher(argv, tmp_path, monkeypatch, capsys),
           expect_code=1)


@pytest.mark.parametrize(("option", "row"), _cases(FLY))
def test_fly_option(option: str, row: Row, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                    capsys: pytest.CaptureFixture[str]) -> None:
    base = ["fly", "hover", "--gains", GAINS, "--report", str(tmp_path / "r"), *row.with_]
    _check(option, row, base, lambda argv: run_launcher(argv, tmp_path, monkeypatch, capsys),
           expect_code=None)


def run_envelope(argv: list[str], tmp: Path, mp: pytest.MonkeyPatch,
                 capsys: pytest.CaptureFixture[str]) -> tuple[int | None, list[Any], str]:
    """`quad-tune envelope` with its flights recorded: (exit code, the flights asked for
    with the parameters' CTRL_TYPE, what it printed and wrote)."""
    from groundstation.tuning import cli, envelope

    got: list[Any] = []

    def fly(params: Any, v: float, leg_m: float, alt_m: float, sensors: str,
            seed: int) -> Any:
        got.append(("fly", len(params), params.get("CTRL_TYPE"), v, leg_m, alt_m, sensors,
                    seed))
        ok = v <= 6.0
        return envelope.CornerFlight(v, ok, "" if ok else "stub", 1.0, 0.01, v, 0.0, 1.0)

    mp.setattr(envelope, "fly_corner", fly)
    (tmp / "other").mkdir(exist_ok=True)
    argv = _paths(argv, tmp)
    code = cli.main(argv)
    out = capsys.readouterr()
    written = [(f.name, f.read_text()) for f in sorted((tmp / "other").glob("e.*"))]
    for f in (tmp / "other").glob("e.*"):
        f.unlink()
    return code, got + written, _normalise(out.out + out.err, tmp)


def run_campaign(argv: list[str], tmp: Path, mp: pytest.MonkeyPatch,
                 capsys: pytest.CaptureFixture[str]) -> tuple[int | None, list[Any], str]:
    """`quad-sitl campaign` with its flights recorded, not flown: (exit code, what the
    local pool or the Dask cluster was handed, what it printed)."""
    from groundstation.sitl import campaign

    got: list[Any] = []

    def flown(seeds: Any) -> list[Any]:
        nan = {c: float("nan") for c in campaign.COLUMNS}
        return [campaign.SeedResult(s, {**nan, "diverged": None, "alerts": [], "failed": None},
                                    0.0) for s in seeds]

    def local(spec: Any, seeds: Any, report: Path, jobs: int, done: Any) -> list[Any]:
        got.append(("local", spec, tuple(seeds), _normalise(str(report), tmp), jobs))
        return flown(seeds)

    def dask(spec: Any, seeds: Any, address: str, done: Any) -> list[Any]:
        got.append(("dask", spec, tuple(seeds), address))
        return flown(seeds)

    mp.setattr(campaign, "fly_local", local)
    mp.setattr(campaign, "fly_dask", dask)
    code = launcher.main(_paths(argv, tmp))
    out = capsys.readouterr()
    return code, [tuple(str(x) for x in g) for g in got], _normalise(out.out + out.err, tmp)


@pytest.mark.parametrize(("option", "row"), _cases(CAMPAIGN))
def test_campaign_option(option: str, row: Row, tmp_path: Path,
                         monkeypatch: pytest.MonkeyPatch,
                         capsys: pytest.CaptureFixture[str]) -> None:
    base = ["campaign", "hover", "--gains", GAINS, "--seeds", "0-1", "--report",
            str(tmp_path / "r"), *row.with_]
    _check(option, row, base, lambda argv: run_campaign(argv, tmp_path, monkeypatch, capsys),
           expect_code=0)


@pytest.mark.parametrize(("option", "row"), _cases(ENVELOPE))
def test_envelope_option(option: str, row: Row, tmp_path: Path,
                         monkeypatch: pytest.MonkeyPatch,
                         capsys: pytest.CaptureFixture[str]) -> None:
    base = ["envelope", "--gains", GAINS, *row.with_]
    _check(option, row, base, lambda argv: run_envelope(argv, tmp_path, monkeypatch, capsys),
           expect_code=0)


def _check(option: str, row: Row, base: list[str],
           run: Callable[[list[str]], tuple[int | None, list[Any], str]],
           expect_code: int | None) -> None:
    code, got, said = run([*base, *row.args])
    if row.refused is not None:
        assert code == 2, (code, said)
        assert row.refused in said and "error" in said, said
        assert not [g for g in got if g[0] == "child"], "refused, yet children were started"
        return
    assert code == expect_code, (code, said)
    code0, got0, said0 = run(base)
    assert code0 == expect_code, (code0, said0)
    assert (got, said) != (got0, said0), f"{option} changed nothing the processes get"


def test_fly_sensors_alone_fly_the_ekf_and_say_so(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`fly --sensors px4-gazebo` without --estimator: the FC and the offline cross-check
    both fly the EKF (like with like), as `up` would, and `fly` says so."""
    code, got, said = run_launcher(["fly", "circle_land", "--gains", GAINS, "--report",
                                    str(tmp_path / "r"), "--sensors", "px4-gazebo"],
                                   tmp_path, monkeypatch, capsys)
    assert code is None
    fc_argv = next(g for g in got if g[0] == "child" and g[1] == "fc1")[2]
    assert "'--estimator', 'ekf'" in fc_argv
    offline = next(g for g in got if g[0] == "offline")
    assert offline[6:8] == ("px4-gazebo", "ekf")
    assert "--sensors px4-gazebo without --estimator: flying on the EKF" in said
    code, got, said = run_launcher(["fly", "circle_land", "--gains", GAINS, "--report",
                                    str(tmp_path / "r"), "--sensors", "px4-gazebo",
                                    "--estimator", "truth"], tmp_path, monkeypatch, capsys)
    offline = next(g for g in got if g[0] == "offline")
    assert offline[6:8] == ("px4-gazebo", "truth") and "without --estimator" not in said


class StandInSimulator:
    """A simulator behind PX4's simulator interface, as far as an FC's start needs one: it
    listens on TCP, takes the FC's connection and sends HIL_STATE_QUATERNION (home)."""

    def __init__(self) -> None:
        from common import mavlink as ml

        self.link = ml.TcpLink(("127.0.0.1", 0), listen=True)
        self.url = f"tcp:127.0.0.1:{self.link.port}"
        self.state = ml.hil_state_quaternion(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                             47.1, 8.2, 410.0, (0.0, 0.0, 0.0))
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        deadline = time.monotonic() + 20.0
        while not self.done.is_set() and time.monotonic() < deadline:
            if self.link.connected or self.link.reconnect():
                self.link.send(self.state)
                self.link.recv(0.0)
            time.sleep(0.05)

    def close(self) -> None:
        self.done.set()
        self.thread.join(5.0)
        self.link.close()


@pytest.mark.parametrize(("option", "row"), _cases(FC))
def test_fc_option(option: str, row: Row, tmp_path: Path,
                   monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    if "SIMULATOR" in row.args:
        sim = StandInSimulator()
        row = Row(tuple(sim.url if a == "SIMULATOR" else a for a in row.args), row.with_)
        try:
            _check_fc(option, row, tmp_path, monkeypatch, capsys)
        finally:
            sim.close()
        return
    _check_fc(option, row, tmp_path, monkeypatch, capsys)


def _check_fc(option: str, row: Row, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
              capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--state-dir", str(tmp_path / "fc"), *row.with_]
    if row.refused is not None:
        with pytest.raises(SystemExit) as exc:
            fc_record([*base, *row.args], tmp_path, monkeypatch)
        said = capsys.readouterr().err
        assert exc.value.code == 2 and row.refused in said, said
        return
    got = fc_record([*base, *row.args], tmp_path, monkeypatch)
    got0 = fc_record(base, tmp_path, monkeypatch)
    changed = {k for k in got if got[k] != got0[k]}
    assert changed, f"{option} changed nothing the FC process has"
