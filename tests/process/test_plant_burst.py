"""The plant's compiled lockstep loop (sim_plant.burst) against its Python loop: a real plant
process, both ways, answered by a scripted FC that also pauses it, resets it, crashes it,
re-arms it and sends it strays; every state the FC gets is the same, and the compiled run
ran its plain ticks in the compiled loop."""

from __future__ import annotations

import math
import re
import time
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from groundstation.sitl import runner as procs

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("kernels_warm")]

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
PAUSE_AT_US, REARM_AT_US, RESET_AT_US, MAX_SIM_S = 200_000, 1_200_000, 1_500_000, 1.6
DEADLINE_S = 60.0


def controls_at(t_us: int, after_reset: bool) -> tuple[list[float], int]:
    """The scripted FC's answer: climb hard, then disarm (the fall ends in an impact), then
    fly again; after the reset, climb gently to the plant's end of flight."""
    if after_reset:
        return [0.6 + 0.01 * math.sin(t_us * 1e-5)] * 4, ARMED
    if t_us < 200_000:
        return [0.95, 0.9, 0.95, 0.9], ARMED
    if t_us < REARM_AT_US:
        return [0.0] * 4, 0
    return [0.7 + 0.02 * math.sin(t_us * 1e-5)] * 4, ARMED


class ScriptedFc:
    """A lockstep FC in a few lines: it answers every state step of the plant and does the
    scripted things at their sim times, recording every message it gets."""

    def __init__(self, plant_port: int) -> None:
        self.link = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=1)
        self.stray = ml.UdpLink(bind=("127.0.0.1", 0), sysid=7, compid=1)
        self.plant = ("127.0.0.1", plant_port)
        self.got: list[tuple[str, bytes, int]] = []  # type, payload, sequence number
        self.after_reset = False
        self.done: set[str] = set()

    def fly(self) -> None:
        self.link.send_to(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT), self.plant)
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            msgs = self.link.recv(1.0)
            if not msgs:
                return  # the plant ended its flight (MAX_SIM_S after the reset)
            for msg, _ in msgs:
                self.got.append((msg.get_type(), bytes(msg.get_payload()), msg.get_seq()))
                if msg.get_type() == "HIL_STATE_QUATERNION":  # a step's last message
                    self.answer(int(msg.time_usec))
        raise AssertionError(f"the scripted flight did not end within {DEADLINE_S} s")

    def answer(self, t_us: int) -> None:
        if t_us >= PAUSE_AT_US and self.once("pause"):
            self.command(ml.MAV_CMD_DO_PAUSE_CONTINUE, 0.0)
            time.sleep(0.12)  # two resends of the paused state
            self.command(ml.MAV_CMD_DO_PAUSE_CONTINUE, 1.0)
        if t_us >= RESET_AT_US and not self.after_reset:
            self.after_reset = True
            self.command(ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0)
            return  # the plant answers with its start state
        controls, mode = controls_at(t_us, self.after_reset)
        answer = ml.hil_actuator_controls(t_us, controls, mode)
        if t_us >= 100_000 and self.once("stray"):  # from elsewhere, not an answer: ignored
            self.stray.send_to(ml.hil_actuator_controls(t_us + 2000, [1.0] * 4, ARMED),
                               self.plant)
            self.stray.send_to(ml.heartbeat(0, 0, ml.MAV_STATE_BOOT), self.plant)
        self.link.send_to(answer, self.plant)
        if t_us >= 150_000 and self.once("twice"):  # a second answer comes too late: stale
            self.link.send_to(answer, self.plant)

    def command(self, command: int, param1: float) -> None:
        self.link.send_to(ml.command_long(1, 0, command, (param1,)), self.plant)

    def once(self, what: str) -> bool:
        if what in self.done:
            return False
        self.done.add(what)
        return True

    def close(self) -> None:
        self.link.close()
        self.stray.close()


def fly_scripted(tmp: Path, loop: str) -> tuple[list[tuple[str, bytes, int]], str]:
    plant = procs.start("plant", ["sim_plant", "--port", "0", "--unpaced", "--lockstep-loop",
                                  loop, "--spin-us", "200", "--wind", "1,0.5,0",
                                  "--turbulence", "light", "--max-sim-s", str(MAX_SIM_S)],
                        tmp / loop)
    fc = ScriptedFc(int(plant.ready["port"]))
    try:
        fc.fly()
        assert plant.finish(10.0) == 0, plant.tail()  # it ended its flight itself
    finally:
        fc.close()
        plant.stop()
    return fc.got, plant.stderr_now()


def steps(got: list[tuple[str, bytes, int]]) -> list[tuple[tuple[str, bytes], ...]]:
    """The messages grouped into state steps, each resend of a step (the same state while
    paused, whose count depends on the wall clock) kept once."""
    out: list[tuple[tuple[str, bytes], ...]] = []
    step: list[tuple[str, bytes]] = []
    for name, payload, _seq in got:
        step.append((name, payload))
        if name == "HIL_STATE_QUATERNION":
            if not out or out[-1] != tuple(step):
                out.append(tuple(step))
            step = []
    return out


def ticks_said(stderr: str) -> tuple[int, int]:
    m = re.search(r"plant: lockstep ticks: (\d+) in the compiled loop \(\d+ calls\), "
                  r"(\d+) in Python", stderr)
    assert m is not None, stderr
    return int(m.group(1)), int(m.group(2))


def test_the_compiled_loop_sends_every_state_the_python_loop_sends(tmp_path: Path) -> None:
    by_loop: dict[str, Any] = {loop: fly_scripted(tmp_path, loop)
                               for loop in ("python", "compiled")}
    (py_got, py_err), (c_got, c_err) = by_loop["python"], by_loop["compiled"]
    py_steps, c_steps = steps(py_got), steps(c_got)
    assert len(py_steps) > 1500  # 1.5 s flown, the reset, then 1.6 s again
    assert c_steps == py_steps
    # The things scripted happened: a crash report, the paused state resent, the reset.
    names = {name for name, _, _ in c_got}
    assert {"STATUSTEXT", "COMMAND_ACK", "HIL_GPS"} <= names, names  # crash report, fixes
    assert "plant: CRASH" in c_err and "armed again" in c_err
    assert "reset to the start state" in c_err
    # The plant's packets are numbered one after another, the compiled loop's too (a crash
    # report is framed after the step it goes before: a few places out, not a drift).
    seq0 = c_got[0][2]
    drift = [((seq - seq0 - i + 128) % 256) - 128 for i, (_, _, seq) in enumerate(c_got)]
    assert max(map(abs, drift)) <= 8, [(i, d) for i, d in enumerate(drift) if abs(d) > 8][:5]
    compiled, in_python = ticks_said(c_err)
    assert compiled > 0.8 * len(c_steps) and in_python < 0.2 * len(c_steps)
    assert ticks_said(py_err)[0] == 0
