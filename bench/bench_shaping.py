"""Benchmark of setpoint shaping (issue 16): the cost per control tick of
``fc.core.shaping.Shaper.step`` (position target, velocity target, position with feed-forward),
beside one controller update and the FC's whole ``Flight.tick`` in offboard, shaped and raw
(OFB_SHAPE 0), in microseconds, as the FC process calls them.

    PYTHONPATH=. python bench/bench_shaping.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import timeit

import numpy as np

from common.frames import Home
from common.mavlink.modes import OFFBOARD
from fc.core.control import N_CSTATE, N_OUT, ControllerConfig, controller_update
from fc.core.shaping import Shaper
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from sim_plant.params import initial_state


def per_call_us(fn, number: int, repeat: int) -> float:  # type: ignore[no-untyped-def]
    """Best of ``repeat`` runs of ``number`` calls, microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def shaper_cases(number: int, repeat: int) -> dict[str, float]:
    out: dict[str, float] = {}
    target = np.array([50.0, 10.0, 5.0])
    vel = np.array([5.0, 0.0, 0.0])
    for name, args in (("position + yaw", (target, None, 1.0, 0.0)),
                       ("velocity + yaw rate", (None, vel, math.nan, 0.3)),
                       ("position + velocity feed-forward", (target, vel, 1.0, 0.0))):
        s = Shaper()
        ref = np.zeros(12)
        s.reset(ref)

        def step(s: Shaper = s, ref: np.ndarray = ref, args: tuple = args) -> None:  # type: ignore[type-arg]
            s.step(0.002, args[0], args[1], args[2], args[3], ref)
        out[name] = per_call_us(step, number, repeat)
    return out


def flight_tick(shaped: bool, number: int, repeat: int) -> float:
    reg = ParamRegistry()
    assert reg.set("OFB_SHAPE", 1.0 if shaped else 0.0)[0]
    f = Flight(reg, Home())
    x = initial_state((0.0, 0.0, 5.0))
    f.set_state(x[:12], 0.0)
    f.set_state(x[:12], 0.002)
    assert f.arm(True) is None
    f.set_offboard_target(np.array([30.0, 0.0, 5.0]), 0.0, 0.0)
    assert f.offboard(0.0) is None and f.mode == OFFBOARD
    f.tick()
    return per_call_us(f.tick, number, repeat)


def controller_us(number: int, repeat: int) -> float:
    g = np.array([67.5, 42.7, 42.1, 2.86, 2.44, 3.10, 0.54, 1e-5, 5.33, 1e-5, 1e-5, 0.33] + [0] * 6)
    cfg = ControllerConfig().as_array()
    ref = np.zeros(12)
    ref[0:3] = (1.0, 2.0, 2.0)
    x = initial_state()
    cs = np.zeros(N_CSTATE)
    out = np.zeros(N_OUT)
    controller_update(g, cfg, ref, x, cs, out)
    return per_call_us(lambda: controller_update(g, cfg, ref, x, cs, out), number, repeat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer calls (a smoke run)")
    a = ap.parse_args()
    number, repeat = (2000, 3) if a.quick else (20000, 7)
    print(f"per call, best of {repeat} x {number} calls, microseconds")
    rows = [(f"Shaper.step, {name}", us) for name, us in shaper_cases(number, repeat).items()]
    rows += [("controller_update (for scale)", controller_us(number, repeat)),
             ("Flight.tick offboard, shaped", flight_tick(True, number, repeat)),
             ("Flight.tick offboard, raw (OFB_SHAPE 0)", flight_tick(False, number, repeat))]
    for name, us in rows:
        print(f"  {name:48s} {us:7.2f}")

if __name__ == "__main__":
    main()
