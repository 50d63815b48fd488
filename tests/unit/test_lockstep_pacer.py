"""The plant's lockstep pace (sim_plant.plant.LockstepPacer): at --speed, after an unpaced
start on the ground that ends at its sim time or as soon as the rotors turn, and again after
a reset (the FC rebooted). The clock is a fake one, so what is asserted is what the pacer
asks to sleep, not how long anything took."""

from __future__ import annotations

import numpy as np
import pytest

from sim_plant import plant as plant_mod
from sim_plant.plant import LockstepPacer, parse_args


class Clock:
    """time.monotonic and time.sleep for the pacer: sleeping moves the clock."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


class Steps:
    """What the pacer reads of a plant: its step count and length, sim time, rotors."""

    def __init__(self) -> None:
        self.k = 0
        self.dt = 0.001
        self.dt_us = 1000
        self.omega = np.zeros(4)

    @property
    def t_us(self) -> int:
        return self.k * self.dt_us

    def to(self, t_s: float) -> None:
        self.k = round(t_s / self.dt)


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    c = Clock()
    monkeypatch.setattr(plant_mod.time, "monotonic", c.monotonic)
    monkeypatch.setattr(plant_mod.time, "sleep", c.sleep)
    return c


def test_on_the_ground_it_runs_unpaced_until_its_sim_time_then_paces(clock: Clock) -> None:
    pacer, steps = LockstepPacer(1.0, 5_000_000), Steps()
    for t in (0.5, 2.0, 4.999):
        steps.to(t)
        pacer.wait(steps)
    assert clock.slept == []  # 5 s of sim in no wall time at all
    steps.to(5.0)
    pacer.wait(steps)  # the ground start ends here: paced from sim 5 s, now
    steps.to(5.25)
    pacer.wait(steps)
    assert clock.slept == [pytest.approx(0.25)]


def test_turning_rotors_end_the_ground_start_at_once(clock: Clock) -> None:
    pacer, steps = LockstepPacer(2.0, 5_000_000), Steps()
    steps.to(1.0)
    steps.omega[:] = 10.0  # armed: the flight is paced from here on
    pacer.wait(steps)
    steps.omega[:] = 0.0
    steps.to(1.5)
    pacer.wait(steps)
    assert clock.slept == [pytest.approx(0.25)]  # 0.5 s of sim at 2 x


def test_a_reset_starts_on_the_ground_again_and_a_pause_does_not(clock: Clock) -> None:
    pacer, steps = LockstepPacer(1.0, 3_000_000), Steps()
    steps.to(3.0)
    pacer.wait(steps)
    pacer.restart(3.0)  # a pause released: paced from here, still off the ground
    steps.to(3.1)
    pacer.wait(steps)
    assert clock.slept == [pytest.approx(0.1)]
    pacer.restart(0.0, reset=True)
    steps.to(2.0)
    pacer.wait(steps)
    assert len(clock.slept) == 1


def test_without_a_ground_start_or_a_speed_it_is_the_pace_it_was(clock: Clock) -> None:
    paced, unpaced, steps = LockstepPacer(1.0), LockstepPacer(None, 5_000_000), Steps()
    steps.to(0.2)
    paced.wait(steps)
    unpaced.wait(steps)
    assert clock.slept == [pytest.approx(0.2)]


def test_the_option_is_a_sim_time_and_a_bad_one_is_refused() -> None:
    assert parse_args([]).ground_unpaced_s == 0.0
    assert parse_args(["--ground-unpaced-s", "4"]).ground_unpaced_s == 4.0
    for bad in ("-1", "nan", "inf"):
        with pytest.raises(SystemExit):
            parse_args(["--ground-unpaced-s", bad])
