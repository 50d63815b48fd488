"""Chattering columns from a trace: high-frequency share of the rotor commands, and the
sliding surfaces' sign-change rate (groundstation.tuning.metrics, issue 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.tuning.metrics import (
    CH_HF_SHARE,
    CH_SW_RATE,
    N_CHATTER,
    chattering_from_trace,
)

RATE_HZ = 500.0


def _t(duration_s: float = 4.0) -> np.ndarray:
    return np.arange(int(duration_s * RATE_HZ)) / RATE_HZ


def _omega(t: np.ndarray, *parts: tuple[float, float]) -> np.ndarray:
    """Four equal rotor commands: 300 rad/s plus sines (amplitude, frequency Hz)."""
    w = np.full(t.shape, 300.0)
    for amp, f in parts:
        w = w + amp * np.sin(2.0 * math.pi * f * t)
    return np.tile(w[:, None], (1, 4))


def test_a_slow_command_has_no_high_frequency_power() -> None:
    t = _t()
    row = chattering_from_trace(t, _omega(t, (10.0, 2.0)), None)
    assert row.shape == (N_CHATTER,)
    assert row[CH_HF_SHARE] < 1e-3


def test_a_fast_command_has_all_its_power_above_the_cut_off() -> None:
    t = _t()
    row = chattering_from_trace(t, _omega(t, (10.0, 100.0)), None)
    assert row[CH_HF_SHARE] > 0.999


def test_the_share_is_the_power_fraction_of_a_mix() -> None:
    # Power goes as amplitude^2: 3^2 / (1^2 + 3^2) = 0.9 above 20 Hz.
    t = _t()
    row = chattering_from_trace(t, _omega(t, (1.0, 5.0), (3.0, 80.0)), None)
    assert row[CH_HF_SHARE] == pytest.approx(0.9, abs=0.01)


def test_the_late_window_ignores_the_start() -> None:
    # Fast chattering only in the first half: the steady-state (late) window sees none.
    t = _t()
    w = _omega(t, (1.0, 3.0))
    w[: t.size // 2] += 20.0 * np.sin(2.0 * math.pi * 100.0 * t[: t.size // 2])[:, None]
    assert chattering_from_trace(t, w, None)[CH_HF_SHARE] < 1e-2
    assert chattering_from_trace(t, w, None, window="all")[CH_HF_SHARE] > 0.9


def test_a_constant_command_has_no_share() -> None:
    t = _t()
    row = chattering_from_trace(t, np.full((t.size, 4), 250.0), None)
    assert math.isnan(row[CH_HF_SHARE])


def test_switching_rate_counts_sign_changes_per_second() -> None:
    t = _t(4.0)
    s = np.zeros((t.size, 6))
    s[:, 3] = np.sin(2.0 * math.pi * 5.0 * t + 0.1)  # 10 sign changes per second
    s[:, 4] = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)  # every tick: 500 per second
    s[:, 5] = 1e-3  # one-sided: no change
    s[:, 0] = np.where(np.arange(t.size) % 4 == 0, 0.0, 1.0)  # zeros are not a change
    row = chattering_from_trace(t, _omega(t, (1.0, 1.0)), s)
    rate = row[CH_SW_RATE:CH_SW_RATE + 6]
    assert rate[3] == pytest.approx(10.0, abs=0.6)
    assert rate[4] == pytest.approx(RATE_HZ, rel=0.01)
    assert rate[5] == 0.0
    assert rate[0] == 0.0


def test_no_surfaces_no_rates() -> None:
    t = _t()
    row = chattering_from_trace(t, _omega(t, (1.0, 1.0)), None)
    assert np.all(np.isnan(row[CH_SW_RATE:CH_SW_RATE + 6]))


@pytest.mark.parametrize(("kw", "word"), [({"cutoff_hz": 0.0}, "cut-off"),
                                          ({"cutoff_hz": math.nan}, "cut-off"),
                                          ({"window": "early"}, "window")])
def test_bad_settings_are_refused_naming_them(kw: dict[str, object], word: str) -> None:
    t = _t()
    with pytest.raises(ValueError, match=word):
        chattering_from_trace(t, _omega(t), None, **kw)  # type: ignore[arg-type]


def test_the_paper_sign_controller_chatters_more_than_its_boundary_layer() -> None:
    """On the project's own model: Table II PSO under the paper's disturbance, sign against
    sat (phi 0.05): the sign law's rotor commands carry more power above 20 Hz and its
    z surface changes sign, the boundary layer's does not."""
    from groundstation.tuning.claims import chattering_of, fly
    from groundstation.tuning.metrics import AXIS_NAMES
    from missions import PAPER_PSO

    rows = {}
    for mode in (0.0, 1.0):
        res = fly({**PAPER_PSO.to_params(), "SMC_SW_MODE": mode, "SMC_BL_PHI": 0.05},
                  "hover:paper")
        rows[mode] = chattering_of(res.trace)
    z = CH_SW_RATE + AXIS_NAMES.index("z")
    assert rows[0.0][CH_HF_SHARE] > 10 * rows[1.0][CH_HF_SHARE]
    assert rows[0.0][z] > 10.0
    assert rows[1.0][z] < rows[0.0][z]


def test_quad_tune_eval_writes_the_chattering_columns(tmp_path: object) -> None:
    import json
    from pathlib import Path

    from groundstation.tuning.cli import main
    from missions import mission_path

    js = Path(str(tmp_path)) / "eval.json"
    parm = mission_path("circle_land").parent / "gains" / "paper-pso.parm"
    assert main(["eval", "--gains", str(parm), "--scenario", "hover", "--disturbance",
                 "paper", "--json", str(js)]) == 0
    ch = json.loads(js.read_text())["runs"]["paper-pso"]["chattering"]
    assert ch["hf_cutoff_hz"] == 20.0
    assert 0.0 < ch["hf_share"] < 1.0
    assert ch["switch_rate_hz"]["z"] > 10.0
