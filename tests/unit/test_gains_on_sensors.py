"""The shipped gain sets meant for a vehicle on sensors and the EKF fly the paper's scenarios
on the px4-gazebo profile to the end, for every sensor seed tried (issue 13).

``tuned-pso`` was tuned on the idealised loop (the true state) and is not among them: its
hover step rides the stability edge (rotors saturated a quarter of the first 1.5 s, 60 deg
of tilt, thrust down to 0.7 g while braking), and the EKF's tilt error at take-off, the
accelerometer's turn-on bias over g (unobservable while the vehicle sits still aligning),
tips it over within a second for some seeds. ``tuned-pso-ekf`` is the same PSO run tuned
on the sensors and the EKF, worst case over several noise streams, which keeps the margin.
"""

from __future__ import annotations

import pytest

from fc.core.config import configs_from_params
from groundstation.tuning.metrics import M_DIVERGED, M_DURATION, M_EST_ATT, M_F, M_T_DIV
from groundstation.tuning.scenarios import scenario_named
from groundstation.tuning.sim import Sensing, simulate
from missions import Loop, read_parm
from missions.gains import gains_dir

EKF_SETS = ("paper-pso", "tuned-pso-ekf")
CASES = (("hover", "off"), ("hover", "paper"), ("circle_land", "off"),
         ("circle_land", "paper"))
SEEDS = range(5)


def _fly(name: str, scenario: str, disturbance: str, seed: int | None) -> dict[str, float]:
    vc = configs_from_params(Loop.PAPER.applied(read_parm(gains_dir() / f"{name}.parm")))
    scn = scenario_named(scenario, disturbance, vc.guidance)
    sensing = None if seed is None else Sensing.from_params(
        vc.values, profile="px4-gazebo", estimator="ekf", seed=seed)
    m = simulate(scn, vc.gains, vc.ctrl, vc.plant, sensing=sensing).metrics
    return {"diverged": float(m[M_DIVERGED]), "t_div": float(m[M_T_DIV]),
            "F": float(m[M_F]), "duration": float(m[M_DURATION]),
            "att_deg": float(m[M_EST_ATT])}


@pytest.mark.parametrize("name", EKF_SETS)
@pytest.mark.parametrize(("scenario", "disturbance"), CASES)
def test_ekf_gain_set_flies_every_seed_to_the_end(name: str, scenario: str,
                                                   disturbance: str) -> None:
    ideal = _fly(name, scenario, disturbance, None)
    for seed in SEEDS:
        r = _fly(name, scenario, disturbance, seed)
        assert r["diverged"] == 0.0, (
            f"{name} {scenario}:{disturbance} seed {seed} diverged at {r['t_div']:.3f} s")
        assert r["duration"] == pytest.approx(ideal["duration"])
        # Noise costs tracking, but the flight stays the same flight: F within a small
        # margin of the ideal loop's (circle_land's ideal F is near zero: an absolute one).
        assert r["F"] < 1.25 * ideal["F"] + 0.5, (name, scenario, disturbance, seed, r, ideal)


def test_tuned_pso_ekf_flies_where_tuned_pso_tips_over() -> None:
    """Seed 4's accelerometer turn-on bias gives the EKF a (-2.1, +1.0) deg roll/pitch error
    at take-off: tuned-pso diverges on it within a second of the hover step; the set tuned
    on the sensors flies it, and still beats the paper's PSO gains on the ideal loop."""
    old = _fly("tuned-pso", "hover", "off", 4)
    assert old["diverged"] == 1.0 and old["t_div"] < 1.0
    new = _fly("tuned-pso-ekf", "hover", "off", 4)
    assert new["diverged"] == 0.0
    assert _fly("tuned-pso-ekf", "hover", "off", None)["F"] < \
        _fly("paper-pso", "hover", "off", None)["F"]
