"""quad-gcs: the CLI against an in-process vehicle (MemoryLink), and the real command over UDP."""

import math
import socket
import threading
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from common.parameters import PARAMS, SPEC_BY_NAME
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.services.params import f32
from groundstation.gcs import cli as gcs_cli
from groundstation.gcs.commands import fmt32
from groundstation.sitl import runner
from missions import gains_path, mission_path, read_mission_file, read_parm
from tests.protocol.test_fc_params import Vehicle
from tests.protocol.test_mission_protocol import _same

ROOT = Path(__file__).resolve().parents[2]
BROKEN = Path(__file__).parents[1] / "data" / "broken"
ARM, SET_MODE = ml.MAV_CMD_COMPONENT_ARM_DISARM, ml.MAV_CMD_DO_SET_MODE
ON_GROUND, IN_AIR = ml.MAV_LANDED_STATE_ON_GROUND, ml.MAV_LANDED_STATE_IN_AIR


class Sim(Vehicle):
    """The Vehicle harness plus what an FC shell adds: HEARTBEAT and telemetry at 20 Hz,
    arming, PX4 modes, offboard setpoints (moves 0.25 m per tick towards the target),
    HOME_POSITION on REQUEST_MESSAGE. ``calls`` records (command, params) of handled commands."""

    def __init__(self, handlers=None, telemetry=True, home=True, **kw):
        super().__init__(handlers=handlers, **kw)
        self.calls, self.telemetry, self.home = [], telemetry, home
        self.armed, self.landed = False, ON_GROUND
        self.custom_mode = ml.px4_custom_mode(ml.PX4_MAIN_AUTO, ml.PX4_AUTO_LOITER)
        self.pos, self.target = [0.0, 0.0, 0.0], None
        defaults = {ARM: self._arm, SET_MODE: self._mode,
                    ml.MAV_CMD_REQUEST_MESSAGE: self._request}
        for cmd in (ml.MAV_CMD_NAV_TAKEOFF, ml.MAV_CMD_NAV_LAND,
                    ml.MAV_CMD_NAV_RETURN_TO_LAUNCH, ml.MAV_CMD_MISSION_START):
            defaults[cmd] = self._accept
        for cmd, fn in defaults.items():
            if cmd not in (handlers or {}):
                self.svc.commands.register(cmd, fn)
        wrapped = dict(self.svc.commands.handlers)
        for cmd, fn in wrapped.items():
            self.svc.commands.register(cmd, self._recording(fn))

    def _recording(self, fn):
        def handler(cmd, params, sender):
            self.calls.append((cmd, params))
            return fn(cmd, params, sender)
        return handler

    def _accept(self, cmd, params, sender):
        return ml.MAV_RESULT_ACCEPTED

    def _arm(self, cmd, params, sender):
        self.armed = params[0] == 1.0
        return ml.MAV_RESULT_ACCEPTED

    def _mode(self, cmd, params, sender):
        self.custom_mode = ml.px4_custom_mode(int(params[1]), int(params[2]))
        return ml.MAV_RESULT_ACCEPTED

    def _request(self, cmd, params, sender):
        if not self.home:
            return ml.MAV_RESULT_UNSUPPORTED
        self.link.send(ml.home_position(47.397742, 8.545594, 488.0))
        return ml.MAV_RESULT_ACCEPTED

    def _telemetry(self):
        base = ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            ml.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.link.send(ml.heartbeat(base, self.custom_mode, ml.MAV_STATE_STANDBY))
        if not self.telemetry:
            return
        offboard = ml.px4_decode_custom_mode(self.custom_mode)[0] == ml.PX4_MAIN_OFFBOARD
        if offboard and self.target is not None:
            d = [t - p for t, p in zip(self.target, self.pos, strict=True)]
            n = math.hypot(*d)
            step = min(1.0, 0.25 / n) if n > 0 else 0.0
            self.pos = [p + step * c for p, c in zip(self.pos, d, strict=True)]
        gyro = ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_GPS
        self.link.send(ml.sys_status(gyro, gyro, ml.MAV_SYS_STATUS_SENSOR_3D_GYRO))
        self.link.send(ml.extended_sys_state(self.landed))
        self.link.send(ml.local_position_ned(0, self.pos, (0.0, 0.0, 0.0)))
        self.link.send(ml.global_position_int(0, 47.397742, 8.545594, 488.0 - self.pos[2],
                                              -self.pos[2], (0.0, 0.0, 0.0), 0.0))

    def _run(self):
        next_s = 0.0
        while not self._stop.is_set():
            for m, addr in self.link.recv(0.01):
                if (not self.svc.handle(m, addr, time.monotonic())
                        and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"):
                    self.target = (m.x, m.y, m.z)
            self.svc.tick(time.monotonic())
            if time.monotonic() >= next_s:
                next_s = time.monotonic() + 0.05
                self._telemetry()


class Gcs:
    """Runs gcs_cli.run against a Sim; counts links opened (0 means nothing was sent)."""

    def __init__(self, sim):
        self.sim, self.opened = sim, 0

    def factory(self, connect, sysid, compid):
        self.opened += 1
        link = ml.MemoryLink(sysid, compid, name=f"gcs{self.opened}")
        self.sim.link.connect(link)
        return link

    def __call__(self, *argv, timeout=3.0):
        return gcs_cli.run(["--connect", "udpin:127.0.0.1:14550", "--timeout", str(timeout),
                            *map(str, argv)], link_factory=self.factory)


@pytest.fixture
def sim():
    with Sim() as v:
        yield v


@pytest.fixture
def gcs(sim):
    return Gcs(sim)


# --- parameters ------------------------------------------------------------------------------

def test_params_load_paper_pso_reads_back_every_value(capsys):
    reg = ParamRegistry(None)
    for name in read_parm(gains_path("paper-pso")):
        reg.set(name, 1.5)  # start away from the file's values
    with Sim(registry=reg) as v:
        assert Gcs(v)("params", "load", gains_path("paper-pso")) == 0
        wanted = read_parm(gains_path("paper-pso"))
        assert len(wanted) == 12
        for name, value in wanted.items():
            assert v.registry.get(name) == pytest.approx(value, rel=1e-6), name
    assert "read back 12 equal" in capsys.readouterr().out


def test_parm_with_refused_value_is_refused_locally_and_sends_nothing(sim, gcs, tmp_path,
                                                                      capsys):
    parm = tmp_path / "bad.parm"
    parm.write_text("SMC_LAM_Z 9.0\nSMC_K_Z -1\n")
    before = sim.registry.values()
    assert gcs("params", "load", parm) == 2
    err = capsys.readouterr().err
    assert f"{parm}:2" in err and "SMC_K_Z" in err
    assert gcs.opened == 0 and sim.registry.values() == before


def test_param_refused_by_vehicle_exits_1_and_changes_nothing(sim, gcs, capsys):
    before = sim.registry.values()
    assert gcs("params", "set", "SMC_K_Z", "-1") == 1
    err = capsys.readouterr().err
    assert "SMC_K_Z" in err and "range" in err and err.count("\n") == 1
    assert sim.registry.values() == before and sim.svc.params.refused_sets == 1


def test_params_load_refused_by_vehicle_restores_the_rest(tmp_path, capsys):
    # A vehicle whose SMC_K_Z bound is tighter than ours: the file passes read_parm, the
    # vehicle refuses SMC_K_Z, and the gains already set are put back.
    import dataclasses
    specs = tuple(dataclasses.replace(s, max=0.1, default=0.05)
                  if s.name == "SMC_K_Z" else s for s in PARAMS)
    reg = ParamRegistry(None, specs=specs)
    reg.set("SMC_K_Z", 0.05)
    reg.set("SMC_LAM_ROLL", 10.0)
    before = reg.values()
    with Sim(registry=reg) as v:
        assert Gcs(v)("params", "load", gains_path("paper-pso")) == 1
    err = capsys.readouterr().err
    assert "SMC_K_Z (asked 0.33234, kept 0.05)" in err and "restored" in err
    assert {n: f32(x) for n, x in reg.values().items()} == {n: f32(x) for n, x in before.items()}


@pytest.mark.parametrize(("value", "text"), [
    (10.0, "10"), (0.3, "0.3"), (1e-5, "1e-05"), (0.75, "0.75"), (123456.0, "123456"),
    (1e16, "1e+16"), (0.33234, "0.33234"), (-2.5, "-2.5")])
def test_fmt32_prints_a_float32_as_a_ground_station_does(value, text):
    # The shortest text that reads back to the float32, in plain notation where a ground
    # station uses it (%g wrote 10 as 1e+01).
    got = fmt32(f32(value))
    assert got == text and f32(float(got)) == f32(value)


def test_params_get_set_save(sim, gcs, tmp_path, capsys):
    assert gcs("params", "get", "SMC_K_Z") == 0
    assert "SMC_K_Z = 0.33234" in capsys.readouterr().out
    assert gcs("params", "set", "NAV_ACC_RAD", "0.75") == 0
    assert "NAV_ACC_RAD = 0.75 (was 10)" in capsys.readouterr().out  # fmt32(10.0)
    out = tmp_path / "all.parm"
    assert gcs("params", "save", out) == 0
    saved = read_parm(out)
    assert list(saved) == [s.name for s in PARAMS]
    assert saved["NAV_ACC_RAD"] == 0.75 and saved["SMC_K_Z"] == 0.33234
    assert saved["SMC_LAM_ROLL"] == SPEC_BY_NAME["SMC_LAM_ROLL"].default
    assert gcs("params", "save", tmp_path / "all.txt") == 2  # wrong suffix: not connected
    assert gcs("params", "get", "NO_SUCH_PARAM", timeout=0.3) == 3
    assert "NO_SUCH_PARAM" in capsys.readouterr().err


# --- missions --------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(p.name for p in BROKEN.iterdir() if p.suffix != ".parm"))
def test_broken_mission_file_is_refused_with_place_and_nothing_sent(sim, gcs, capsys, name):
    path = BROKEN / name
    assert gcs("mission", "upload", path) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"quad-gcs: {path}:") and "\n" not in err
    assert gcs.opened == 0 and sim.store.get() == ()


