"""What a flight viewer shows, as plain arrays: shared by the Rerun view
(groundstation.telemetry.view) and the MCAP export (groundstation.telemetry.mcap_export), so
both draw the same numbers. No viewer library here.

- Per-tick records in the FC log's layout (fc.core.flightlog), from telemetry tick samples
  (:func:`rows_from_ticks`) or from a ``.tlog`` (groundstation.telemetry.report);
- the pose of each record (ENU position, quaternion of the Euler ZYX attitude),
  :func:`series` (the named time series: position error, attitude and its reference,
  rotor speeds, sliding surfaces, control effort) and :func:`mode_changes`;
- :class:`PlanGeometry`: the mission's waypoints and the fence in ENU metres about home,
  from the FC's ``mission/plan`` answer (:func:`plan_from_doc`) or a mission file.

Frames: world ENU (x east, y north, z up), body FLU; rotor i at the arm's end as the mixer
places it (fc.core.mixer: U2 = b (w4^2 - w2^2), U3 = b (w3^2 - w1^2)): 1 front (+x), 2 right
(-y), 3 back (-x), 4 left (+y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from common import telemetry as tm
from common.airframe import QuadParams
from common.frames import Home
from common.mavlink.modes import mode_name
from common.state_layout import X_EULER, X_POS
from fc.core import flightlog
from fc.core.control import AX_PHI, AX_PSI, AX_X, AX_Z, R_POS_ENU, R_YAW
from fc.core.geofence import local_zones
from fc.core.mission_nav import nav_items
from missions.model import Fence, FenceCircle, FencePolygon, MissionItem

FloatArray = npt.NDArray[np.float64]
AXES = ("roll", "pitch", "yaw", "x", "y", "z")  # the controller's axis order (err, surf)
ARM_M = QuadParams().arm_m
ROTOR_DIRECTIONS = ((1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 1.0))  # body x, y of 1..4
CIRCLE_POINTS = 48


@dataclass(frozen=True)
class Records:
    """Per-tick records of one vehicle: FC tick (1-based), sim time (us), rows in
    fc.core.flightlog layout (NaN where a stream was decimated away)."""

    ticks: npt.NDArray[np.int64]
    t_us: npt.NDArray[np.int64]
    rows: FloatArray


# Where each telemetry stream's fields go in a log row (after its header): (stream, [(log
# block, first field of the stream's body)]). smc_terms carries the equivalent parts first,
# which the log has not; rotor_cmd the speeds before the clip first.
_TICK_BLOCKS: tuple[tuple[str, tuple[tuple[str, int, int], ...]], ...] = (
    ("attitude", (("x", 0, 3), ("x", 6, 3))),  # (block, offset in block, width) ...
    ("position", (("x", 3, 3), ("x", 9, 3))),
    ("reference", (("ref", 0, 12),)),
    ("smc_error", (("err", 0, 6),)),
    ("smc_surface", (("surf", 0, 6),)),
    ("smc_terms", (("usw", 0, 6), ("u", 0, 4), ("angles_d", 0, 2), ("sat", 0, 1))),
    ("rotor_cmd", (("omega", 0, 4),)),
    ("mode", (("armed", 0, 1), ("main_mode", 0, 1), ("sub_mode", 0, 1))),
)
_BODY_SKIP = {"smc_terms": 6, "rotor_cmd": 4}  # leading fields the log does not keep


def rows_from_ticks(ticks: list[tm.Tick]) -> Records:
    """Tick samples (common.telemetry.Tick) -> records in log layout; a stream a sample
    lacks (decimated) leaves NaN in its blocks."""
    n = len(ticks)
    rows = np.full((n, flightlog.WIDTH), np.nan)
    for stream, blocks in _TICK_BLOCKS:
        have = [i for i, t in enumerate(ticks) if getattr(t, stream) is not None]
        if not have:
            continue
        body = np.array([getattr(ticks[i], stream) for i in have], dtype=np.float64)
        src = _BODY_SKIP.get(stream, 0)
        for block, offset, width in blocks:
            start = flightlog.OFFSETS[block].start + offset
            rows[np.asarray(have)[:, None], np.arange(start, start + width)] = \
                body[:, src:src + width]
            src += width
    return Records(np.array([t.tick for t in ticks], dtype=np.int64),
                   np.array([t.t_us for t in ticks], dtype=np.int64), rows)


def quaternions_xyzw(euler_rad: FloatArray) -> FloatArray:
    """(n, 3) Euler ZYX roll, pitch, yaw (rad) -> (n, 4) unit quaternions x, y, z, w of the
    body -> world rotation (common.frames.euler_to_quat, vectorised; w >= 0)."""
    half = 0.5 * euler_rad
    cr, cp, cy = np.cos(half).T
    sr, sp, sy = np.sin(half).T
    q = np.stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                  cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy], axis=1)
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    return q


def pose(rec: Records) -> tuple[FloatArray, FloatArray]:
    """(positions (n, 3) m ENU, quaternions (n, 4) xyzw) of the vehicle at each record."""
    c = flightlog.columns(rec.rows)
    x_block = c["x"]
    return np.ascontiguousarray(x_block[:, X_POS]), quaternions_xyzw(x_block[:, X_EULER])


def empty_records() -> Records:
    return Records(np.zeros(0, np.int64), np.zeros(0, np.int64),
                   np.zeros((0, flightlog.WIDTH)))


def reference_positions(rec: Records) -> FloatArray:
    """(n, 3) m ENU: the position reference of each record."""
    return np.ascontiguousarray(flightlog.columns(rec.rows)["ref"][:, R_POS_ENU])


def series(rec: Records) -> dict[str, tuple[tuple[str, ...], FloatArray]]:
    """The plotted time series: {group: (series names, (n, k) values)}; units in the
    group's name."""
    c = flightlog.columns(rec.rows)
    err, ref = c["err"], c["ref"]
    attitude = np.hstack([c["x"][:, X_EULER], c["angles_d"], ref[:, R_YAW:R_YAW + 1]])
    return {
        "position_error_m": (("x", "y", "z"), err[:, AX_X:AX_Z + 1]),
        "attitude_error_rad": (("roll", "pitch", "yaw"), err[:, AX_PHI:AX_PSI + 1]),
        "attitude_rad": (("roll", "pitch", "yaw", "roll_ref", "pitch_ref", "yaw_ref"),
                         attitude),
        "position_m": (("x", "y", "z", "x_ref", "y_ref", "z_ref"),
                       np.hstack([c["x"][:, X_POS], ref[:, R_POS_ENU]])),
        "rotor_speed_radps": (("1", "2", "3", "4"), c["omega"]),
        "sliding_surface": (AXES, c["surf"]),
        "control_effort": (("U1_N", "U2_Nm", "U3_Nm", "U4_Nm"), c["u"]),
        "switching_part": (AXES[:3] + ("ux", "uy", "uz"), c["usw"]),
        "saturated": (("saturated",), c["sat"]),
    }


