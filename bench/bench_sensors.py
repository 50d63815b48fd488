"""Benchmarks of the plant's sensor and wind kernels (issue 13).

1. ``sensors_sample`` per call, from inside a compiled loop as the batched rollouts call it
   (a hovering vehicle drifting east, all sensors on their schedules), per profile, in
   microseconds; and called from Python, as the plant process calls it once per state step.
2. ``true_acceleration`` and ``wind_step`` per call from a compiled loop.

Best of ``--repeats`` runs of ``--samples`` calls (after one warm-up that compiles).

    PYTHONPATH=. python bench/bench_sensors.py [--samples N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from common.airframe import QuadParams
from common.measurements import new_measurement
from sim_plant.params import Disturbance, initial_state
from sim_plant.sensors import (
    PROFILES,
    new_accel_scratch,
    new_sensor_state,
    sensors_sample,
    true_acceleration,
)
from sim_plant.wind import WindProfile, new_wind_state, wind_step

DT = 0.002


@njit(cache=True)
def _sensor_loop(x, prof, ss, rng, meas, n):  # type: ignore[no-untyped-def]
    a = np.zeros(3)
    acc = 0.0
    for k in range(n):
        x[3] = 0.5 * k * DT
        sensors_sample(x, a, k * DT, 488.0, prof, ss, rng, meas)
        acc += meas[1]
    return acc


@njit(cache=True)
def _accel_loop(x, omega, p, dist, scratch, out, n):  # type: ignore[no-untyped-def]
    acc = 0.0
    for k in range(n):
        true_acceleration(x, omega, k * DT, p, dist, scratch, out)
        acc += out[2]
    return acc


@njit(cache=True)
def _wind_loop(wp, ws, rng, out, n):  # type: ignore[no-untyped-def]
    acc = 0.0
    for _ in range(n):
        wind_step(wp, ws, rng, out)
        acc += out[0]
    return acc


def best_us(fn, n: int, repeats: int) -> float:  # type: ignore[no-untyped-def]
    fn(10)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    x = initial_state((0.0, 0.0, 10.0), 0.3)
    x[0:2] = (0.02, -0.03)
    x[6:12] = (0.01, 0.02, 0.03, 0.5, 0.0, 0.0)
    print(f"sensors_sample, {a.samples} calls, best of {a.repeats}:")
    for name, prof in PROFILES.items():
        arr = prof.as_array(1.0 / DT)
        ss, rng = new_sensor_state(arr, 0)
        m = new_measurement()
        us = best_us(lambda n: _sensor_loop(x.copy(), arr, ss, rng, m, n), a.samples,  # noqa: B023
                     a.repeats)
        zero = np.zeros(3)
        t0 = time.perf_counter()
        for k in range(20_000):
            sensors_sample(x, zero, k * DT, 488.0, arr, ss, rng, m)
        py_us = (time.perf_counter() - t0) / 20_000 * 1e6
        print(f"  {name:11s} {us:6.3f} us/call in a compiled loop, {py_us:6.3f} us from Python")
    p = QuadParams()
    pa, dist, scratch, out = p.as_array(), Disturbance("paper").as_array(), new_accel_scratch(), \
        np.zeros(3)
    omega = np.full(4, p.hover_omega_radps)
    us = best_us(lambda n: _accel_loop(x, omega, pa, dist, scratch, out, n), a.samples,
                 a.repeats)
    print(f"true_acceleration {us:6.3f} us/call")
    wp = WindProfile((3.0, 4.0, 0.0), "moderate").as_array(DT)
    ws, wrng = new_wind_state(wp, 0)
    us = best_us(lambda n: _wind_loop(wp, ws, wrng, out, n), a.samples, a.repeats)
    print(f"wind_step (moderate) {us:6.3f} us/call")


if __name__ == "__main__":
    main()