@pytest.mark.parametrize("name", ["circle_land.plan", "circle_land.waypoints"])
def test_mission_upload_download_round_trip_and_clear(sim, gcs, tmp_path, name):
    src = ROOT / "missions" / name
    mission, _ = read_mission_file(src)
    assert gcs("mission", "upload", src) == 0
    assert _same(sim.store.get(), mission)
    for suffix in (".plan", ".waypoints"):
        out = tmp_path / f"down{suffix}"
        assert gcs("mission", "download", out) == 0
        back, home = read_mission_file(out)
        assert _same(back, mission)
        assert home == pytest.approx((47.397742, 8.545594, 488.0), abs=1e-6)
    assert gcs("mission", "clear") == 0
    assert sim.store.get() == ()
    assert gcs("mission", "download", tmp_path / "empty.plan") == 0
    assert not (tmp_path / "empty.plan").exists()


def test_mission_refused_by_vehicle_exits_1(tmp_path, capsys):
    with Sim(store=MissionStore(None)) as v:
        v.svc.mission.max_items = 2  # too small for the shipped mission
        assert Gcs(v)("mission", "upload", mission_path("circle_land")) == 1
        assert v.store.get() == ()
    assert "MAV_MISSION_NO_SPACE" in capsys.readouterr().err


# --- commands and modes ----------------------------------------------------------------------

