"""Closed-loop rollouts on sensors: the plant sampled by its sensor models (sim_plant.sensors),
the FC's estimator (fc.core.estimator) on the samples, the controller on the estimate.

The same kernels, in the same order, as the plant process and the FC in SITL (sim_plant.plant,
fc.vehicle.vehicle ``on_plant``), so a rollout with seed S is the SITL flight of a plant
started with ``--sensor-seed S``:

- the plant samples at sim t = 0, before the first command, and after each state step
  (true_acceleration of the new state under the command just held, then sensors_sample);
- the estimator runs on each sample; the controller runs on the estimate of the sample just
  taken (or on the true state: estimator "truth", the sensors still sampled) and its rotor
  commands are held over the next state step;
- each state step: wind_step into the candidate's own copy of the disturbance array (if
  there is wind), then the physics steps.

The timeline starts at sim t = 0 with ``n_align`` control ticks on the ground, rotors off
and the controller not run (the vehicle disarmed while the estimator aligns, as the FC sits
until its estimate has converged), then the scenario's t = 0: its reference, its controller
state, its metrics and its divergence checks start there. Sim time (the disturbance's, the
sensors') runs from the timeline's start, as the plant's clock does.

Metrics are the TRUE state's (groundstation.tuning.metrics ``true_errors``), plus the
estimation error. Every candidate of a batch draws from its own sensor and wind streams
(sim_plant.rng: candidate i = stream index ``first + i``).

``wire``: round each sample and each rotor command as the wire carries them
(:func:`wire_round`, :func:`wire_command`), for the SITL comparison. ``sim_clock``: the
reference table's times are sim times (the FC plans a mission in sim time), not the
scenario's. ``geo``
(:func:`wire_geo`): home, whose altitude the barometer reads against.

Trace rows as groundstation.tuning.rollout's (truth in the state columns, the true errors in
the error columns), one per scenario tick; ``est_trace`` rows: the estimate flown (12).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt
from numba import prange

from common import measurements as ms
from common.airframe import P_D, P_OMEGA_MAX
from common.frames import Home, LocalTangentPlane
from common.jit import inline_kernel, kernel, noalloc_kernel, parallel_kernel
from common.state_layout import N_STATE
from fc.core.control import N_REF, O_OMEGA, O_SAT, controller_update
from fc.core.estimator import estimator_update
from fc.core.guidance import reference_at
from groundstation.tuning.metrics import (
    MC_DURATION,
    estimation_update,
    metrics_finish,
    metrics_update,
    true_errors,
)
from groundstation.tuning.rollout import N_TRACE, loop_arrays, state_diverged
from sim_plant.dynamics import rk4_step
from sim_plant.params import D_WIND
from sim_plant.sensors import new_accel_scratch, sensors_sample, true_acceleration
from sim_plant.wind import wind_step

FloatArray = npt.NDArray[np.float64]

N_X12 = 12
N_SCRATCH = new_accel_scratch().shape[0]


GEO_LAT0, GEO_LON0, GEO_ALT0, GEO_DEG_PER_M_N, GEO_DEG_PER_M_E = 0, 1, 2, 3, 4
GEO_LAT0_E7, GEO_LON0_E7, GEO_ALT0_MM = 5, 6, 7  # home on the wire's integer grids
GEO_TABLE = 8  # then the east, north (GEO_HALF_H each side) and up (GEO_HALF_V) tables
GEO_HALF_H = 20_000  # 1e-7 deg steps: about 1.5 km east and 2.2 km north of home
GEO_HALF_V = 100_000  # mm: 100 m above and below home


@functools.lru_cache(maxsize=4)
def _geo_cached(home: Home) -> FloatArray:
    plane = LocalTangentPlane(home)
    h, v = GEO_HALF_H, GEO_HALF_V
    g = np.zeros(GEO_TABLE + 2 * (2 * h + 1) + 2 * v + 1)
    g[GEO_LAT0], g[GEO_LON0], g[GEO_ALT0] = home.lat_deg, home.lon_deg, home.alt_m
    g[GEO_DEG_PER_M_N], g[GEO_DEG_PER_M_E] = plane.deg_per_m_north, plane.deg_per_m_east
    lat0_e7, lon0_e7 = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
    alt0_mm = round(home.alt_m * 1000.0)
    g[GEO_LAT0_E7], g[GEO_LON0_E7], g[GEO_ALT0_MM] = lat0_e7, lon0_e7, alt0_mm
    # The FC's arithmetic (common.frames, common.hil_sensors), one IEEE operation at a time
    # as numpy does it elementwise.
    jh = np.arange(-h, h + 1, dtype=np.int64)
    jv = np.arange(-v, v + 1, dtype=np.int64)
    e = ((lon0_e7 + jh) * 1e-7 - home.lon_deg) / plane.deg_per_m_east
    n = ((lat0_e7 + jh) * 1e-7 - home.lat_deg) / plane.deg_per_m_north
    u = (alt0_mm + jv) * 1e-3 - home.alt_m
    a = GEO_TABLE
    g[a:a + e.size] = e
    g[a + e.size:a + 2 * e.size] = n
    g[a + 2 * e.size:] = u
    g.setflags(write=False)
    return g


def wire_geo(plane: LocalTangentPlane) -> FloatArray:
    """The home and first-order map of ``plane`` (common.frames), as :func:`wire_round` takes
    them: the map the plant puts a fix on the wire with and the FC takes it off with, and
    the FC's values of the wire's integers near home, tabulated: computed in a compiled
    kernel, which may fuse a multiply and an add (common.jit), they would differ from the
    FC's by a rounding error, and the estimator with them."""
    return _geo_cached(plane.home).copy()


