"""groundstation.telemetry.mcap_export on a made-up flight (the real flight's export is
tests/process/test_flight_view.py): Foxglove's schema names, the fields each schema
requires in every message, one message per shown tick, log time the records' own stamps
(epoch us here, as the tlog convention has them), the texts and mode changes in time order."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from common.frames import DEFAULT_HOME
from fc.core import flightlog
from groundstation.sitl.runner import ROOT
from groundstation.telemetry import mcap_export, scene

EPOCH_US = 1_766_448_000_000_000  # 2025-12-23 00:00 UTC


def _flight(n: int = 40) -> scene.Flight:
    rng = np.random.default_rng(7)
    rows = rng.normal(scale=0.1, size=(n, flightlog.WIDTH))
    rows[:, flightlog.OFFSETS["armed"]] = (np.arange(n) >= 3)[:, None]
    rows[:, flightlog.OFFSETS["main_mode"]] = 4.0
    rows[:, flightlog.OFFSETS["sub_mode"]] = 4.0
    t_us = np.arange(1, n + 1, dtype=np.int64) * 2000
    recs = scene.Records(np.arange(1, n + 1, dtype=np.int64), t_us, rows)
    return scene.Flight(recs, t_us + EPOCH_US, ((0, 6, "ready"), (50_000, 4, "low battery")),
                        sysid=3)


def _read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, Any]]]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        msgs: dict[str, list[tuple[int, Any]]] = {}
        schemas: dict[str, str] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            schemas[channel.topic] = schema.name
            doc = json.loads(message.data)
            for field in json.loads(schema.data)["required"]:
                assert field in doc, (channel.topic, field)
            msgs.setdefault(channel.topic, []).append((message.log_time, doc))
    return schemas, msgs


def test_a_flight_exported_reads_back_with_foxglove_schemas(tmp_path: Path) -> None:
    flight = _flight()
    plan = scene.plan_from_file(str(ROOT / "missions" / "fence_example.plan"), DEFAULT_HOME)
    out = tmp_path / "f.mcap"
    counts = mcap_export.export(flight, out, plan, every=5, sysid=flight.sysid)
    schemas, msgs = _read(out)
    assert schemas == {
        "/tf": "foxglove.FrameTransform", "/uav3/pose": "foxglove.PoseInFrame",
        "/uav3/scene": "foxglove.SceneUpdate", "/uav3/log": "foxglove.Log",
        **{f"/uav3/{g}": f"quad.{g}" for g in scene.series(flight.records)}}
    assert counts == {t: len(m) for t, m in msgs.items()}
    shown = flight.records.ticks[flight.records.ticks % 5 == 0]
    assert [d["tick"] for _, d in msgs["/uav3/rotor_speed_radps"]] == shown.tolist()
    stamps = [t for t, _ in msgs["/uav3/pose"]]
    assert stamps == ((flight.records.t_us[shown - 1] + EPOCH_US) * 1000).tolist()
    first = msgs["/uav3/pose"][0][1]
    assert first["timestamp"] == {"sec": stamps[0] // 10**9, "nsec": stamps[0] % 10**9}
    rows = scene.Records(shown, flight.records.t_us[shown - 1], flight.records.rows[shown - 1])
    pos, quat = scene.pose(rows)
    np.testing.assert_allclose([[d["pose"]["position"][k] for k in "xyz"]
                                for _, d in msgs["/uav3/pose"]], pos)
    tf = msgs["/tf"][0][1]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "uav3")
    np.testing.assert_allclose([tf["rotation"][k] for k in "xyzw"], quat[0])
    err = msgs["/uav3/position_error_m"][2][1]
    np.testing.assert_allclose([err[k] for k in "xyz"],
                               scene.series(rows)["position_error_m"][1][2])
    # the scene: body, mission and fence first, then the path
    ents = {e["id"]: e for e in msgs["/uav3/scene"][0][1]["entities"]}
    assert set(ents) == {"body", "mission", "fence"}
    assert len(ents["body"]["cylinders"]) == 4 and ents["body"]["frame_locked"]
    assert len(ents["fence"]["lines"]) == 2 and len(ents["mission"]["texts"]) == 3
    # texts and mode changes (every tick, not one in 5), in time order
    log = [(d["name"], d["message"], d["level"]) for _, d in msgs["/uav3/log"]]
    assert log == [("uav3/statustext", "ready", 2), ("uav3/mode", "MISSION disarmed", 2),
                   ("uav3/mode", "MISSION armed", 2), ("uav3/statustext", "low battery", 3)]
    times = [t for t, _ in msgs["/uav3/log"]]
    assert times == [(t + EPOCH_US) * 1000 for t in (0, 2000, 8000, 50_000)]  # tick 4 armed