@pytest.mark.parametrize("name, main, sub", [
    ("hold", 4, 3), ("loiter", 4, 3), ("mission", 4, 4), ("takeoff", 4, 2), ("land", 4, 6),
    ("rtl", 4, 5), ("offboard", 6, 0), ("posctl", 3, 0)])
def test_mode_maps_to_px4_main_and_sub_mode(sim, gcs, name, main, sub):
    assert gcs("mode", name) == 0
    cmd, params = sim.calls[-1]
    assert cmd == SET_MODE and params[:3] == (ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
    assert gcs_cli.mode_name(sim.custom_mode) == ("hold" if name == "loiter" else name)


def test_commands_map_to_mav_cmd_and_params(sim, gcs):
    assert gcs("arm") == 0 and sim.calls[-1] == (ARM, (1.0, 0.0, 0, 0, 0, 0, 0))
    assert sim.armed
    assert gcs("disarm", "--force") == 0 and sim.calls[-1][1][:2] == (0.0, 21196.0)
    assert gcs("takeoff", "2.5") == 0
    cmd, params = sim.calls[-1]
    assert cmd == ml.MAV_CMD_NAV_TAKEOFF and params[6] == 2.5 and math.isnan(params[4])
    assert gcs("land") == 0 and sim.calls[-1][0] == ml.MAV_CMD_NAV_LAND
    assert gcs("rtl") == 0 and sim.calls[-1][0] == ml.MAV_CMD_NAV_RETURN_TO_LAUNCH
    assert gcs("mission", "start") == 0 and sim.calls[-1][0] == ml.MAV_CMD_MISSION_START
    assert sim.calls[-1][1][0] == 0.0
    assert gcs("mission", "start", "3") == 0 and sim.calls[-1][1][0] == 3.0
    n = len(sim.calls)
    assert gcs("takeoff", "-1") == 2 and gcs("mode", "acro") == 2 and gcs("takeoff", "x") == 2
    assert len(sim.calls) == n


@pytest.mark.parametrize("argv, cmd", [(("arm",), ARM), (("mode", "offboard"), SET_MODE)])
def test_denied_command_exits_1_naming_the_result(capsys, argv, cmd):
    with Sim(handlers={cmd: lambda c, p, s: ml.MAV_RESULT_DENIED}) as v:
        assert Gcs(v)(*argv) == 1
    err = capsys.readouterr().err
    assert "MAV_RESULT_DENIED" in err and err.count("\n") == 1 and "system 1" in err


def test_unsupported_command_exits_1(capsys):
    with Sim() as v:
        v.svc.commands.handlers.pop(ml.MAV_CMD_NAV_LAND)
        assert Gcs(v)("land") == 1
    assert "NAV_LAND refused by system 1: MAV_RESULT_UNSUPPORTED" in capsys.readouterr().err


# --- offboard, status, wait-landed -----------------------------------------------------------

def test_goto_streams_then_switches_to_offboard_and_reaches_target(sim, gcs, capsys):
    assert gcs("goto", "1", "2", "-2", "--yaw", "90", "--hold", "5", "--tolerance", "0.1") == 0
    out = capsys.readouterr().out
    assert "offboard accepted" in out and "at NED (1.00, 2.00, -2.00) m" in out
    assert sim.calls[0] == (SET_MODE, (ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6.0, 0.0,
                                       0, 0, 0, 0))
    assert sim.target == pytest.approx((1.0, 2.0, -2.0))


def test_goto_not_reached_within_hold_exits_3(capsys):
    with Sim() as v:
        v.svc.commands.register(SET_MODE, lambda c, p, s: ml.MAV_RESULT_ACCEPTED)  # stays put
        assert Gcs(v)("goto", "5", "0", "-2", "--hold", "0.3") == 3
    cap = capsys.readouterr()
    assert "at NED (0.00, 0.00, 0.00)" in cap.out and "not within 0.3 m" in cap.err


def test_goto_refused_offboard_exits_1(capsys):
    with Sim(handlers={SET_MODE: lambda c, p, s: ml.MAV_RESULT_TEMPORARILY_REJECTED}) as v:
        assert Gcs(v)("goto", "1", "0", "-1") == 1
        assert v.target == (1.0, 0.0, -1.0)  # setpoints came before the mode switch
    assert "DO_SET_MODE refused by system 1: MAV_RESULT_TEMPORARILY_REJECTED" in \
        capsys.readouterr().err


def test_status_prints_every_message(sim, gcs, capsys):
    sim.armed = True
    assert gcs("status") == 0
    out = capsys.readouterr().out
    for words in ("mode hold, armed", "gyro ok", "gps FAIL", "landed: ON_GROUND",
                  "local NED: x 0.00", "lat 47.3977420 lon 8.5455940", "home: lat 47.3977420"):
        assert words in out, (words, out)


def test_status_without_home_or_telemetry(capsys):
    with Sim(home=False) as v:
        assert Gcs(v)("status") == 0
        assert "home: not sent" in capsys.readouterr().out
        v.telemetry = False
        t0 = time.monotonic()
        assert Gcs(v)("status", timeout=0.5) == 3
        assert time.monotonic() - t0 < 2.0
    assert "no EXTENDED_SYS_STATE, GLOBAL_POSITION_INT" in capsys.readouterr().err


def test_wait_landed(sim, gcs, capsys):
    sim.armed, sim.landed = True, IN_AIR

    def land_later():
        time.sleep(0.3)
        sim.landed = ON_GROUND
        time.sleep(0.2)
        sim.armed = False
    threading.Thread(target=land_later, daemon=True).start()
    assert gcs("wait-landed", "--timeout", "3") == 0
    out = capsys.readouterr().out
    assert "IN_AIR, armed" in out and "on the ground and disarmed" in out
    sim.armed = True
    assert gcs("wait-landed", "--timeout", "0.3") == 3
    assert "ON_GROUND, armed" in capsys.readouterr().err


def test_other_vehicle_and_bad_usage(sim, gcs, capsys):
    assert gcs("--sysid", "2", "params", "get", "SMC_K_Z", timeout=0.3) == 3
    assert "heard system(s) 1 (--sysid?)" in capsys.readouterr().err
    assert gcs_cli.run(["--connect", "tcp:x", "status"]) == 2
    assert gcs_cli.run(["--connect", "udpout:10.0.0.1:14550", "status"]) == 2
    assert gcs_cli.run(["status", "--bogus"]) == 2
    assert gcs_cli.run([]) == 2


# --- the real transport ----------------------------------------------------------------------

class UdpVehicle:
    """FcMavlinkServices on a real UdpLink bound to 127.0.0.1:0 (or sending to ``remote``),
    with a 10 Hz HEARTBEAT, pumped by a thread."""

    def __init__(self, remote=None):
        self.link = ml.UdpLink(bind=("127.0.0.1", 0), remote=remote, sysid=1, compid=1)
        self.registry = ParamRegistry(None)
        self.svc = FcMavlinkServices(self.link, self.registry, MissionStore(None))
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        next_s = 0.0
        while not self._stop.is_set():
            for m, addr in self.link.recv(0.02):
                self.svc.handle(m, addr, time.monotonic())
            if time.monotonic() >= next_s:
                next_s = time.monotonic() + 0.1
                self.link.send(ml.heartbeat(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                            ml.MAV_STATE_STANDBY))

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2.0)
        self.link.close()