@noalloc_kernel
def wire_round(meas, geo):  # type: ignore[no-untyped-def]
    """Round a sample as the wire carries it (common.hil_sensors): HIL_SENSOR's fields to
    float32; a fix delivered with it to HIL_GPS's integers (1e-7 deg, mm, cm/s, cm) through
    the first-order map ``geo`` (:func:`wire_geo`) and back, as the FC reads it."""
    for i in range(3):
        meas[ms.M_GYRO + i] = np.float64(np.float32(meas[ms.M_GYRO + i]))
        meas[ms.M_ACCEL + i] = np.float64(np.float32(meas[ms.M_ACCEL + i]))
        meas[ms.M_MAG + i] = np.float64(np.float32(meas[ms.M_MAG + i]))
    meas[ms.M_BARO_PRESS_HPA] = np.float64(np.float32(meas[ms.M_BARO_PRESS_HPA]))
    meas[ms.M_BARO_ALT_M] = np.float64(np.float32(meas[ms.M_BARO_ALT_M]))
    meas[ms.M_TEMP_C] = np.float64(np.float32(meas[ms.M_TEMP_C]))
    if (int(meas[ms.M_UPDATED]) & ms.UPD_GPS) == 0:
        return
    _gps_position_wire(meas, geo)
    ve, vn, vd = meas[ms.M_GPS_VEL], meas[ms.M_GPS_VEL + 1], -meas[ms.M_GPS_VEL + 2]
    meas[ms.M_GPS_VEL] = _i16(ve * 100.0) * 0.01
    meas[ms.M_GPS_VEL + 1] = _i16(vn * 100.0) * 0.01
    meas[ms.M_GPS_VEL + 2] = -_i16(vd * 100.0) * 0.01
    meas[ms.M_GPS_T_S] = round(meas[ms.M_GPS_T_S] * 1e6) * 1e-6
    meas[ms.M_GPS_EPH_M] = _u16(meas[ms.M_GPS_EPH_M] * 100.0) * 0.01
    meas[ms.M_GPS_EPV_M] = _u16(meas[ms.M_GPS_EPV_M] * 100.0) * 0.01


