"""``quad-gcs log export FILE --mcap OUT.mcap``: a flight as MCAP with Foxglove's well-known
schemas, so Foxglove opens it (its 3-D, plot and log panels), from the FC's ``.tlog`` or a
Zenoh recording (``quad-gcs record``, ``.parquet``).

JSON messages with JSON-schema schemas (the ``mcap`` library's writer); the schema names and
fields are Foxglove's (foxglove-sdk ``schemas/jsonschema``). Channels, for vehicle ``uavN``:

- ``/tf`` (foxglove.FrameTransform): ``world`` -> ``uavN``, the pose at each shown tick;
- ``/uavN/pose`` (foxglove.PoseInFrame): the same pose in ``world``;
- ``/uavN/scene`` (foxglove.SceneUpdate): the body and rotors (frame ``uavN``), the mission's
  waypoints and route and the fence (frame ``world``) at the start; the flown path so far
  every ``PATH_EVERY_S`` of sim time;
- ``/uavN/<group>`` (``quad.<group>``): the plotted series of
  groundstation.telemetry.scene (position error, attitude and reference, rotor speeds,
  sliding surfaces, control effort ...), one number per field, with ``tick`` and
  ``sim_time_s``;
- ``/uavN/log`` (foxglove.Log): the STATUSTEXTs and the changes of mode.

Log time: the record's own stamp (a tlog's record stamps, epoch us by the tlog
convention; a recording's publish wall time), in ns; one tick in ``--every`` is written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.telemetry import scene

DEFAULT_EVERY = 5
PATH_EVERY_S = 1.0
# foxglove.Log levels
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5
SEVERITY_LEVEL = (LOG_FATAL, LOG_FATAL, LOG_FATAL, LOG_ERROR, LOG_WARNING, LOG_INFO, LOG_INFO,
                  LOG_DEBUG)  # MAV_SEVERITY 0..7
LINE_STRIP, LINE_LOOP = 0, 1

# --- Foxglove's JSON schemas (their field names; descriptions left out) ---------------------

_NUM = {"type": "number"}
_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_DURATION = {"type": "object", "title": "duration",
             "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}


def _obj(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


def _arr(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_VEC3 = _obj("foxglove.Vector3", {k: _NUM for k in "xyz"})
_POINT3 = _obj("foxglove.Point3", {k: _NUM for k in "xyz"})
_QUAT = _obj("foxglove.Quaternion", {k: _NUM for k in "xyzw"})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {k: _NUM for k in "rgba"})
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"type": "integer", "enum": [0, 1, 2]}, "pose": _POSE, "thickness": _NUM,
    "scale_invariant": {"type": "boolean"}, "points": _arr(_POINT3), "color": _COLOR,
    "colors": _arr(_COLOR), "indices": _arr({"type": "integer", "minimum": 0})})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {
    "pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR})
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_TEXT = _obj("foxglove.TextPrimitive", {
    "pose": _POSE, "billboard": {"type": "boolean"}, "font_size": _NUM,
    "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}})
_ENTITY_ARRAYS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                  "models")
_ENTITY = {"title": "foxglove.SceneEntity", "type": "object", "properties": {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
    "metadata": _arr(_obj("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                    "value": {"type": "string"}})),
    **{k: _arr({"type": "object"}) for k in _ENTITY_ARRAYS},
    "spheres": _arr(_SPHERE), "cylinders": _arr(_CYLINDER), "lines": _arr(_LINE),
    "texts": _arr(_TEXT)},
    "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
                 *_ENTITY_ARRAYS]}
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransform": _obj("foxglove.FrameTransform", {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}),
    "foxglove.PoseInFrame": _obj("foxglove.PoseInFrame", {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}),
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {
        "deletions": _arr({"type": "object"}), "entities": _arr(_ENTITY)}),
    "foxglove.Log": _obj("foxglove.Log", {
        "timestamp": _TIME, "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}}),
}


def series_schema(group: str, names: tuple[str, ...]) -> dict[str, Any]:
    """``quad.<group>``: one number per series (null where not sent), tick, sim time."""
    props: dict[str, Any] = {"timestamp": _TIME, "tick": {"type": "integer"},
                             "sim_time_s": _NUM}
    props.update({n: {"type": ["number", "null"]} for n in names})
    return _obj(f"quad.{group}", props)


# --- messages -------------------------------------------------------------------------------

def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _xyz(v: Any) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _pose(p: Any, q: Any = (0.0, 0.0, 0.0, 1.0)) -> dict[str, Any]:
    return {"position": _xyz(p), "orientation": dict(zip("xyzw", map(float, q), strict=True))}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(ns: int, frame: str, ident: str, frame_locked: bool = False,
            **prims: list[dict[str, Any]]) -> dict[str, Any]:
    e: dict[str, Any] = {"timestamp": _time(ns), "frame_id": frame, "id": ident,
                         "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked,
                         "metadata": []}
    e.update({k: prims.get(k, []) for k in _ENTITY_ARRAYS})
    return e


def _line(points: Any, color: dict[str, float], kind: int = LINE_STRIP,
          thickness: float = 0.03) -> dict[str, Any]:
    return {"type": kind, "pose": _pose((0, 0, 0)), "thickness": thickness,
            "scale_invariant": False, "points": [_xyz(p) for p in points], "color": color,
            "colors": [], "indices": []}


def body_entity(ns: int, frame: str) -> dict[str, Any]:
    """The arms and the four rotors (rotor 1, the front one, red) in the vehicle's frame."""
    ends = [(dx * scene.ARM_M, dy * scene.ARM_M, 0.0) for dx, dy in scene.ROTOR_DIRECTIONS]
    grey, red, blue = _rgba(0.8, 0.8, 0.8), _rgba(0.9, 0.25, 0.2), _rgba(0.25, 0.55, 0.9)
    rotors = [{"pose": _pose(e), "size": {"x": 0.18, "y": 0.18, "z": 0.01}, "bottom_scale": 1.0,
               "top_scale": 1.0, "color": red if i == 0 else blue} for i, e in enumerate(ends)]
    arms = [_line([ends[0], ends[2]], grey, thickness=0.02),
            _line([ends[1], ends[3]], grey, thickness=0.02)]
    return _entity(ns, frame, "body", frame_locked=True, cylinders=rotors, lines=arms)