def _cli(*argv, timeout=20):
    return runner.run(["groundstation.gcs.cli", *argv], timeout)


@pytest.mark.process
def test_real_command_over_udpout():
    with UdpVehicle() as v:
        v.registry.set("SMC_K_Z", 0.125)
        p = _cli("--connect", f"udpout:127.0.0.1:{v.link.port}", "--timeout", "5",
                 "params", "get", "SMC_K_Z")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "SMC_K_Z = 0.125"


@pytest.mark.process
def test_real_command_times_out_with_exit_3():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:  # bound, never answers
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        t0 = time.monotonic()
        p = _cli("--connect", f"udpout:127.0.0.1:{port}", "--timeout", "0.5",
                 "params", "get", "SMC_K_Z")
    assert p.returncode == 3
    assert time.monotonic() - t0 < 10
    assert p.stderr.strip() == (f"quad-gcs: timeout: no HEARTBEAT from system 1 on "
                                f"udpout:127.0.0.1:{port} within 0.5 s; is the vehicle "
                                "running and is the address right?")


@pytest.mark.process
def test_udpin_waits_for_the_vehicle_to_send_to_us(capsys):
    # The default factory (a real UdpLink) bound where the vehicle sends, as PX4 SITL does.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with UdpVehicle(remote=("127.0.0.1", port)):
        code = gcs_cli.run(["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "5",
                            "params", "set", "SMC_K_X", "0.5"])
    assert code == 0
    assert "SMC_K_X = 0.5 (was 1e-05)" in capsys.readouterr().out