def mode_text(armed: float, main_mode: float, sub_mode: float) -> str:
    return f"{mode_name((int(main_mode), int(sub_mode)))} {'armed' if armed > 0.5 else 'disarmed'}"


def mode_changes(rec: Records, last: str | None = None) -> list[tuple[int, str]]:
    """(record index, "MODE armed|disarmed") where the mode or the armed state changes;
    ``last``: the text before the first record (None: the first record counts as one)."""
    c = flightlog.columns(rec.rows)
    out = []
    for i, (armed, main, sub) in enumerate(np.hstack([c["armed"], c["main_mode"],
                                                      c["sub_mode"]])):
        if math.isnan(armed) or math.isnan(main):
            continue
        text = mode_text(armed, main, sub)
        if text != last:
            out.append((i, text))
            last = text
    return out


# --- a flight's log ----------------------------------------------------------------------

@dataclass(frozen=True)
class Flight:
    """A flight's per-tick records, the wall-clock stamp of each (us; a tlog's own record
    stamps, epoch us by the tlog convention, read and not assumed) and its STATUSTEXTs as
    (sim time us, MAV_SEVERITY, text)."""

    records: Records
    stamp_us: npt.NDArray[np.int64]
    texts: tuple[tuple[int, int, str], ...]
    sysid: int = 1

    @property
    def offset_us(self) -> int:
        """Stamp less sim time (of the first record): a sim time's wall-clock stamp."""
        return int(self.stamp_us[0] - self.records.t_us[0]) if self.stamp_us.size else 0

    def tick_at(self, t_us: int) -> int:
        """The tick of the last record at or before sim time ``t_us`` (the first if none)."""
        i = int(np.searchsorted(self.records.t_us, t_us, side="right")) - 1
        return int(self.records.ticks[max(i, 0)]) if self.records.ticks.size else 0


def tlog_flight(path: str | Path) -> Flight:
    """Read a ``.tlog`` of the FC. A STATUSTEXT's sim time is its tlog stamp less the
    offset between the stamps and the sim time of the records (zero for an old log)."""
    from common.mavlink.tlog import read_tlog

    t_us: list[int] = []
    stamps: list[int] = []
    rows: list[list[float]] = []
    raw_texts: list[tuple[int, int, str]] = []
    sysid = 1
    for stamp, msg in read_tlog(path, flightlog.TLOG_TYPES):
        kind = msg.get_type()
        if kind == "DEBUG_FLOAT_ARRAY" and msg.name == flightlog.RECORD_NAME:
            sysid = msg.get_srcSystem()
            t_us.append(int(msg.time_usec))
            stamps.append(stamp)
            rows.append(list(msg.data[:flightlog.WIDTH]))
        elif kind == "STATUSTEXT":
            raw_texts.append((stamp, int(msg.severity), str(msg.text)))
    if not rows:
        raise ValueError(f"{path}: no controller records ({flightlog.RECORD_NAME}) in this log")
    offset = stamps[0] - t_us[0]
    n = len(rows)
    recs = Records(np.arange(1, n + 1, dtype=np.int64), np.array(t_us, dtype=np.int64),
                   np.array(rows, dtype=np.float64))
    return Flight(recs, np.array(stamps, dtype=np.int64),
                      tuple((s - offset, sev, text) for s, sev, text in raw_texts), sysid)