@inline_kernel
def _gps_position_wire(meas, geo):  # type: ignore[no-untyped-def]
    """A fix's position onto HIL_GPS's integers and back as the FC reads it: the tables of
    :func:`wire_geo` near home, the formula (within a rounding error) beyond them."""
    lat0, lon0, alt0 = geo[GEO_LAT0], geo[GEO_LON0], geo[GEO_ALT0]
    dpn, dpe = geo[GEO_DEG_PER_M_N], geo[GEO_DEG_PER_M_E]
    lat_e7 = round((lat0 + meas[ms.M_GPS_POS + 1] * dpn) * 1e7)
    lon_e7 = round((lon0 + meas[ms.M_GPS_POS] * dpe) * 1e7)
    alt_mm = round((alt0 + meas[ms.M_GPS_POS + 2]) * 1000.0)
    h, v = GEO_HALF_H, GEO_HALF_V
    je = lon_e7 - int(geo[GEO_LON0_E7])
    jn = lat_e7 - int(geo[GEO_LAT0_E7])
    ju = alt_mm - int(geo[GEO_ALT0_MM])
    a = GEO_TABLE
    meas[ms.M_GPS_POS] = geo[a + h + je] if -h <= je <= h else (lon_e7 * 1e-7 - lon0) / dpe
    a += 2 * h + 1
    meas[ms.M_GPS_POS + 1] = geo[a + h + jn] if -h <= jn <= h else (lat_e7 * 1e-7 - lat0) / dpn
    a += 2 * h + 1
    meas[ms.M_GPS_POS + 2] = geo[a + v + ju] if -v <= ju <= v else alt_mm * 1e-3 - alt0


@noalloc_kernel
def wire_command(omega_cmd, omega_max, out):  # type: ignore[no-untyped-def]
    """The rotor speeds (rad/s) a plant applies for ``omega_cmd``: HIL_ACTUATOR_CONTROLS
    carries omega / omega_max as float32, the plant clips it to [0, 1] (common.hil)."""
    for i in range(4):
        c = np.float64(np.float32(omega_cmd[i] / omega_max))
        out[i] = (0.0 if c < 0.0 else (1.0 if c > 1.0 else c)) * omega_max


@inline_kernel
def _i16(v):  # type: ignore[no-untyped-def]
    r = round(v) if math.isfinite(v) else 0
    return -32767 if r < -32767 else (32767 if r > 32767 else r)


@inline_kernel
def _u16(v):  # type: ignore[no-untyped-def]
    if not math.isfinite(v):
        return 65535
    r = round(v)
    return 0 if r < 0 else (65534 if r > 65534 else r)


