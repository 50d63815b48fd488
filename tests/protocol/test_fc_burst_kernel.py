"""The FC's compiled lockstep loop (fc.vehicle.burst) tick by tick against the Python path,
on a real UDP socket on 127.0.0.1: two vehicles take the same plant's steps (px4-gazebo
sensors and their GPS fixes, the paper's disturbance) through a take-off, a hold and a
landing and the ticks disarmed before and after, on the truth and on the EKF; one runs
every tick it can in the compiled loop, the other every tick in Python.
After every tick their state, estimator, controller, battery, rotor commands and log are
the same to the bit."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home
from common.hil import PLANT_COMPID, StepDecoder
from common.mavlink import codec as mlcodec
from common.mavlink.modes import OFFBOARD
from common.state_layout import X_Z
from fc.vehicle.burst import STOP_FOREIGN, FcBurst
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import COMPID, build_vehicle
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensors import load_profile
from tests.unit.test_fc_tick import _Log, _Port

TICKS, ARM_AT, LAND_AT = 6000, 300, 1900


def _vehicle(plant_link: object | None, ekf_on: bool,
             params: dict[str, float] | None = None) -> tuple[object, _Log]:
    reg = ParamRegistry(None)
    reg.set("EKF2_EN", 1.0 if ekf_on else 0.0)
    for name, value in (params or {}).items():
        reg.set(name, value)
    log = _Log()
    v = build_vehicle(reg, MissionStore(None), Home(), 1, ml.MemoryLink(1, 1, name="gcs"),
                      plant=plant_link, log=log)
    v.warm_up()
    return v, log


def _same(fast: object, slow: object, k: int) -> None:
    f, s = fast.flight, slow.flight  # type: ignore[attr-defined]
    fe, se = fast.estimation, slow.estimation  # type: ignore[attr-defined]
    for a, b in ((f.x, s.x), (f.out, s.out), (f.ref, s.ref), (f.cstate, s.cstate),
                 (f.cfg, s.cfg), (f.battery.state, s.battery.state), (fe.est, se.est),
                 (fe.book, se.book), (fe.meas, se.meas), (fe.x12, se.x12),
                 (fast.truth_x12, slow.truth_x12)):  # type: ignore[attr-defined]
        assert a.tobytes() == b.tobytes(), k
    for name in ("t_s", "dt_s", "on_ground", "armed", "mode"):
        assert getattr(f, name) == getattr(s, name), (k, name)
    for name in ("ticks", "state_t_us", "last_actuator"):
        assert getattr(fast, name) == getattr(slow, name), (k, name)
    assert fe.samples == se.samples and fe.bad_messages == se.bad_messages, k


def _fast_tick(v: object, burst: FcBurst, link: ml.UdpLink, now: float) -> int:
    """One tick of the fast vehicle: the compiled loop's when it is plain, else Python's
    (fc.process.FcProcess.take_plant); the compiled ticks run."""
    if FcBurst.plain(v, False):
        end = burst.run(v, now + 1.0, 0.0, [link.fileno()], max_ticks=1)
        assert end is not None
        if end.why != STOP_FOREIGN:
            return end.ticks
        msgs = end.foreign
    else:
        msgs = link.recv(1.0, limit=1)
    due = False
    for m, _ in msgs:
        due = v.on_plant(m, now) or due  # type: ignore[attr-defined]
    if due:
        v.control_tick(now)  # type: ignore[attr-defined]
    return 0


class _Pair:
    """A plant on a real UDP socket on 127.0.0.1 and two vehicles on its steps: ``fast``
    on a link the compiled loop reads, ``slow`` fed the pymavlink messages in Python."""

    def __init__(self, plant: Plant, ekf_on: bool, params: dict[str, float] | None = None
                 ) -> None:
        plant.warm_up()
        self.plant = plant
        self.sender = mlcodec.Codec(1, PLANT_COMPID, ml.LinkStats())
        self.parse = mlcodec.Codec(1, 1, ml.LinkStats())
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.link = ml.UdpLink(bind=("127.0.0.1", 0), remote=self.sock.getsockname(), sysid=1,
                               compid=COMPID)
        self.link.decode_datagrams_with(StepDecoder())
        self.fast, self.fast_log = _vehicle(self.link, ekf_on, params)
        self.slow, self.slow_log = _vehicle(None, ekf_on, params)
        self.burst = FcBurst()

    def tick(self, k: int, now: float) -> int:
        """One plant step to both vehicles, their answers compared; the compiled ticks."""
        fast, slow = self.fast, self.slow
        data = self.plant.packets(_Port(self.sender))
        self.sock.sendto(data, ("127.0.0.1", self.link.port))
        ticks = _fast_tick(fast, self.burst, self.link, now)
        for m in self.parse.parse_datagram(data):
            if slow.on_plant(m, now):  # type: ignore[attr-defined]
                slow.control_tick(now)  # type: ignore[attr-defined]
        answer, _ = self.sock.recvfrom(1000)
        assert answer == slow.last_actuator, k  # type: ignore[attr-defined]
        _same(fast, slow, k)
        self.plant.command(self.parse.parse_datagram(answer)[0])
        self.plant.advance()
        return ticks

    def close(self) -> None:
        self.link.close()
        self.sock.close()


@pytest.mark.parametrize("ekf_on", [False, True], ids=["truth", "ekf"])
def test_the_compiled_loop_ticks_as_the_python_path_to_the_bit(ekf_on: bool) -> None:
    pair = _Pair(Plant(QuadParams(), Disturbance("paper"), 1000.0, 500.0, Home(),
                       sensors=load_profile("px4-gazebo", 500.0), seed=7), ekf_on)
    fast, slow = pair.fast, pair.slow
    compiled = compiled_disarmed = 0
    try:
        for k in range(TICKS):
            if k == ARM_AT:
                for v in (fast, slow):
                    assert v.arm(force=True) is None and v.flight.takeoff(2.0) is None
            if k == LAND_AT:
                for v in (fast, slow):
                    assert v.flight.land() is None
            disarmed = not fast.flight.armed  # type: ignore[attr-defined]
            ticks = pair.tick(k, 1.0 + 0.002 * k)
            compiled += ticks
            compiled_disarmed += ticks if disarmed else 0
    finally:
        pair.close()
    assert pair.fast_log.records == pair.slow_log.records
    assert not fast.flight.armed and not slow.flight.armed  # landed and disarmed
    assert compiled > 0.5 * (LAND_AT - ARM_AT), compiled  # it flew in the compiled loop
    assert compiled_disarmed > 0.9 * ARM_AT, compiled_disarmed  # and ticked on the ground
    assert np.isfinite(fast.flight.x).all()


def test_a_raw_offboard_step_ticks_in_the_compiled_loop_until_its_setpoints_stop() -> None:
    """OFFBOARD on a raw position step (OFB_SHAPE 0: the paper's hover scenario, Source.PLAN)
    runs in the compiled loop to the bit against the Python path while setpoints come
    (wall time, as ground stations send them); once none has come for COM_OF_LOSS_T the
    step is handed back and Python's failsafe holds, as the Python path does."""
    pair = _Pair(Plant(QuadParams(), Disturbance("paper"), 1000.0, 500.0, Home(), seed=3),
                 False, {"OFB_SHAPE": 0.0})  # the paper's hover scenario: a raw step
    fast, slow = pair.fast, pair.slow
    compiled = 0
    target = np.array([1.0, 2.0, 2.0])  # the paper's hover target (ENU m)
    loss_s = fast.registry.get("COM_OF_LOSS_T")  # type: ignore[attr-defined]
    try:
        for k in range(1600):
            now = time.monotonic()
            if k == 50:
                for v in (fast, slow):
                    assert v.arm(force=True) is None  # type: ignore[attr-defined]
            if 50 <= k < 1200 and k % 10 == 0:  # setpoints, then none
                for v in (fast, slow):
                    v.flight.set_offboard_target(target, 0.0, now)  # type: ignore[attr-defined]
            if k == 60:
                for v in (fast, slow):
                    assert v.flight.offboard(now) is None  # type: ignore[attr-defined]
            if k == 1300:  # the setpoints' last is older than COM_OF_LOSS_T from here on
                for v in (fast, slow):
                    v.flight.offboard_last_s = now - loss_s - 1.0  # type: ignore[attr-defined]
            compiled += pair.tick(k, now)
    finally:
        pair.close()
    assert compiled > 0.9 * (1300 - 60), compiled  # it flew OFFBOARD in the compiled loop
    assert fast.flight.mode == slow.flight.mode != OFFBOARD  # type: ignore[attr-defined]
    assert abs(fast.flight.x[X_Z] - 2.0) < 0.3  # type: ignore[attr-defined]  # it climbed