def recording_flight(path: str | Path, sysid: int | None = None) -> Flight:
    """One vehicle's flight from a Zenoh recording (``quad-gcs record``, Parquet): the
    ticks every per-tick stream arrived for (groundstation.telemetry.report.tick_rows),
    stamped publish wall time of the first plus sim time since (so the spacing is the
    simulated one, as in the FC's tlog), and its STATUSTEXTs. ``sysid`` None: the only
    vehicle in it (ValueError if there are several)."""
    from groundstation.telemetry import report

    df = report.read_recording(path)
    ids = sorted(int(v) for v in df.sysid.unique())
    if sysid is None:
        if len(ids) != 1:
            raise ValueError(f"{path}: vehicles {ids}: say which with --vehicle")
        sysid = ids[0]
    if sysid not in ids:
        raise ValueError(f"{path}: no vehicle {sysid} (has {ids})")
    tr = report.tick_rows(df, sysid)
    if tr.ticks.size == 0:
        raise ValueError(f"{path}: vehicle {sysid} has no tick with every per-tick stream")
    att = df[(df.sysid == sysid) & (df.stream == "attitude")].drop_duplicates("tick")
    first = att.set_index("tick").loc[int(tr.ticks[0])]
    offset = int(first.pub_ns) // 1000 - int(first.t_us)
    txt = df[(df.sysid == sysid) & (df.stream == "text")].sort_values("t_us")
    texts = tuple((int(r["t_us"]), int(r["text.severity"]), str(r["text.text"]))
                  for _, r in txt.iterrows())
    return Flight(Records(tr.ticks, tr.t_us, tr.rows), tr.t_us + offset, texts, sysid)


# --- the mission and the fence ------------------------------------------------------------

@dataclass(frozen=True)
class PlanGeometry:
    """The mission and fence in ENU metres about home: waypoints (n, 3) with a label each,
    fence zones as closed outlines (m, 3) at ground level with their names and kind, and
    the GF_MAX_HOR_DIST circle about home when set."""

    waypoints_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    labels: tuple[str, ...] = ()
    outlines_m: tuple[FloatArray, ...] = ()
    outline_names: tuple[str, ...] = ()
    inclusion: tuple[bool, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.labels and not self.outlines_m


def _circle(cx: float, cy: float, r: float) -> FloatArray:
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS + 1)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros_like(a)], axis=1)


def plan_geometry(mission: tuple[MissionItem, ...], fence: Fence, home: Home,
                  max_hor_m: float = 0.0) -> PlanGeometry:
    """Waypoints (positions of the mission's navigation items; an item without a horizontal
    position, a takeoff say, at the previous one's) and the fence outlines."""
    pts, labels = [], []
    xy = (0.0, 0.0)
    for item in nav_items(mission, home):
        e, n, u = item.pos_enu_m
        if math.isnan(u):
            continue
        if not (math.isnan(e) or math.isnan(n)):
            xy = (e, n)
        pts.append((xy[0], xy[1], u))
        labels.append(f"{item.seq}")
    outlines, names, incl = [], [], []
    for z in local_zones(fence, home):
        if z.vertices_m:
            v = np.array([*z.vertices_m, z.vertices_m[0]], dtype=np.float64)
            outlines.append(np.hstack([v, np.zeros((len(v), 1))]))
        else:
            outlines.append(_circle(*z.center_m, z.radius_m))
        names.append(z.name)
        incl.append(z.inclusion)
    if max_hor_m > 0:
        outlines.append(_circle(0.0, 0.0, max_hor_m))
        names.append("GF_MAX_HOR_DIST")
        incl.append(True)
    return PlanGeometry(np.array(pts, dtype=np.float64).reshape(-1, 3), tuple(labels),
                        tuple(outlines), tuple(names), tuple(incl))


def _item(d: dict[str, Any]) -> MissionItem:
    kw: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in d.items()}
    return MissionItem(**kw)


def plan_from_doc(doc: dict[str, Any]) -> PlanGeometry:
    """The FC's ``mission/plan`` answer (fc.telemetry: home, mission and fence as stored,
    GF_MAX_HOR_DIST) -> geometry."""
    f = doc.get("fence") or {}
    fence = Fence(
        tuple(FencePolygon(p["inclusion"], tuple(tuple(v) for v in p["vertices"]))
              for p in f.get("polygons", ())),
        tuple(FenceCircle(c["inclusion"], tuple(c["center"]), c["radius_m"])
              for c in f.get("circles", ())))
    home = Home(*doc["home"])
    return plan_geometry(tuple(_item(d) for d in doc.get("mission", ())), fence, home,
                         float(doc.get("gf_max_hor_m") or 0.0))


def plan_from_file(path: str, home: Home) -> PlanGeometry:
    """A mission file's mission and (``.plan``) fence about ``home`` (the FC's, not the
    file's planned home: the FC flies about its own)."""
    from missions import read_mission_file, read_plan_fence

    mission, _ = read_mission_file(path)
    fence = read_plan_fence(path)[0] if path.endswith(".plan") else Fence()
    return plan_geometry(mission, fence, home)