def plan_entities(ns: int, geom: scene.PlanGeometry) -> list[dict[str, Any]]:
    white, green, red = _rgba(1, 1, 1), _rgba(0.25, 0.8, 0.35), _rgba(0.9, 0.25, 0.2)
    wps = geom.waypoints_m
    texts = [{"pose": _pose(p + np.array([0.0, 0.0, 0.3])), "billboard": True,
              "font_size": 14.0, "scale_invariant": True, "color": white, "text": label}
             for p, label in zip(wps, geom.labels, strict=True)]
    spheres = [{"pose": _pose(p), "size": {"x": 0.15, "y": 0.15, "z": 0.15}, "color": white}
               for p in wps]
    route = [_line(wps, white, thickness=0.02)] if len(wps) > 1 else []
    fence = [_line(o, green if inc else red, LINE_STRIP, 0.04)
             for o, inc in zip(geom.outlines_m, geom.inclusion, strict=True)]
    return [_entity(ns, "world", "mission", spheres=spheres, lines=route, texts=texts),
            _entity(ns, "world", "fence", lines=fence)]


class McapOut:
    """The mcap Writer with our channels registered on first use."""

    def __init__(self, f: Any) -> None:
        from mcap.writer import Writer

        self.w = Writer(f)
        self.w.start(profile="", library="quad-smc-sitl")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def put(self, topic: str, schema: dict[str, Any], ns: int, msg: dict[str, Any]) -> None:
        cid = self.channels.get(topic)
        if cid is None:
            name = schema["title"]
            sid = self.schemas.get(name)
            if sid is None:
                sid = self.schemas[name] = self.w.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            cid = self.channels[topic] = self.w.register_channel(
                topic=topic, message_encoding="json", schema_id=sid)
        self.w.add_message(cid, log_time=ns, publish_time=ns,
                           data=json.dumps(msg, allow_nan=False).encode())
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def finish(self) -> None:
        self.w.finish()  # type: ignore[no-untyped-call]


