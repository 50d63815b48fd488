"""The physical reference for the ISE (groundstation.tuning.reference, issue 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.airframe import QuadParams
from groundstation.tuning.reference import (
    acceleration_bounds,
    ise_ratios,
    physical_ise,
    step_ise,
)
from groundstation.tuning.scenarios import (
    HOVER_TARGET_ENU_M,
    HOVER_YAW_RAD,
    circle_land,
    hover,
)
from sim_plant.params import Disturbance


def test_bounds_follow_the_rotor_limit_and_the_tilt() -> None:
    p = QuadParams()
    b = acceleration_bounds(p, tilt_max_rad=math.radians(30.0))
    t_max = 4.0 * p.b_ns2 * p.omega_max_radps ** 2
    assert b.hi[3] == pytest.approx(t_max / p.mass_kg - p.g_mps2)
    assert b.lo[3] == -p.g_mps2  # rotors off: free fall
    assert b.hi[1] == pytest.approx(p.g_mps2 * math.tan(math.radians(30.0)))
    # Untilted limit: the thrust's horizontal part with the weight held.
    b90 = acceleration_bounds(p, tilt_max_rad=1.5)
    assert b90.hi[1] == pytest.approx(math.sqrt((t_max / p.mass_kg) ** 2 - p.g_mps2 ** 2))
    # More rotor speed, more authority.
    faster = acceleration_bounds(QuadParams(omega_max_radps=500.0))
    assert faster.hi[3] > b.hi[3] and faster.hi[0] >= b.hi[0]


@pytest.mark.parametrize("tilt", [0.0, -0.1, math.pi / 2, math.nan])
def test_a_bad_tilt_is_refused(tilt: float) -> None:
    with pytest.raises(ValueError, match="tilt"):
        acceleration_bounds(QuadParams(), tilt)


def test_a_rotor_limit_that_cannot_lift_is_refused() -> None:
    with pytest.raises(ValueError, match="cannot lift"):
        acceleration_bounds(QuadParams(omega_max_radps=100.0))


def test_step_ise_closed_form_symmetric() -> None:
    # Symmetric bang-bang over d with bound a, each half h = sqrt(d / a):
    # int_0^h (d - a t^2/2)^2 dt + int_0^h (a u^2/2)^2 du = d^2 h (1 - 1/3 + 1/20 + 1/20).
    d, a = 1.0, 4.0
    h = math.sqrt(d / a)
    assert step_ise(d, a, a) == pytest.approx(d * d * h * 23.0 / 30.0, rel=1e-12)


def test_step_ise_against_a_fine_numerical_integral() -> None:
    d, a1, a2 = 2.0, 19.6, 9.8
    v = math.sqrt(2 * d * a1 * a2 / (a1 + a2))
    t1, t2 = v / a1, v / a2
    t = np.linspace(0.0, t1 + t2, 200001)
    p = np.where(t < t1, 0.5 * a1 * t ** 2, d - 0.5 * a2 * (t1 + t2 - t) ** 2)
    assert step_ise(d, a1, a2) == pytest.approx(np.trapezoid((d - p) ** 2, t), rel=1e-6)
    assert step_ise(0.0, a1, a2) == 0.0


def test_hover_matches_the_closed_form_of_each_axis() -> None:
    b = acceleration_bounds()
    ref = physical_ise(hover())
    x, y, z = HOVER_TARGET_ENU_M
    assert ref["x"] == pytest.approx(step_ise(x, b.hi[1], b.hi[1]), rel=2e-3)
    assert ref["y"] == pytest.approx(step_ise(y, b.hi[2], b.hi[2]), rel=2e-3)
    # z climbs: accelerate up (thrust), brake by falling.
    assert ref["z"] == pytest.approx(step_ise(z, b.hi[3], -b.lo[3]), rel=2e-3)
    assert ref["yaw"] == pytest.approx(step_ise(HOVER_YAW_RAD, b.hi[0], b.hi[0]), rel=2e-2)


def test_a_known_disturbance_within_authority_changes_little() -> None:
    calm = physical_ise(hover())
    windy = physical_ise(hover(Disturbance("paper")))
    for axis in ("x", "y", "z"):
        assert windy[axis] == pytest.approx(calm[axis], rel=0.01)


def test_a_feasible_reference_is_followed_exactly() -> None:
    # The mission's reference starts at the vehicle and is shaped by the planner: the
    # fastest vehicle tracks it with (almost) no error, so no ratio is defined.
    ref = physical_ise(circle_land(Disturbance("paper")))
    assert all(v < 1e-6 for v in ref.values())


def test_the_reference_is_below_every_flown_ise_on_hover() -> None:
    from groundstation.tuning.claims import fly
    from missions import PAPER_PSO

    res = fly(PAPER_PSO.to_params(), "hover:paper")
    ratios = ise_ratios(res.metrics, physical_ise(hover(Disturbance("paper"))))
    for axis in ("yaw", "x", "y", "z"):
        assert ratios[axis] > 1.0
    ratios0 = ise_ratios(res.metrics, {"x": 0.0})
    assert math.isnan(ratios0["x"])


def test_a_bad_step_is_refused() -> None:
    with pytest.raises(ValueError, match="step"):
        physical_ise(hover(), dt_s=0.0)
