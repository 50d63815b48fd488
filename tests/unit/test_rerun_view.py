"""groundstation.telemetry.view's Rerun writer on made-up records (the real flight is
tests/process/test_flight_view.py): what lands under which entity, read back with Rerun's
own reader; a mode held for fewer ticks than ``--every`` still shows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fc.core import flightlog
from groundstation.telemetry import scene, view
from tests.telemetry_helpers import PLOTS, read_rrd


def test_records_texts_and_modes_land_where_the_view_reads_them(tmp_path: Path) -> None:
    n = 30
    rng = np.random.default_rng(5)
    rows = rng.normal(scale=0.2, size=(n, flightlog.WIDTH))
    rows[:, flightlog.OFFSETS["armed"]] = 1.0
    rows[:, flightlog.OFFSETS["main_mode"]] = 4.0
    rows[:, flightlog.OFFSETS["sub_mode"]] = 3.0  # HOLD
    rows[12, flightlog.OFFSETS["sub_mode"]] = 4.0  # one tick of MISSION
    recs = scene.Records(np.arange(1, n + 1), np.arange(1, n + 1) * 2000, rows)
    shown = recs.ticks % 5 == 0
    out = tmp_path / "v.rrd"
    rec, url = view.open_recording(str(out), False, 0, 0, "unit")
    assert url is None
    sc = view.RerunScene(rec)
    sc.records(7, scene.Records(recs.ticks[shown], recs.t_us[shown], recs.rows[shown]))
    sc.modes_of(7, recs)
    sc.text(7, 4000, 2, 4, "low battery")
    rec.flush()
    rec.disconnect()
    rrd = read_rrd(out)
    for entity in ("/world/uav7/vehicle", "/world/uav7/path", "/world/uav7/reference",
                   *(f"/plots/{g}/uav7" for g in PLOTS)):
        assert rrd[entity]["tick"] == [5, 10, 15, 20, 25, 30], entity
    pos, quat = scene.pose(scene.Records(recs.ticks[shown], recs.t_us[shown],
                                         recs.rows[shown]))
    np.testing.assert_allclose([p[0] for p in rrd["/world/uav7/vehicle"]
                                ["Transform3D:translation"]], pos, atol=1e-6)
    np.testing.assert_allclose([q[0] for q in rrd["/world/uav7/vehicle"]
                                ["Transform3D:quaternion"]], quat, atol=1e-6)
    assert len(rrd["/world/uav7/vehicle/rotors"]["static:Ellipsoids3D:centers"][0]) == 4
    assert rrd["/plots/rotor_speed_radps/uav7"]["static:SeriesLines:names"][0] == \
        ["1", "2", "3", "4"]
    modes = [(t, m[0]) for t, m in zip(rrd["/log/uav7/mode"]["tick"],
                                       rrd["/log/uav7/mode"]["TextLog:text"], strict=True)]
    assert modes == [(1, "HOLD armed"), (13, "MISSION armed"), (14, "HOLD armed")]
    assert rrd["/log/uav7/text"]["TextLog:text"] == [["low battery"]]
    assert rrd["/log/uav7/text"]["TextLog:level"] == [["WARN"]]
