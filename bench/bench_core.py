"""Benchmarks of the numeric core (issue 2).

1. Batched rollout throughput (particle-steps/s: physics steps of one candidate) for
   N = 1, 200 and 2000 candidates of a 20 s hover at 1 kHz physics / 500 Hz control.
2. In the same run, the way a typical Python reproduction does it: scipy ``solve_ivp`` per
   candidate with the model and the SMC written in plain numpy/Python, and the ratio.
3. One plant step (RK4, 1 ms) and one controller update for a single vehicle, called from
   Python as the SITL processes call them, in microseconds.

    PYTHONPATH=. python bench/bench_core.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time
import timeit

import numpy as np
from scipy.integrate import solve_ivp

from common.airframe import QuadParams
from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
from fc.core.control import N_CSTATE, N_OUT, ControllerConfig, controller_update, gains_array
from groundstation.tuning.scenarios import hover
from groundstation.tuning.sim import evaluate_batch
from sim_plant.dynamics import new_work, rk4_step
from sim_plant.params import Disturbance, initial_state

PSO = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
P = QuadParams()


def candidates(n: int, rng: np.random.Generator) -> np.ndarray:
    """Stable gain sets near the paper's (so every rollout runs its full 20 s)."""
    return PSO * rng.uniform(0.8, 1.2, (n, 12))


def batched(n: int, repeats: int) -> tuple[float, float]:
    scn = hover()
    g = candidates(n, np.random.default_rng(n))
    evaluate_batch(scn, g[:2])  # compiled / loaded from cache
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        m = evaluate_batch(scn, g)
        best = min(best, time.perf_counter() - t)
    assert not m[:, 33].any(), "a benchmark candidate diverged"
    steps = n * int(scn.duration_s * 1000)
    return steps / best, best


