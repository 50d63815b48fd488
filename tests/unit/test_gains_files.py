"""Gain sets and `.parm` files: round trips, the shipped files, and a corpus of broken files."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.parameters import (
    GAIN_MAX,
    GAIN_NAMES,
    PAPER_CS_K,
    PAPER_CS_LAMBDA,
    PAPER_PSO_K,
    PAPER_PSO_LAMBDA,
    SPEC_BY_NAME,
)
from missions.gains import (
    PAPER_CS,
    PAPER_PSO,
    GainFileError,
    GainSet,
    gains_dir,
    read_gains,
    read_parm,
    write_gains,
    write_parm,
)

BROKEN = Path(__file__).parents[1] / "data" / "broken"

# file -> (line the error must name or None for whole-file, words the reason must contain)
BROKEN_PARM: dict[str, tuple[int | None, tuple[str, ...]]] = {
    "duplicate-name.parm": (14, ("duplicate", "SMC_K_Z", "line 13")),
    "unknown-param.parm": (10, ("unknown", "SMC_KX", "SMC_K_X")),
    "negative-gain.parm": (8, ("SMC_K_PITCH", "-0.1", "[0, 1000]")),
    "missing-gain.parm": (None, ("missing", "SMC_K_Y", "SMC_K_Z")),
    "nan-value.parm": (1, ("SMC_LAM_ROLL", "not finite", "[0, 1000]")),
    "inf-value.parm": (2, ("SMC_LAM_PITCH", "not finite", "[0, 1000]")),
    "not-a-number.parm": (3, ("SMC_LAM_PITCH", "4x2.6", "not a number", "[0, 1000]")),
    "too-many-fields.parm": (1, ("NAME VALUE",)),
    "missing-value.parm": (1, ("NAME VALUE",)),
    "gain-too-large.parm": (2, ("SMC_LAM_YAW", "5000", "[0, 1000]", "1/s")),
    "non-integer-mode.parm": (1, ("SMC_SW_MODE", "integer")),
    "not-utf8.parm": (1, ("UTF-8",)),
}


def test_every_broken_parm_file_is_listed() -> None:
    on_disk = {p.name for p in BROKEN.glob("*.parm")}
    assert on_disk == set(BROKEN_PARM), "register new corpus files in BROKEN_PARM"


@pytest.mark.parametrize("name", sorted(BROKEN_PARM))
def test_broken_parm_is_refused_naming_file_and_line(name: str) -> None:
    path = BROKEN / name
    before = path.read_bytes()
    line, words = BROKEN_PARM[name]
    with pytest.raises(GainFileError) as info:
        read_gains(path)
    message = str(info.value)
    where = f"{path}:{line}:" if line is not None else f"{path}:"
    assert message.startswith(where), message
    for word in words:
        assert word in message, (word, message)
    assert info.value.line == line
    assert path.read_bytes() == before  # a refused read never touches the file


def test_shipped_gain_files_are_table_ii() -> None:
    pso = read_gains(gains_dir() / "paper-pso.parm")
    cs = read_gains(gains_dir() / "paper-cs.parm")
    assert pso == PAPER_PSO and pso.lam == PAPER_PSO_LAMBDA and pso.k == PAPER_PSO_K
    assert cs == PAPER_CS and cs.lam == PAPER_CS_LAMBDA and cs.k == PAPER_CS_K
    for name in ("paper-pso.parm", "paper-cs.parm"):
        assert "Table II" in (gains_dir() / name).read_text()


def test_shipped_pso_file_is_what_write_gains_writes(tmp_path: Path) -> None:
    shipped = gains_dir() / "paper-pso.parm"
    header = "\n".join(line[2:] for line in shipped.read_text().splitlines()
                       if line.startswith("# "))
    write_gains(tmp_path / "pso.parm", PAPER_PSO, header)
    assert (tmp_path / "pso.parm").read_bytes() == shipped.read_bytes()


def test_array_and_params_views() -> None:
    a = PAPER_PSO.as_array()
    assert a.dtype == np.float64 and a.shape == (12,)
    assert tuple(a[:6]) == PAPER_PSO_LAMBDA and tuple(a[6:]) == PAPER_PSO_K
    assert GainSet.from_array(a) == PAPER_PSO
    params = PAPER_PSO.to_params()
    assert tuple(params) == GAIN_NAMES
    assert GainSet.from_params({**params, "SMC_SW_MODE": 1.0}) == PAPER_PSO


@pytest.mark.parametrize(("lam", "k", "words"), [
    ((1.0,) * 5, (1.0,) * 6, ("6 values",)),
    ((1.0,) * 6, (1.0,) * 5 + (-1.0,), ("SMC_K_Z", "[0, 1000]")),
    ((1.0,) * 6, (1.0,) * 5 + (math.nan,), ("SMC_K_Z", "not finite")),
    ((math.inf,) + (1.0,) * 5, (1.0,) * 6, ("SMC_LAM_ROLL", "not finite")),
    ((1.0,) * 6, (1.0,) * 5 + (GAIN_MAX * 2,), ("SMC_K_Z", "2000")),
])
def test_gainset_refuses_bad_values(lam: tuple[float, ...], k: tuple[float, ...],
                                    words: tuple[str, ...]) -> None:
    with pytest.raises(ValueError) as info:
        GainSet(lam, k)
    for word in words:
        assert word in str(info.value)


def test_from_array_and_from_params_refuse_bad_shapes() -> None:
    with pytest.raises(ValueError, match="shape"):
        GainSet.from_array(np.zeros(11))
    with pytest.raises(ValueError, match="SMC_K_Z"):
        GainSet.from_params({n: 1.0 for n in GAIN_NAMES[:-1]})


def test_read_parm_returns_other_known_params(tmp_path: Path) -> None:
    path = tmp_path / "full.parm"
    path.write_text("# full set\n\nSMC_SW_MODE,2  # tanh\n" +
                    "".join(f"{n}\t{v!r}\n" for n, v in PAPER_CS.to_params().items()))
    params = read_parm(path)
    assert params["SMC_SW_MODE"] == 2.0
    assert read_gains(path) == PAPER_CS


gain = st.floats(min_value=0.0, max_value=GAIN_MAX, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(gain, min_size=12, max_size=12))
def test_parm_round_trip_is_bit_exact(tmp_path_factory: pytest.TempPathFactory,
                                      values: list[float]) -> None:
    path = tmp_path_factory.mktemp("rt") / "g.parm"
    gains = GainSet.from_array(values)
    write_gains(path, gains, "random\nmulti-line header")
    back = read_gains(path)
    assert back == gains
    assert back.as_array().tobytes() == gains.as_array().tobytes()


def test_failed_write_leaves_existing_file_intact(tmp_path: Path) -> None:
    path = tmp_path / "g.parm"
    write_gains(path, PAPER_PSO)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="SMC_K_Z"):
        write_parm(path, {**PAPER_PSO.to_params(), "SMC_K_Z": -1.0})
    with pytest.raises(ValueError, match="unknown"):
        write_parm(path, {"NOT_A_PARAM": 1.0})
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["g.parm"]  # no temp file left behind


def test_write_parm_checks_every_declared_bound(tmp_path: Path) -> None:
    spec = SPEC_BY_NAME["CTRL_RATE_HZ"]
    with pytest.raises(ValueError, match=r"\[50, 2000\]"):
        write_parm(tmp_path / "x.parm", {"CTRL_RATE_HZ": spec.max + 1})
    assert not (tmp_path / "x.parm").exists()