def _num(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _records(out: McapOut, flight: scene.Flight, keep: np.ndarray, sysid: int) -> None:
    """Pose, transform and series of the kept records; the path every PATH_EVERY_S."""
    recs = scene.Records(flight.records.ticks[keep], flight.records.t_us[keep],
                         flight.records.rows[keep])
    stamps = flight.stamp_us[keep] * 1000
    pos, quat = scene.pose(recs)
    groups = scene.series(recs)
    frame, base = f"uav{sysid}", f"/uav{sysid}"
    schemas = {g: series_schema(g, names) for g, (names, _) in groups.items()}
    next_path_us = recs.t_us[0] if recs.t_us.size else 0
    yellow = _rgba(0.98, 0.8, 0.15)
    for i in range(recs.ticks.size):
        ns = int(stamps[i])
        ts = _time(ns)
        out.put("/tf", SCHEMAS["foxglove.FrameTransform"], ns, {
            "timestamp": ts, "parent_frame_id": "world", "child_frame_id": frame,
            "translation": _xyz(pos[i]), "rotation": _pose(pos[i], quat[i])["orientation"]})
        out.put(f"{base}/pose", SCHEMAS["foxglove.PoseInFrame"], ns,
                {"timestamp": ts, "frame_id": "world", "pose": _pose(pos[i], quat[i])})
        head = {"timestamp": ts, "tick": int(recs.ticks[i]),
                "sim_time_s": float(recs.t_us[i]) * 1e-6}
        for g, (names, values) in groups.items():
            out.put(f"{base}/{g}", schemas[g], ns,
                    head | {n: _num(v) for n, v in zip(names, values[i], strict=True)})
        if recs.t_us[i] >= next_path_us:
            next_path_us += int(PATH_EVERY_S * 1e6)
            path = pos[:i + 1:max(1, (i + 1) // 2000)]  # at most about 2000 points
            out.put(f"{base}/scene", SCHEMAS["foxglove.SceneUpdate"], ns, {
                "deletions": [], "entities": [_entity(ns, "world", "path", lines=[
                    _line(path, yellow, thickness=0.02)])]})


def _texts(out: McapOut, flight: scene.Flight, sysid: int) -> None:
    """STATUSTEXTs and mode changes (on every tick, not one in N), in time order."""
    recs = flight.records
    lines = [(int(recs.t_us[i]), LOG_INFO, text, "mode")
             for i, text in scene.mode_changes(recs)]
    lines += [(t, SEVERITY_LEVEL[min(max(sev, 0), 7)], text, "statustext")
              for t, sev, text in flight.texts]
    for t_us, level, text, name in sorted(lines, key=lambda line: line[0]):
        ns = (t_us + flight.offset_us) * 1000
        out.put(f"/uav{sysid}/log", SCHEMAS["foxglove.Log"], ns, {
            "timestamp": _time(ns), "level": level, "message": text,
            "name": f"uav{sysid}/{name}", "file": "", "line": 0})


def export(flight: scene.Flight, path: str | Path, plan: scene.PlanGeometry | None = None,
           every: int = DEFAULT_EVERY, sysid: int = 1) -> dict[str, int]:
    """Write ``flight`` to ``path`` (MCAP); returns the messages written per topic."""
    if every < 1:
        raise ValueError(f"--every {every}: must be >= 1")
    keep = flight.records.ticks % every == 0
    if not keep.any():
        raise ValueError("no tick to export")
    ns0 = int(flight.stamp_us[keep][0]) * 1000
    with Path(path).open("wb") as f:
        out = McapOut(f)
        entities = [body_entity(ns0, f"uav{sysid}")]
        if plan is not None:
            entities += plan_entities(ns0, plan)
        out.put(f"/uav{sysid}/scene", SCHEMAS["foxglove.SceneUpdate"], ns0,
                {"deletions": [], "entities": entities})
        _records(out, flight, keep, sysid)
        _texts(out, flight, sysid)
        out.finish()
    return out.counts


def export_file(src: str, dst: str, plan_file: str | None, vehicle: str,
                every: int) -> dict[str, int]:
    """``quad-gcs log export``: a ``.tlog`` or a recording (``.parquet``) to MCAP."""
    from common.frames import DEFAULT_HOME
    from groundstation.telemetry.record import vehicle_arg

    sysid = vehicle_arg(vehicle)
    flight = scene.recording_flight(src, sysid) if src.endswith(".parquet") \
        else scene.tlog_flight(src)
    plan = scene.plan_from_file(plan_file, DEFAULT_HOME) if plan_file else None
    return export(flight, dst, plan, every, flight.sysid)