def _start(argv, tmp_path, name):
    """A child process (groundstation.sitl.runner); returns (child, its READY line), waiting
    at most 20 s for READY."""
    child = runner.spawn(name, argv, stderr_path=tmp_path / f"{name}.stderr")
    try:
        line, _ = child.wait_line("READY", 20)
    except runner.ProcessFailed as exc:
        child.stop()
        pytest.fail(f"{name} gave no READY line: {exc}")
    return child, line


def _stop(child):
    child.stop()


@pytest.mark.process
def test_flight_against_the_real_fc_process(tmp_path):
    plant, ready = _start(["sim_plant", "--port", "0", "--speed", "4"], tmp_path, "plant")
    procs = [plant]
    try:
        port = ready.split("port=")[1].split()[0]
        fc, ready = _start(["fc", "--plant", f"127.0.0.1:{port}", "--gcs-target", "none",
                            "--api-target", "none", "--state-dir", str(tmp_path / "fc")],
                           tmp_path, "fc")
        procs.append(fc)
        listen = ready.split("listen=")[1].split()[0]

        def gcs(*argv):
            p = _cli("--connect", f"udpout:127.0.0.1:{listen}", "--timeout", "5", *argv)
            assert p.returncode == 0, (argv, p.stdout, p.stderr)
            return p.stdout
        assert "landed: ON_GROUND" in gcs("status")
        assert "read back 12 equal" in gcs("params", "load", str(gains_path("paper-pso")))
        gcs("mission", "upload", str(mission_path("circle_land")))
        gcs("mission", "download", str(tmp_path / "down.plan"))
        assert _same(read_mission_file(tmp_path / "down.plan")[0],
                     read_mission_file(mission_path("circle_land"))[0])
        deadline = time.monotonic() + 15  # arming needs plant state: wait for pre-arm ok
        while "prearm ok" not in (out := gcs("status")) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "prearm ok" in out, out
        gcs("arm")
        gcs("takeoff", "1")
        gcs("land")
        assert "on the ground and disarmed" in gcs("wait-landed", "--timeout", "20")
    finally:
        for proc in reversed(procs):
            _stop(proc)