def python_rhs(t: float, s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Plant (eqs 10-16) and SMC (eq 38) in plain numpy, evaluated continuously, as a
    straightforward reproduction would write them for solve_ivp."""
    phi, th, psi, x, y, z, dphi, dth, dpsi, dx, dy, dz = s
    lam, k = g[:6], g[6:]
    ix, iy, iz, m, l, b, d, gr = (P.ix_kgm2, P.iy_kgm2, P.iz_kgm2, P.mass_kg, P.arm_m, P.b_ns2,
                                  P.d_nms2, P.g_mps2)
    target = np.array([1.0, 2.0, 2.0])
    e = np.array([x, y, z]) - target
    de = np.array([dx, dy, dz])
    u = m * (np.array([0.0, 0.0, gr]) - k[3:] * np.sign(de + lam[3:] * e) - 2 * lam[3:] * de
             - lam[3:] ** 2 * e)
    u1 = float(np.linalg.norm(u))
    psi_d = math.radians(5.0)
    phi_d = math.asin(np.clip((u[0] * math.sin(psi_d) - u[1] * math.cos(psi_d)) / u1, -1, 1))
    th_d = math.atan2(u[0] * math.cos(psi_d) + u[1] * math.sin(psi_d), u[2])
    ea = np.array([phi - phi_d, th - th_d, psi - psi_d])
    dea = np.array([dphi, dth, dpsi])
    f = np.array([dpsi * dth * (iy - iz) / ix, dphi * dpsi * (iz - ix) / iy,
                  dth * dphi * (ix - iy) / iz])
    inv_b = np.array([ix / l, iy / l, iz])
    ua = inv_b * (-f - k[:3] * np.sign(dea + lam[:3] * ea) - 2 * lam[:3] * dea
                  - lam[:3] ** 2 * ea)
    base, roll, pitch, yaw = u1 / (4 * b), ua[0] / (2 * b), ua[1] / (2 * b), ua[2] / (4 * d)
    w2 = np.clip([base - pitch + yaw, base - roll - yaw, base + pitch + yaw, base + roll - yaw],
                 0.0, P.omega_max_radps ** 2)
    w = np.sqrt(w2)
    u1a = b * w2.sum()
    u2a, u3a, u4a = b * (w2[3] - w2[1]), b * (w2[2] - w2[0]), d * (w2[0] - w2[1] + w2[2] - w2[3])
    om_r = w[0] - w[1] + w[2] - w[3]
    p = dphi - dpsi * math.sin(th)
    q = dth * math.cos(phi) + dpsi * math.sin(phi) * math.cos(th)
    r = -dth * math.sin(phi) + dpsi * math.cos(phi) * math.cos(th)
    out = np.empty(12)
    out[0:6] = dphi, dth, dpsi, dx, dy, dz
    out[6] = (q * r * (iy - iz) - q * P.jr_kgm2 * om_r - P.kfax * p * abs(p) + l * u2a) / ix
    out[7] = (r * p * (iz - ix) + p * P.jr_kgm2 * om_r - P.kfay * q * abs(q) + l * u3a) / iy
    out[8] = (p * q * (ix - iy) - P.kfaz * r * abs(r) + u4a) / iz
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
    out[9] = ((math.cos(psi) * sth * cphi + math.sin(psi) * sphi) * u1a - P.kftx_nspm * dx) / m
    out[10] = ((math.sin(psi) * sth * cphi - math.cos(psi) * sphi) * u1a - P.kfty_nspm * dy) / m
    out[11] = -gr + (cth * cphi * u1a - P.kftz_nspm * dz) / m
    return out


def scipy_per_candidate(n: int) -> tuple[float, float]:
    g = candidates(n, np.random.default_rng(99))
    t = time.perf_counter()
    nfev = 0
    for gi in g:
        # Default tolerances; max_step 1 ms so the solver sees the switching at all.
        sol = solve_ivp(python_rhs, (0.0, 20.0), np.zeros(12), args=(gi,), method="RK45",
                        max_step=1e-3)
        nfev += sol.nfev
    wall = time.perf_counter() - t
    return n * 20000 / wall, wall


def single_vehicle() -> tuple[float, float]:
    x = initial_state((0.0, 0.0, 5.0))
    w = np.full(4, P.hover_omega_radps)
    p, dist, work = P.as_array(), Disturbance().as_array(), new_work()
    rk4_step(x, w, 0.0, 1e-3, p, dist, work)
    n = 100_000
    t_plant = timeit.timeit(lambda: rk4_step(x, w, 0.0, 1e-3, p, dist, work), number=n) / n
    g, cfg = gains_array(PAPER_PSO_LAMBDA, PAPER_PSO_K), ControllerConfig().as_array()
    ref, cs, out = np.zeros(12), np.zeros(N_CSTATE), np.zeros(N_OUT)
    ref[2] = 5.0
    controller_update(g, cfg, ref, x, cs, out)
    t_ctrl = timeit.timeit(lambda: controller_update(g, cfg, ref, x, cs, out), number=n) / n
    return t_plant * 1e6, t_ctrl * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    import numba

    print(f"numba threads: {numba.get_num_threads()}")
    for n in (1, 200) if a.quick else (1, 200, 2000):
        rate, wall = batched(n, 1 if n >= 2000 else 3)
        print(f"batched rollout N={n:5d}: {rate / 1e6:6.2f} M particle-steps/s "
              f"({wall:.3f} s for {n} x 20 s hover)")
    n_ref = 1
    rate_py, wall_py = scipy_per_candidate(n_ref)
    rate_nb, _ = batched(200, 3)
    print(f"scipy solve_ivp (RK45, max_step 1 ms) per candidate: {rate_py / 1e3:.1f} k "
          f"particle-steps/s ({wall_py / n_ref:.2f} s per candidate); batched numba at N=200 is "
          f"{rate_nb / rate_py:.0f} x faster")
    tp, tc = single_vehicle()
    print(f"single vehicle from Python: plant RK4 step {tp:.2f} us, controller update {tc:.2f} us")


if __name__ == "__main__":
    main()