@kernel
def rollout_sensed_one(gains, cfg, p, dist0, table, x0, mc, steps_per_ctrl, dt_phys_us,  # type: ignore[no-untyped-def]
                       n_align, use_ekf, wire, sim_clock, geo, prof, ss, srng, wp, ws, wrng,
                       windy, est0, ecfg, out, trace, est_trace):
    """Fly one candidate on its sensors (``prof``, state ``ss``/``srng`` from
    new_sensor_state), its wind (``wp``, ``ws``/``wrng`` from new_wind_state; used if
    ``windy``) and, if ``use_ekf``, its estimator (starting from ``est0``, a
    new_estimator_state, with ``ecfg``); metrics into ``out``, trace rows
    into ``trace``/``est_trace`` if they have rows. ``ss``, ``srng``, ``ws``, ``wrng`` are
    advanced. Returns the number of scenario ticks flown."""
    dt_phys = dt_phys_us * 1e-6  # as the plant counts: whole microseconds
    dt_ctrl = steps_per_ctrl * dt_phys
    tick_us = steps_per_ctrl * dt_phys_us
    n_ctrl = int(round(mc[MC_DURATION] / dt_ctrl))
    dist = dist0.copy()  # the wind goes into this candidate's own copy
    x, cstate, o, ref, work, acc = loop_arrays(x0)
    meas = np.zeros(ms.N_MEAS)
    accel = np.zeros(3)
    scratch = np.zeros(N_SCRATCH)
    est = est0.copy()
    xe = np.zeros(N_STATE)  # the estimate flown (12; the rotor speeds are not read)
    err = np.zeros(6)
    keep = trace.shape[0]
    keep_est = est_trace.shape[0]
    diverged = False
    t_div = math.nan
    k_done = 0
    omega = o[O_OMEGA:O_OMEGA + 4]
    applied = np.zeros(4)  # what the plant applies: the command, or as the wire carries it
    x12 = xe[0:N_X12]
    # The plant's first sample, at t = 0, before any command.
    true_acceleration(x, omega, 0.0, p, dist, scratch, accel)
    sensors_sample(x, accel, 0.0, geo[GEO_ALT0], prof, ss, srng, meas)
    if wire:
        wire_round(meas, geo)
    estimator_update(est, meas, ecfg, x12)
    for k in range(n_align + n_ctrl):
        flying = k >= n_align
        t_scn = (k - n_align) * dt_ctrl
        if flying:
            reference_at(table, (k * tick_us) * 1e-6 if sim_clock else t_scn, ref)
            if use_ekf:
                controller_update(gains, cfg, ref, xe, cstate, o)
            else:
                controller_update(gains, cfg, ref, x, cstate, o)
            true_errors(x, ref, o, err)
            metrics_update(acc, mc, t_scn, err, omega, o[O_SAT], p[P_D])
            if use_ekf:
                estimation_update(acc, x, xe)
            kk = k - n_align
            if kk < keep:
                trace[kk, 0] = t_scn
                trace[kk, 1:1 + N_STATE] = x
                trace[kk, 1 + N_STATE:1 + N_STATE + N_REF] = ref
                trace[kk, 1 + N_STATE + N_REF:] = o
                trace[kk, 1 + N_STATE + N_REF + 4:1 + N_STATE + N_REF + 10] = err
            if kk < keep_est:
                est_trace[kk, :] = x12
            k_done = kk + 1
        t0_s = (k * steps_per_ctrl) * dt_phys
        if wire:
            wire_command(omega, p[P_OMEGA_MAX], applied)
        else:
            for i in range(4):
                applied[i] = omega[i]
        if windy:
            wind_step(wp, ws, wrng, dist[D_WIND:D_WIND + 3])
        for j in range(steps_per_ctrl):
            rk4_step(x, applied, t0_s + j * dt_phys, dt_phys, p, dist, work)
        if flying and state_diverged(x, ref):
            diverged = True
            t_div = t_scn + dt_ctrl
            break
        t_s = ((k + 1) * tick_us) * 1e-6
        true_acceleration(x, applied, t_s, p, dist, scratch, accel)
        sensors_sample(x, accel, t_s, geo[GEO_ALT0], prof, ss, srng, meas)
        if wire:
            wire_round(meas, geo)
        estimator_update(est, meas, ecfg, x12)
    metrics_finish(acc, mc, diverged, t_div, out)
    return k_done


@parallel_kernel
def rollout_sensed_batch(gains_n, cfg, p_n, dist_n, table, x0, mc, steps_per_ctrl, dt_phys_us,  # type: ignore[no-untyped-def]
                         n_align, use_ekf, wire, sim_clock, geo, prof, ss_n, srng_n, wp, ws_n,
                         wrng_n, windy, est0, ecfg, out_n):
    """:func:`rollout_sensed_one` for each row i, with its own sensor and wind streams
    (row i of ``ss_n``/``srng_n``/``ws_n``/``wrng_n``); metrics into out_n. In parallel."""
    no_trace = np.zeros((0, N_TRACE))
    no_est = np.zeros((0, N_X12))
    for i in prange(gains_n.shape[0]):
        rollout_sensed_one(gains_n[i], cfg, p_n[i], dist_n[i], table, x0, mc, steps_per_ctrl,
                           dt_phys_us, n_align, use_ekf, wire, sim_clock, geo, prof, ss_n[i],
                           srng_n[i], wp, ws_n[i], wrng_n[i], windy, est0, ecfg, out_n[i],
                           no_trace, no_est)
