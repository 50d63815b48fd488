"""Setpoint shaping (fc.core.shaping): the limits are never exceeded, every target is reached
without overshoot, yaw errors are wrapped, and the vehicle, flown by the FC's Flight in
process with the plant model, stays upright through the steps the issue lists."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from common.airframe import QuadParams
from common.frames import Home
from common.mavlink.modes import HOLD, OFFBOARD
from fc.core.control import R_ACC, R_POS, R_VEL, R_YAW, R_YAW_RATE
from fc.core.shaping import (
    EMERGENCY_ACC_MPS2,
    Shaper,
    ShapingLimits,
    emergency_limits,
    wrap_pi,
)
from fc.vehicle.flight import Flight
from fc.vehicle.params import ParamRegistry
from missions import Loop
from sim_plant.dynamics import new_work, rk4_step
from sim_plant.params import Disturbance, initial_state

DT = 0.002
LIM = ShapingLimits()


def fly(target: tuple[float, float, float] | None, seconds: float,
        vel: tuple[float, float, float] | None = None, yaw: float = math.nan,
        yaw_rate: float = 0.0, lim: ShapingLimits = LIM, start: np.ndarray | None = None
        ) -> np.ndarray:
    """The shaped reference, one row per tick (N_REF columns)."""
    s = Shaper(lim)
    ref = np.zeros(12) if start is None else start.copy()
    s.reset(ref)
    rows = []
    pos = None if target is None else np.array(target, float)
    v = None if vel is None else np.array(vel, float)
    for _ in range(int(seconds / DT)):
        s.step(DT, pos, v, yaw, yaw_rate, ref)
        rows.append(ref.copy())
    return np.array(rows)


def assert_within(rows: np.ndarray, lim: ShapingLimits) -> None:
    eps = 1e-9
    vh = np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1])
    assert vh.max() <= lim.xy_vel_max_mps + eps
    assert rows[:, R_VEL + 2].max() <= lim.z_vel_up_mps + eps
    assert rows[:, R_VEL + 2].min() >= -lim.z_vel_dn_mps - eps
    ah = np.hypot(rows[:, R_ACC], rows[:, R_ACC + 1])
    assert ah.max() <= lim.acc_hor_mps2 + eps
    assert rows[:, R_ACC + 2].max() <= lim.acc_up_mps2 + eps
    assert rows[:, R_ACC + 2].min() >= -lim.acc_dn_mps2 - eps
    jerk = np.linalg.norm(np.diff(rows[:, R_ACC:R_ACC + 3], axis=0), axis=1) / DT
    assert jerk.max() <= lim.jerk_mps3 * (1 + 1e-9)
    assert np.abs(rows[:, R_YAW_RATE]).max() <= lim.yaw_rate_max_radps + eps
    assert np.all(np.abs(rows[:, R_YAW]) <= math.pi + eps)


def _within_speeds(ref: np.ndarray, lim: ShapingLimits) -> bool:
    eps = 1e-9
    return bool(math.hypot(ref[R_VEL], ref[R_VEL + 1]) <= lim.xy_vel_max_mps + eps and
                -lim.z_vel_dn_mps - eps <= ref[R_VEL + 2] <= lim.z_vel_up_mps + eps)


def assert_braking(rows: np.ndarray, lim: ShapingLimits) -> None:
    """From a start beyond the speed limits (``rows[0]``): no part of the speed beyond its
    limit grows, and the acceleration and jerk stay within the limits, or PX4's emergency
    ones if the start is beyond 1.3 times the speed limits."""
    eps = 1e-9
    brake = emergency_limits(rows[0, R_VEL:R_VEL + 3], lim) or lim
    vh = np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1])
    vz = rows[:, R_VEL + 2]
    assert np.all(vh[1:] <= np.maximum(lim.xy_vel_max_mps, vh[:-1]) + eps)
    assert np.all(vz[1:] <= np.maximum(lim.z_vel_up_mps, vz[:-1]) + eps)
    assert np.all(vz[1:] >= np.minimum(-lim.z_vel_dn_mps, vz[:-1]) - eps)
    a = rows[1:, R_ACC:R_ACC + 3]
    assert np.hypot(a[:, 0], a[:, 1]).max() <= max(brake.acc_hor_mps2, lim.acc_hor_mps2) + eps
    assert a[:, 2].max() <= brake.acc_up_mps2 + eps and a[:, 2].min() >= -brake.acc_dn_mps2 - eps
    if len(a) > 1:
        jerk = np.linalg.norm(np.diff(a, axis=0), axis=1) / DT
        assert jerk.max() <= brake.jerk_mps3 * (1 + 1e-9)


@pytest.mark.parametrize("target", [(5.0, 0.0, 0.0), (0.0, 10.0, 0.0), (50.0, 0.0, 10.0),
                                    (0.0, 0.0, -10.0), (-3.0, 4.0, 2.0), (0.01, 0.0, 0.0)])
def test_position_steps_arrive_within_the_limits_without_overshoot(target) -> None:  # type: ignore[no-untyped-def]
    rows = fly(target, 40.0)
    assert_within(rows, LIM)
    np.testing.assert_allclose(rows[-1, R_POS:R_POS + 3], target, atol=1e-3)
    np.testing.assert_allclose(rows[-1, R_VEL:R_VEL + 3], 0.0, atol=1e-3)
    # Along the step, the reference never passes the target.
    t = np.array(target)
    along = rows[:, R_POS:R_POS + 3] @ (t / np.linalg.norm(t))
    assert along.max() <= np.linalg.norm(t) + 1e-3


def test_a_raw_step_would_break_every_limit_the_shaper_keeps() -> None:
    # The reference a step gives is the target at once; the shaper needs time set by the limits.
    rows = fly((50.0, 0.0, 0.0), 60.0)
    t_arrive = np.argmax(np.abs(rows[:, R_POS] - 50.0) < 0.05) * DT
    assert t_arrive > 50.0 / LIM.xy_vel_max_mps  # no faster than the speed limit allows
    assert t_arrive < 20.0  # nor absurdly slower
    assert np.hypot(rows[:, R_VEL], rows[:, R_VEL + 1]).max() > 0.6 * LIM.xy_vel_max_mps


def test_velocity_steps_ramp_with_bounded_acceleration_and_jerk() -> None:
    rows = fly(None, 10.0, vel=(5.0, 0.0, 0.0))
    assert_within(rows, LIM)
    assert rows[-1, R_VEL] == pytest.approx(5.0, abs=1e-3)
    # A reversal: from +5 to -5 m/s.
    back = fly(None, 10.0, vel=(-5.0, 0.0, 0.0), start=rows[-1])
    assert_within(np.vstack([rows, back]), LIM)
    assert back[-1, R_VEL] == pytest.approx(-5.0, abs=1e-3)
    # A velocity past the limit is flown at the limit.
    fast = fly(None, 15.0, vel=(30.0, 30.0, -9.0))
    assert_within(fast, LIM)
    assert np.hypot(fast[-1, R_VEL], fast[-1, R_VEL + 1]) == pytest.approx(LIM.xy_vel_max_mps)
    assert fast[-1, R_VEL + 2] == pytest.approx(-LIM.z_vel_dn_mps)


@pytest.mark.parametrize("yaw_deg", [90.0, 180.0, 270.0, -90.0, 359.0])
def test_yaw_steps_take_the_short_way_at_the_yaw_rate_limit(yaw_deg: float) -> None:
    target = math.radians(yaw_deg)
    rows = fly((0.0, 0.0, 0.0), 10.0, yaw=target)
    assert_within(rows, LIM)
    err = wrap_pi(target)
    assert rows[-1, R_YAW] == pytest.approx(err, abs=1e-3) or \
        abs(wrap_pi(rows[-1, R_YAW] - target)) < 1e-3
    turned = np.abs(np.diff(np.unwrap(rows[:, R_YAW]))).sum()
    assert turned == pytest.approx(abs(err), abs=1e-2)  # 270 deg is 90 deg the other way
    assert np.abs(rows[:, R_YAW_RATE]).max() == pytest.approx(LIM.yaw_rate_max_radps) or \
        abs(err) < 0.5


def test_wrap_pi_is_half_open_minus_pi_excluded() -> None:
    assert wrap_pi(math.pi) == math.pi
    assert wrap_pi(-math.pi) == math.pi
    assert wrap_pi(3 * math.pi) == math.pi
    assert wrap_pi(2 * math.pi) == 0.0
    assert wrap_pi(-0.5) == -0.5
    assert wrap_pi(math.radians(270.0)) == pytest.approx(math.radians(-90.0))


def test_yaw_rate_feed_forward_turns_at_the_rate_within_the_limit() -> None:
    rows = fly(None, 4.0, vel=(0.0, 0.0, 0.0), yaw_rate=0.3)
    assert rows[-1, R_YAW_RATE] == pytest.approx(0.3)
    assert rows[-1, R_YAW] == pytest.approx(0.3 * 4.0, abs=0.01)
    rows = fly(None, 1.0, vel=(0.0, 0.0, 0.0), yaw_rate=9.0)
    assert rows[-1, R_YAW_RATE] == pytest.approx(LIM.yaw_rate_max_radps)


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="jerk_mps3 = 0"):
        ShapingLimits(jerk_mps3=0.0)
    with pytest.raises(ValueError, match="xy_vel_max_mps = nan"):
        ShapingLimits(xy_vel_max_mps=math.nan)


def test_reset_continues_the_reference_and_keeps_its_velocity() -> None:
    ref = np.zeros(12)
    ref[R_POS:R_POS + 3] = (1.0, 2.0, 3.0)
    ref[R_VEL:R_VEL + 3] = (40.0, 0.0, -20.0)
    ref[R_YAW] = 4.0
    s = Shaper()
    s.reset(ref)
    assert s.pos == [1.0, 2.0, 3.0]
    assert s.vel == [40.0, 0.0, -20.0]  # no cut: that was a velocity step
    assert s.braking == emergency_limits(s.vel, LIM) and s.braking is not None
    assert s.yaw == pytest.approx(4.0 - 2 * math.pi)


@pytest.mark.parametrize("vel", [(15.0, 0.0, 0.0), (14.0, 5.0, 0.0), (13.0, 0.0, 0.0),
                                 (0.0, 0.0, 10.0), (0.0, 0.0, -8.0), (0.0, 0.0, 3.5),
                                 (12.0, 0.0, -2.0)])
def test_a_reset_beyond_the_limits_brakes_without_a_step(vel: tuple[float, float, float]
                                                         ) -> None:
    # Beyond 1.3 x the limits PX4's emergency braking: to a stop at 1 g, jerk 1 g/s, the
    # target ignored until stopped; between 1 and 1.3 x down to the limits at MPC_ACC_HOR /
    # MPC_ACC_*. Then to the target as ever.
    start = np.zeros(12)
    start[R_POS:R_POS + 3] = (0.0, 0.0, 50.0)
    start[R_VEL:R_VEL + 3] = vel
    emergency = emergency_limits(np.array(vel), LIM) is not None
    rows = fly((0.0, 0.0, 50.0), 40.0, start=start)
    v, a = rows[:, R_VEL:R_VEL + 3], rows[:, R_ACC:R_ACC + 3]
    acc = EMERGENCY_ACC_MPS2 if emergency else max(LIM.acc_hor_mps2, LIM.acc_up_mps2)
    jerk = EMERGENCY_ACC_MPS2 if emergency else LIM.jerk_mps3
    dv = np.linalg.norm(np.diff(np.vstack([start[R_VEL:R_VEL + 3], v]), axis=0), axis=1)
    assert dv.max() <= math.sqrt(2.0) * acc * DT * (1.0 + 1e-9)  # no velocity step
    assert np.hypot(a[:, 0], a[:, 1]).max() <= acc * (1.0 + 1e-9)
    assert np.abs(a[:, 2]).max() <= acc * (1.0 + 1e-9)
    assert (np.linalg.norm(np.diff(a, axis=0), axis=1) / DT).max() <= jerk * (1.0 + 1e-9)
    speed = np.linalg.norm(v, axis=1)
    stop = int(np.argmax(speed < 0.05))  # the first stop: it turns back to the target then
    assert stop > 0 and np.all(np.diff(speed[:stop]) <= 1e-9)  # it brakes, never speeds up
    np.testing.assert_allclose(rows[-1, R_POS:R_POS + 3], (0.0, 0.0, 50.0), atol=0.02)


_coord = st.floats(-200.0, 200.0, allow_nan=False)
_speed = st.floats(-5.0, 5.0)
_lim = st.builds(ShapingLimits, xy_vel_max_mps=st.floats(0.5, 20.0),
                 z_vel_up_mps=st.floats(0.3, 8.0), z_vel_dn_mps=st.floats(0.3, 4.0),
                 acc_hor_mps2=st.floats(0.5, 15.0), acc_up_mps2=st.floats(0.5, 15.0),
                 acc_dn_mps2=st.floats(0.5, 15.0), jerk_mps3=st.floats(1.0, 80.0),
                 yaw_rate_max_radps=st.floats(0.1, 6.0))


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(lim=_lim, target=st.tuples(_coord, _coord, _coord),
       vel=st.one_of(st.none(), st.tuples(_coord, _coord, _coord)),
       yaw=st.floats(-20.0, 20.0), start=st.tuples(_speed, _speed, _speed, st.floats(-9.0, 9.0)))
def test_property_never_beyond_the_limits_and_a_position_is_reached(lim, target, vel, yaw,  # type: ignore[no-untyped-def]
                                                                   start) -> None:
    ref = np.zeros(12)
    ref[R_VEL:R_VEL + 3] = start[:3]
    ref[R_YAW] = start[3]
    ref0 = ref.copy()
    s = Shaper(lim)
    s.reset(ref)
    rows, braked = [], []
    pos = np.array(target)
    for k in range(20000):
        # A velocity target for a while, then the position (with no feed-forward).
        if vel is not None and k < 1000:
            s.step(DT, None, np.array(vel), yaw, 0.0, ref)
        else:
            s.step(DT, pos, None, yaw, 0.0, ref)
        rows.append(ref.copy())
        braked.append(s.braking is None and _within_speeds(ref, lim))
    arr = np.array(rows)
    assert np.isfinite(arr).all()
    # A start beyond the speed limits is braked to them first (no cut: a velocity step).
    k0 = braked.index(True)
    assert_braking(np.vstack([ref0, arr[:k0 + 1]]), lim)
    assert_within(arr[k0 + 1:], lim)  # the first tick may still carry the reset's acceleration
    err = pos - arr[-1, R_POS:R_POS + 3]
    # Reached, unless the slowest limits leave too little time: then closing in.
    if np.linalg.norm(err) > 1e-2:
        assert float(err @ arr[-1, R_VEL:R_VEL + 3]) > 0.0


@pytest.mark.parametrize("jerk", [1.0, 1.5, 4.0, 20.0, 80.0])
@pytest.mark.parametrize("acc", [0.5, 3.0, 6.5, 15.0])
def test_a_position_step_never_overshoots_whatever_the_jerk_and_acceleration(
        jerk: float, acc: float) -> None:
    # Found by the property test above: J 1.5 m/s^3 with A 6.5 m/s^2 overshot 0.75 m (and
    # A 6.5 with J 1.0, 8.5 m) before the braking was held to the jerk.
    lim = ShapingLimits(xy_vel_max_mps=12.0, acc_hor_mps2=acc, jerk_mps3=jerk)
    s = Shaper(lim)
    ref = np.zeros(12)
    s.reset(ref)
    target = np.array([49.0, 10.0, 0.0])
    along = target / np.linalg.norm(target)
    past = 0.0
    for _ in range(int(80.0 / DT)):
        s.step(DT, target, None, 0.0, 0.0, ref)
        past = max(past, float((ref[R_POS:R_POS + 3] - target) @ along))
    assert past < 0.02
    np.testing.assert_allclose(ref[R_POS:R_POS + 3], target, atol=0.01)


# --- the FC's Flight with the plant model, in process --------------------------------------

def flight_run(script, seconds: float, params: dict[str, float] | None = None):  # type: ignore[no-untyped-def]
    reg = ParamRegistry()
    for k, v in (params or {}).items():
        assert reg.set(k, v)[0]
    f = Flight(reg, Home())
    p = QuadParams().as_array()
    dist = Disturbance().as_array()  # off, no wind
    x = initial_state()
    work = new_work()
    t = 0.0
    f.set_state(x[:12].copy(), t)
    assert f.arm(True) is None
    tilts, zs = [], []
    while t < seconds:
        script(f, t)
        f.set_state(x[:12].copy(), t)
        f.tick()
        omega = f.out[0:4].copy()
        for j in range(2):
            rk4_step(x, omega, t + j * 0.001, 0.001, p, dist, work)
        t += DT
        assert np.isfinite(x).all()
        tilts.append(math.degrees(math.acos(min(1.0, math.cos(x[0]) * math.cos(x[1])))))
        zs.append(x[5])
    return np.array(tilts), np.array(zs), x


Script = Callable[[Flight, float], None]


def _offboard(first: Script, then: Script, t_switch: float = 8.0) -> Script:
    def script(f: Flight, t: float) -> None:
        (first if t < t_switch else then)(f, t)
        if f.mode != OFFBOARD:
            assert f.offboard(t) is None
    return script


def _pos(p: tuple[float, float, float], yaw: float = 0.0) -> Script:
    return lambda f, t: f.set_offboard_target(np.array(p, float), yaw, t)


def _vel(v: tuple[float, float, float], yaw: float = math.nan, rate: float = 0.0) -> Script:
    return lambda f, t: f.set_offboard_target(None, yaw, t, np.array(v, float), rate)


@pytest.mark.parametrize(("then", "end"), [
    (_pos((0.0, 5.0, 5.0)), (0.0, 5.0, 5.0)),
    (_pos((10.0, 0.0, 5.0), math.pi / 2), (10.0, 0.0, 5.0)),
    (_pos((0.0, 50.0, 10.0), math.pi), (0.0, 50.0, 10.0)),
    (_pos((-30.0, 40.0, 5.0), math.radians(270.0)), (-30.0, 40.0, 5.0)),
    (_vel((0.0, 5.0, 0.0), math.pi), None),
    (_vel((5.0, 0.0, 0.0), rate=0.5), None),
], ids=["pos-5N", "pos-10E-yaw90", "pos-50-yaw180", "pos-50-yaw270", "vel5-yaw180",
        "vel5-yawrate"])
def test_the_fc_stays_upright_through_offboard_steps(then, end) -> None:  # type: ignore[no-untyped-def]
    tilts, zs, x = flight_run(_offboard(_pos((0.0, 0.0, 5.0)), then), 40.0)
    assert tilts.max() < 45.0 + 5.0  # MPC_TILTMAX_AIR plus a small margin
    after = zs[int(8.0 / DT):]
    assert after.min() > 4.5  # never below the commanded 5 m (it was climbing there)
    if end is not None:
        np.testing.assert_allclose(x[3:6], end, atol=0.1)


def test_raw_steps_tumble_the_paper_loop_the_envelope_and_shaping_do_not() -> None:
    steps = _offboard(_pos((0.0, 0.0, 5.0)), _pos((10.0, 0.0, 5.0)))
    paper, _, _ = flight_run(steps, 16.0, Loop.PAPER.overlay())
    raw, _, _ = flight_run(steps, 16.0, {"OFB_SHAPE": 0})
    shaped, _, _ = flight_run(steps, 16.0)
    assert paper.max() > 45.0 + 5.0  # the paper's loop leans past any limit on a 10 m step
    assert raw.max() < 45.0 + 1.0  # the thrust-vector limit holds it, unshaped
    assert shaped.max() < 30.0


def test_shaped_target_goes_there_at_the_speed_asked_and_holds() -> None:
    def script(f: Flight, t: float) -> None:
        if t < 8.0:
            if f.mode != OFFBOARD:
                f.set_offboard_target(np.array([0.0, 0.0, 5.0]), 0.0, t)
                assert f.offboard(t) is None
            f.set_offboard_target(np.array([0.0, 0.0, 5.0]), 0.0, t)
        elif f.goto is None:
            assert f.shaped_target(np.array([20.0, -10.0, 8.0]), math.pi / 2, 2.0) is None

    reg_flight: list[Flight] = []

    def keep(f: Flight, t: float) -> None:
        if not reg_flight:
            reg_flight.append(f)
        script(f, t)
        if t >= 8.0:
            v_h = math.hypot(f.ref[R_VEL], f.ref[R_VEL + 1])
            assert v_h <= 2.0 + 1e-9  # the goto's speed
    tilts, zs, x = flight_run(keep, 36.0)
    f = reg_flight[0]
    assert f.mode == HOLD  # as PX4's reposition
    np.testing.assert_allclose(x[3:6], (20.0, -10.0, 8.0), atol=0.1)
    assert x[2] == pytest.approx(math.pi / 2, abs=0.02)
    assert tilts.max() < 20.0 and zs[int(8.0 / DT):].min() > 4.9
    assert Flight(ParamRegistry(), Home()).shaped_target(np.zeros(3), 0.0) == \
        "Reposition denied: not armed"
    assert f.shaped_target(np.array([math.nan, 0.0, 1.0]), 0.0).startswith(
        "Reposition denied: position")
