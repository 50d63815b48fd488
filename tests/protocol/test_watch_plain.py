"""``quad-gcs watch --plain`` lines are for scripts (issue 15): ``key=value`` fields, several
numbers comma-separated, no empty field. A watcher is fed real tick samples (the schema the
FC publishes) and its lines are parsed back to the numbers it was given."""

from __future__ import annotations

import time

import pytest

from common import telemetry as tm
from common.mavlink.modes import MISSION, mode_name
from groundstation.telemetry.watch import Watcher, parse_plain_line, plain_line


def _tick(seq: int, pos: tuple[float, float, float], omega: tuple[float, ...]) -> tm.Tick:
    return tm.Tick(seq, seq * 2000, time.time_ns(), seq,
                   attitude=(0.0,) * 6, position=(*pos, 0.0, 0.0, 0.0), reference=None,
                   smc_error=(0.01, -0.02, 0.03, -1.5, 0.25, 0.0), smc_surface=None,
                   smc_terms=None, rotor_cmd=(0.0,) * 4 + omega, mode=(True, *MISSION))


@pytest.mark.parametrize("pos", [(0.0, 0.0, 0.0), (-12.345, 3.0, 150.5), (1.0, -2.0, 0.004)])
def test_plain_status_lines_parse_back_to_the_numbers(pos: tuple[float, float, float]) -> None:
    w = Watcher(plain=True)
    w.on_alive(1, True)
    omega = (0.0, 7.0, 350.4, 399.6)
    w.on_tick(1, _tick(5, pos, omega), time.time_ns())
    (row,) = w.rows()
    line = plain_line(row)
    assert ",," not in line and "=," not in line and ",\x20" not in line, line
    f = parse_plain_line(line)
    assert f["vehicle"] == (1.0,) and f["link"] == "up"
    assert f["mode"] == mode_name(MISSION).replace(" ", "_") and f["armed"] == "yes"
    assert f["pos_enu_m"] == pytest.approx(pos, abs=0.005)
    assert f["omega_radps"] == pytest.approx(omega, abs=0.5)
    assert f["err_xyz_m"] == pytest.approx((-1.5, 0.25, 0.0), abs=5e-4)
    assert f["err_rpy_rad"] == pytest.approx((0.01, -0.02, 0.03), abs=5e-4)
    assert f["t_s"] == pytest.approx((0.01,))
    assert len(f["omega_radps"]) == 4 and len(f["pos_enu_m"]) == 3


def test_a_vehicle_with_nothing_yet_has_dashes_not_empty_fields() -> None:
    w = Watcher(plain=True)
    w.on_alive(3, True)
    f = parse_plain_line(plain_line(w.rows()[0]))
    assert f["vehicle"] == (3.0,)
    assert f["mode"] == "-" and f["armed"] == "-" and f["pos_enu_m"] == "-"


@pytest.mark.parametrize("bad", ["status pos_enu_m=,,0.00", "status a=", "status =1",
                                 "vehicle 1 up", "status a=1,,2"])
def test_malformed_lines_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        parse_plain_line(bad)
