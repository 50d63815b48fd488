"""PX4's simulator interface from the FC's side (issue 22 item 3): the TCP link
(common.mavlink.TcpLink), a step closed by HIL_SENSOR and flown with the
HIL_STATE_QUATERNION of its time stamp, body rates from the gyro (RotorPy 3.0 sends FLU rates
in the state message), a bad sample still answered, the control rate following the
simulator's; and the real `quad-fc --simulator` process against a simulator written here to
the interface: one answer per sample stamped with its time, a simulator that never listens,
one that drops the connection mid-flight and comes back."""

from __future__ import annotations

import math
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home, LocalTangentPlane
from common.hil import StateAssembler, state_fields
from common.state_layout import N_STATE, X_DPHI, X_DPSI, X_DTHETA
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import PlantRecorder, build_vehicle
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner

SIM_HOME = Home(40.0, -74.3, 0.0)  # RotorPy's reference point
PLANE = LocalTangentPlane(SIM_HOME)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def hsq(t_us: int, x: np.ndarray | None = None, frd_rates: tuple[float, ...] | None = None
        ) -> Any:
    """The HIL_STATE_QUATERNION of state ``x`` (at rest on the ground by default);
    ``frd_rates`` replaces its body rates (a simulator's own)."""
    x = np.zeros(N_STATE) if x is None else x
    fields = list(dict(state_fields(x, t_us, PLANE, exact=False))["HIL_STATE_QUATERNION"])
    if frd_rates is not None:
        fields[5:8] = frd_rates
    return ml.message_from_fields("HIL_STATE_QUATERNION", tuple(fields))