PARSER_PROBE = """import sys
from groundstation.gcs.cli import build_parser
p = build_parser(sys.argv[1:])
print(sorted(m for m in ("numba", "groundstation.telemetry.view",
                         "groundstation.telemetry.report", "zenoh") if m in sys.modules))
print(p.format_help())
p.parse_args(sys.argv[1:])
"""


@pytest.mark.process
def test_a_mavlink_command_does_not_load_the_telemetry_commands_modules(tmp_path: Path) -> None:
    """`quad-gcs arm` and the like start without the telemetry views' modules (they pull in
    the flight-log layout and numba); `quad-gcs view ...` still gets view's own options, and
    the top-level help still lists every command. In a fresh interpreter: this one has them
    loaded already."""
    probe = tmp_path / "probe.py"
    probe.write_text(PARSER_PROBE)
    light = runner.run(["--help"], 60, script=probe)
    assert light.returncode == 0, light.stderr
    assert light.stdout.partition("\n")[0] == "[]", light.stdout
    assert all(name in light.stdout for name in gcs_cli.TELEMETRY_COMMANDS)
    arm = runner.run(["arm"], 60, script=probe)
    assert arm.returncode == 0 and arm.stdout.partition("\n")[0] == "[]", arm.stdout
    view = runner.run(["view", "--help"], 60, script=probe)
    assert "groundstation.telemetry.view" in view.stdout.partition("\n")[0], view.stdout
    assert "--save FILE.rrd" in view.stdout, view.stdout