def hil_sensor(t_us: int, gyro_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
    """Accelerometer and gyro only (fields_updated 63), as RotorPy sends it."""
    return ml.message_from_fields("HIL_SENSOR", (t_us, 0.0, 0.0, -9.81, *gyro_frd, 0.0, 0.0,
                                                 0.0, 0.0, 0.0, 0.0, 25.0, 63, 0))


# --- the link ---------------------------------------------------------------------------------

def test_tcp_link_carries_packets_split_anywhere_and_counts_garbage() -> None:
    port = free_port()
    with ml.TcpLink(("127.0.0.1", port), listen=True) as server, \
            ml.TcpLink(("127.0.0.1", port), listen=False) as client:
        assert client.reconnect()
        deadline = time.monotonic() + 2.0
        while not server.reconnect() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert server.connected
        buf = client.pack(hsq(1000)) + client.pack(hil_sensor(1000))
        got: list[str] = []
        for i in range(len(buf)):  # one byte at a time: a packet spans many reads
            client.send_packets(buf[i:i + 1])
            got += [m.get_type() for m, _ in server.recv(0.01)]
        assert got == ["HIL_STATE_QUATERNION", "HIL_SENSOR"]
        client.send_packets(b"\x00garbage\x00" + client.pack(hil_sensor(2000)))
        time.sleep(0.05)
        after = [m.get_type() for m, _ in server.recv(0.05)]
        assert after == ["HIL_SENSOR"] and server.stats.bad_packets >= 1


def test_a_client_knows_when_the_simulator_is_gone_and_connects_again() -> None:
    port = free_port()
    client = ml.TcpLink(("127.0.0.1", port), listen=False)
    assert not client.reconnect()  # nobody listens: refused, not an exception
    server = ml.TcpLink(("127.0.0.1", port), listen=True)
    assert client.reconnect()
    server.reconnect()
    server.close()
    deadline = time.monotonic() + 2.0
    while client.connected and time.monotonic() < deadline:
        client.recv(0.05)
    assert not client.connected
    server = ml.TcpLink(("127.0.0.1", port), listen=True)
    assert client.reconnect() and client.connects == 2
    server.close()
    client.close()


def test_tcp_urls_are_loopback_only() -> None:
    assert ml.parse_tcp_url("tcp:localhost:4560") == ("127.0.0.1", 4560)
    for bad in ("udp:127.0.0.1:4560", "tcp:127.0.0.1", "tcp:10.0.0.1:4560", "4560"):
        with pytest.raises(ValueError):
            ml.parse_tcp_url(bad)


# --- the step ---------------------------------------------------------------------------------

def test_a_simulator_step_closes_on_hil_sensor_with_the_state_of_its_time() -> None:
    a = StateAssembler(sensor_closes=True)
    assert a.take(hsq(2000)) is None
    closed = a.take(hil_sensor(2000))
    assert closed is not None and closed.time_usec == 2000
    sensor, _gps = a.sensors(closed)
    assert sensor is not None and sensor.time_usec == 2000
    alone = a.take(hil_sensor(4000))  # no state of its time: the sample closes it alone
    assert alone is not None and alone.get_type() == "HIL_SENSOR" and a.unpaired == 1


def test_a_sample_without_its_state_is_flown_on_the_ekf_only(tmp_path: Path) -> None:
    v = _sim_vehicle(tmp_path)  # EKF2_EN 0: the truth, which this sample lacks
    v.on_plant(hsq(2000), 0.0)
    assert v.on_plant(hil_sensor(2000), 0.0)
    v.control_tick(0.0)
    answers = len(v.plant.sent)
    assert not v.on_plant(hil_sensor(4000), 0.0)
    assert v.bad_states == 1 and len(v.plant.sent) == answers + 1  # answered, not flown
    v.registry.set("EKF2_EN", 1.0)  # disarmed: taken at once
    assert v.estimation.use_ekf
    assert v.on_plant(hil_sensor(6000), 0.0) and v.state_t_us == 6000


def _sim_vehicle(tmp_path: Path) -> Any:
    reg = ParamRegistry(tmp_path / "params.json")
    gcs, _peer = ml.MemoryLink.pair(1, 1, 255, 190)
    return build_vehicle(reg, MissionStore(tmp_path / "mission.json"), SIM_HOME, 1, gcs,
                         PlantRecorder(), simulator=True)


def test_the_body_rates_come_from_the_gyro_not_the_state_message(tmp_path: Path) -> None:
    v = _sim_vehicle(tmp_path)
    # RotorPy's quirk: its state message carries FLU rates (pitch, yaw sign flipped).
    v.on_plant(hsq(2000, frd_rates=(0.1, -0.2, -0.3)), 0.0)
    assert v.on_plant(hil_sensor(2000, gyro_frd=(0.1, 0.2, 0.3)), 0.0)
    x = v.truth_x12
    # At level attitude the Euler rates are the FLU body rates: FRD (p, q, r) -> (p, -q, -r).
    assert (x[X_DPHI], x[X_DTHETA], x[X_DPSI]) == pytest.approx((0.1, -0.2, -0.3))


def test_a_bad_sample_is_still_answered_with_the_last_command(tmp_path: Path) -> None:
    v = _sim_vehicle(tmp_path)
    v.on_plant(hsq(2000), 0.0)
    assert v.on_plant(hil_sensor(2000), 0.0)
    v.control_tick(0.0)
    answers = len(v.plant.sent)
    v.on_plant(hsq(4000), 0.0)
    assert not v.on_plant(hil_sensor(4000, gyro_frd=(math.nan, 0.0, 0.0)), 0.0)
    assert v.bad_states == 1 and len(v.plant.sent) == answers + 1
    assert v.plant.sent[-1] == v.last_actuator


def test_the_control_rate_follows_the_simulators(tmp_path: Path) -> None:
    v = _sim_vehicle(tmp_path)
    texts: list[str] = []
    v.status.listeners.append(lambda sev, text: texts.append(text))
    for k in range(1, 20):  # 250 Hz
        v.on_plant(hsq(4000 * k), 0.0)
        v.on_plant(hil_sensor(4000 * k), 0.0)
    assert v.registry.get("CTRL_RATE_HZ") == 250.0
    assert any("Simulator steps at 250 Hz" in t for t in texts), texts


# --- the process ------------------------------------------------------------------------------

class Simulator:
    """A simulator on PX4's interface, written here: listens, waits for a HEARTBEAT, then
    each step sends HIL_STATE_QUATERNION and HIL_SENSOR and waits for the answer."""

    def __init__(self, port: int) -> None:
        self.link = ml.TcpLink(("127.0.0.1", port), listen=True, sysid=1, compid=250)
        self.t_us = 0
        self.answers: list[Any] = []

    def wait_autopilot(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.link.reconnect() and any(m.get_type() == "HEARTBEAT"
                                             for m, _ in self.link.recv(0.05)):
                return
            time.sleep(0.01)
        raise AssertionError("no autopilot connected and said HEARTBEAT")

    def step(self, timeout_s: float = 1.0) -> list[Any]:
        """One step (2 ms); the HIL_ACTUATOR_CONTROLS that came back within ``timeout_s``."""
        self.t_us += 2000
        self.link.send(hsq(self.t_us))
        self.link.send(hil_sensor(self.t_us))
        got: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while not got and time.monotonic() < deadline:
            got = [m for m, _ in self.link.recv(0.01)
                   if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        self.answers += got
        return got

    def close(self) -> None:
        self.link.close()


def _fc(tmp_path: Path, port: int, gcs_port: int) -> runner.Child:
    return runner.spawn("fc", ["fc", "--simulator", f"tcp:127.0.0.1:{port}", "--state-dir",
                               str(tmp_path / "fc"), "--gcs-target", f"127.0.0.1:{gcs_port}",
                               "--api-target", "none"], stderr_path=tmp_path / "fc.stderr")


@pytest.mark.process
@pytest.mark.usefixtures("kernels_warm")
def test_quad_fc_waits_for_a_simulator_that_never_listens(tmp_path: Path) -> None:
    fc = _fc(tmp_path, free_port(), free_port())
    try:
        deadline = time.monotonic() + 60.0
        stderr = ""
        while "waiting for the simulator" not in stderr and time.monotonic() < deadline:
            time.sleep(0.2)
            stderr = (tmp_path / "fc.stderr").read_text()
        assert "waiting for the simulator to accept a connection on tcp:127.0.0.1:" in stderr
        assert fc.returncode is None  # still waiting, as PX4 does
        with pytest.raises(runner.ProcessFailed):
            fc.wait_line("READY", 1.0)  # never ready: nothing to arm
    finally:
        assert fc.stop() == 0


@pytest.mark.process
@pytest.mark.usefixtures("kernels_warm")
def test_quad_fc_answers_every_sample_once_and_comes_back_after_a_drop(tmp_path: Path) -> None:
    port = free_port()
    sim = Simulator(port)
    with ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190) as gcs_link:
        fc = _fc(tmp_path, port, gcs_link.port)
        try:
            sim.wait_autopilot(60.0)
            sim.step(5.0)  # the first fix: home; the FC gets ready
            fc.wait_line("READY", 60.0)
            sim.answers.clear()
            for _ in range(200):
                got = sim.step()
                assert len(got) == 1 and got[0].time_usec == sim.t_us
            client = MavClient(gcs_link)
            client.wait_heartbeat(10.0)
            # Only accelerometer and gyro come (as from RotorPy): the rest is absent.
            imu = ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            absent = (ml.MAV_SYS_STATUS_SENSOR_GPS | ml.MAV_SYS_STATUS_SENSOR_3D_MAG
                      | ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
            status = client.wait_for(  # the first since the samples came (older ones queued)
                lambda m: m.get_type() == "SYS_STATUS"
                and m.onboard_control_sensors_present & imu == imu, 10.0, "the IMU present")
            assert not status.onboard_control_sensors_present & absent
            sim.close()  # the simulator goes away mid-run
            client.wait_for(lambda m: m.get_type() == "STATUSTEXT"
                            and "Simulator connection lost" in m.text, 10.0, "lost said")
            sim = Simulator(port)
            sim.wait_autopilot(10.0)
            client.wait_for(lambda m: m.get_type() == "STATUSTEXT"
                            and "Simulator reconnected" in m.text, 10.0, "reconnect said")
            assert len(sim.step()) == 1
        finally:
            sim.close()
            fc.stop()


@pytest.mark.process
@pytest.mark.usefixtures("kernels_warm")
def test_our_fc_on_our_plant_over_pxs_tcp_interface_flies_as_offline(tmp_path: Path) -> None:
    """The path PX4's own firmware would take with our plant: `quad-plant --listen tcp:`, our
    FC connected by `quad-sitl fly --simulator`; the same model on both sides, so SITL and
    offline agree (the plant sends the exact state, STATE64, before its HIL_SENSOR)."""
    import json

    from missions import Loop, gains_path, read_parm

    params = Loop.PAPER.applied(read_parm(gains_path("paper-pso")))
    plant = runner.start("plant", ["sim_plant", "--listen", "tcp:127.0.0.1:0", "--unpaced",
                                   *(f"--param={k}={v!r}" for k, v in params.items())],
                         tmp_path)
    try:
        r = runner.run(["groundstation.sitl.launcher", "fly", "hover", "--gains",
                        str(gains_path("paper-pso")), "--simulator",
                        f"tcp:127.0.0.1:{plant.ready['port']}", "--hover-s", "6",
                        "--report", str(tmp_path / "report"), "--timeout", "120"], 180)
    finally:
        plant.stop()
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    doc = json.loads((tmp_path / "report" / "report.json").read_text())
    assert doc["verdict"] == "agree", doc["ise_rel_diff"]
