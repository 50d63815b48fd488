"""``quad-gcs view [--vehicle N|all] [--web] [--save FILE.rrd]``: the flight in Rerun
(rerun-sdk), live from the Zenoh telemetry.

What it shows, per vehicle ``uavN`` (groundstation.telemetry.scene computes the numbers):

- ``world/uavN/vehicle``: the pose (Transform3D, ENU), with the body's arms and its four
  rotors (rotor 1, the front one, red) under it; ``world/uavN/path`` and ``.../reference``:
  the flown path and the reference, one point per shown tick (the 3-D view keeps every
  point up to the time cursor); ``world/uavN/mission`` the waypoints and their route,
  ``world/uavN/fence`` the fence zones and the GF_MAX_HOR_DIST circle (from the FC's
  ``mission/plan`` queryable, asked again every ``PLAN_POLL_S``);
- ``plots/<group>/uavN``: position error, attitude error, attitude against its reference,
  position against its reference, rotor speeds, sliding surfaces, control effort U1..U4,
  switching parts, saturation (the default layout plots the first, the attitude, the rotor
  speeds, the surfaces and U1..U4; the others are one click away in the streams panel);
- ``log/uavN/mode`` (on each change of mode or armed state) and ``log/uavN/text`` (the
  STATUSTEXTs).

Timelines: ``sim_time`` (the FC's simulated time) and ``tick`` (the FC's control tick). One
tick in ``--every`` is shown (default 5: 100 Hz at a 500 Hz control rate). Where it goes:
``--save FILE.rrd`` writes the recording (no viewer); ``--web`` serves the web viewer the
wheel carries (no internet) on 127.0.0.1 and prints its address; with neither, the native
viewer is started (it needs a display). ``quad-sitl fly --rerun FILE.rrd`` writes the same
recording from the flight's log (:func:`write_tlog`).

It draws the tick samples (``telem/tick``, the FC's default layouts ``both`` and ``tick``); an
FC run with ``--telem-layout streams`` sends none, and is shown only by its texts.

Prints ``READY ...`` once subscribed; stops on SIGINT/SIGTERM, after ``--duration`` s, or
with ``--until-lost`` once every vehicle it saw has gone.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import telemetry as tm
from groundstation.telemetry import scene
from groundstation.telemetry.record import LOST_GRACE_S, say, vehicle_arg

APP_ID = "quad-smc-sitl"
SIM_TIME, TICK = "sim_time", "tick"
DEFAULT_EVERY = 5
FLUSH_S = 0.1
PLAN_POLL_S = 2.0
ARM_COLOR, FRONT_COLOR, ROTOR_COLOR = (200, 200, 200), (230, 60, 50), (60, 140, 230)
PATH_COLOR, REF_COLOR, WAYPOINT_COLOR = (250, 200, 40), (80, 220, 120), (255, 255, 255)
INCLUSION_COLOR, EXCLUSION_COLOR = (60, 200, 90), (230, 60, 50)
ROTOR_RADIUS_M = 0.09
# MAV_SEVERITY -> Rerun's text log levels
LEVELS = ("CRITICAL", "CRITICAL", "CRITICAL", "ERROR", "WARN", "INFO", "INFO", "DEBUG")


def blueprint() -> Any:
    """The 3-D scene left (every point up to the cursor), the plots and the logs right."""
    import rerun as rr
    import rerun.blueprint as rrb

    # Behind and above home, looking at the shipped missions' few metres (orbit to change).
    eye = rrb.EyeControls3D(position=(-3.5, -4.5, 4.0), look_target=(0.5, 0.0, 1.0),
                            eye_up=(0.0, 0.0, 1.0))
    trail = rr.VisibleTimeRange(SIM_TIME, start=rr.TimeRangeBoundary.infinite(),
                                end=rr.TimeRangeBoundary.cursor_relative())
    plots = [rrb.TimeSeriesView(origin=f"plots/{g}", name=g)
             for g in ("position_error_m", "attitude_rad", "rotor_speed_radps",
                       "sliding_surface", "control_effort")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="scene", time_ranges=trail,
                                           eye_controls=eye),
                         rrb.TextLogView(origin="log", name="mode and STATUSTEXT"),
                         row_shares=[3, 1]),
            rrb.Vertical(*plots), column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed", timeline=SIM_TIME, loop_mode="off"),
        collapse_panels=True)


class RerunScene:
    """Writes vehicles' records, texts and plans to one Rerun RecordingStream."""

    def __init__(self, rec: Any) -> None:
        import rerun as rr

        self.rr, self.rec = rr, rec
        self.modes: dict[int, str] = {}  # the last mode text written, per vehicle
        self.drawn: set[int] = set()
        self.plans: dict[int, str] = {}
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.send_blueprint(blueprint())

    def _vehicle(self, sysid: int) -> None:
        """The body, drawn once (static) under the entity whose transform moves it."""
        rr, base = self.rr, f"world/uav{sysid}/vehicle"
        ends = np.array([(dx * scene.ARM_M, dy * scene.ARM_M, 0.0)
                         for dx, dy in scene.ROTOR_DIRECTIONS])
        self.rec.log(f"{base}/arms", rr.LineStrips3D([[ends[0], ends[2]], [ends[1], ends[3]]],
                                                     colors=ARM_COLOR, radii=0.012),
                     static=True)
        self.rec.log(f"{base}/rotors", rr.Ellipsoids3D(
            centers=ends, half_sizes=[(ROTOR_RADIUS_M, ROTOR_RADIUS_M, 0.005)] * 4,
            colors=[FRONT_COLOR, ROTOR_COLOR, ROTOR_COLOR, ROTOR_COLOR],
            labels=["1", "2", "3", "4"], fill_mode="solid"), static=True)
        for group, (names, _) in scene.series(scene.empty_records()).items():
            self.rec.log(f"plots/{group}/uav{sysid}", rr.SeriesLines(names=list(names)),
                         static=True)
        self.rec.log(f"world/uav{sysid}/path", rr.Points3D.from_fields(
            colors=PATH_COLOR, radii=0.02), static=True)
        self.rec.log(f"world/uav{sysid}/reference", rr.Points3D.from_fields(
            colors=REF_COLOR, radii=0.012), static=True)
        self.drawn.add(sysid)

    def plan(self, sysid: int, geom: scene.PlanGeometry, key: str = "",
             announce: bool = True) -> None:
        """Waypoints and fence (static: the newest replaces the last); ``key`` identifies
        the plan, so the same one is not written again; ``announce``: say it on stdout."""
        if self.plans.get(sysid) == key and key:
            return
        self.plans[sysid] = key
        if announce:
                say(f"vehicle {sysid} plan: {len(geom.labels)} waypoints, fence "
                f"{', '.join(geom.outline_names) or 'none'}")
        rr, base = self.rr, f"world/uav{sysid}"
        pts = geom.waypoints_m
        self.rec.log(f"{base}/mission/waypoints", rr.Points3D(
            pts, labels=list(geom.labels), colors=WAYPOINT_COLOR, radii=0.08), static=True)
        self.rec.log(f"{base}/mission/route", rr.LineStrips3D(
            [pts] if len(pts) > 1 else [], colors=WAYPOINT_COLOR, radii=0.01), static=True)
        self.rec.log(f"{base}/fence", rr.LineStrips3D(
            list(geom.outlines_m), labels=list(geom.outline_names), radii=0.03,
            colors=[INCLUSION_COLOR if i else EXCLUSION_COLOR for i in geom.inclusion]),
            static=True)

    def records(self, sysid: int, recs: scene.Records) -> None:
        """One batch of records: pose, path, reference, every series, mode changes."""
        if recs.ticks.size == 0:
            return
        rr, rec = self.rr, self.rec
        if sysid not in self.drawn:
            self._vehicle(sysid)
        idx = [rr.TimeColumn(SIM_TIME, duration=recs.t_us * 1e-6),
               rr.TimeColumn(TICK, sequence=recs.ticks)]
        pos, quat = scene.pose(recs)
        base = f"world/uav{sysid}"
        rec.send_columns(f"{base}/vehicle", indexes=idx, columns=rr.Transform3D.columns(
            translation=pos, quaternion=quat))
        rec.send_columns(f"{base}/path", indexes=idx,
                         columns=rr.Points3D.columns(positions=pos))
        plotted = scene.series(recs)
        rec.send_columns(f"{base}/reference", indexes=idx, columns=rr.Points3D.columns(
            positions=scene.reference_positions(recs)))
        for group, (_, values) in plotted.items():
            rec.send_columns(f"plots/{group}/uav{sysid}", indexes=idx,
                             columns=rr.Scalars.columns(scalars=values))

    def modes_of(self, sysid: int, recs: scene.Records) -> None:
        """The changes of mode or armed state in ``recs`` (every tick, not one in N)."""
        for i, text in scene.mode_changes(recs, self.modes.get(sysid)):
            self._at(int(recs.t_us[i]), int(recs.ticks[i]))
            self.rec.log(f"log/uav{sysid}/mode", self.rr.TextLog(text, level="INFO"))
            self.modes[sysid] = text

    def text(self, sysid: int, t_us: int, tick: int, severity: int, text: str) -> None:
        self._at(t_us, tick)
        self.rec.log(f"log/uav{sysid}/text", self.rr.TextLog(
            text, level=LEVELS[min(max(severity, 0), len(LEVELS) - 1)]))

    def _at(self, t_us: int, tick: int) -> None:
        self.rec.set_time(SIM_TIME, duration=t_us * 1e-6)
        self.rec.set_time(TICK, sequence=tick)


def open_recording(save: str | None, web: bool, web_port: int, grpc_port: int,
                   name: str) -> tuple[Any, str | None]:
    """A RecordingStream writing to ``save`` and/or serving the web viewer; neither: the
    native viewer is spawned. Returns (stream, the web viewer's URL or None)."""
    import rerun as rr

    rec = rr.RecordingStream(APP_ID, recording_id=name)
    sinks: list[Any] = []
    url = None
    if save:
        sinks.append(rr.FileSink(save))
    if web:
        relay = rr.RelayServerSink("127.0.0.1", grpc_port)
        sinks.append(relay)
        rr.serve_web_viewer(bind_ip="127.0.0.1", web_port=web_port, open_browser=False,
                            connect_to=relay.uri)
        from urllib.parse import quote

        url = f"http://127.0.0.1:{web_port}/?url={quote(relay.uri, safe='')}"
    if sinks:
        rec.set_sinks(*sinks)
    else:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise ValueError("no display for the native viewer: use --web (a browser) or "
                             "--save FILE.rrd")
        rec.spawn()
    rec.send_recording_name(name)
    return rec, url


# --- a flight's log -> a recording (quad-sitl fly --rerun) ----------------------------------

def write_tlog(tlog: str | Path, out: str | Path, plan: scene.PlanGeometry | None = None,
               every: int = DEFAULT_EVERY, sysid: int = 1) -> int:
    """The FC log ``tlog`` as a Rerun recording ``out`` (as ``quad-gcs view --save`` would
    have written it live); returns the records written."""
    flight = scene.tlog_flight(tlog)
    keep = flight.records.ticks % every == 0
    recs = scene.Records(flight.records.ticks[keep], flight.records.t_us[keep],
                         flight.records.rows[keep])
    rec, _ = open_recording(str(out), False, 0, 0, Path(tlog).stem)
    try:
        sc = RerunScene(rec)
        if plan is not None:
            sc.plan(sysid, plan, announce=False)
        sc.records(sysid, recs)
        sc.modes_of(sysid, flight.records)
        for t_us, sev, text in flight.texts:
            sc.text(sysid, t_us, flight.tick_at(t_us), sev, text)
    finally:
        rec.flush()
        rec.disconnect()
    return int(recs.ticks.size)


# --- live: the Zenoh subscriber -> the scene ------------------------------------------------

class ViewFeed:
    """Collects from the subscriber's reader thread (ticks, texts, vehicles up or lost);
    ``flush`` writes them to the scene from the caller's thread."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.lock = threading.Lock()
        self.ticks: dict[int, list[tm.Tick]] = {}
        self.mode_ticks: dict[int, list[tm.Tick]] = {}
        self.last_mode: dict[int, Any] = {}
        self.texts: list[tm.Received] = []
        self.alive: dict[int, bool] = {}
        self.lost_at: float | None = None
        self.shown = 0

    def on_tick(self, sysid: int, t: tm.Tick, recv_ns: int) -> None:
        shown = t.tick % self.every == 0
        changed = t.mode is not None and t.mode != self.last_mode.get(sysid)
        if shown or changed:
            with self.lock:
                if shown:
                    self.ticks.setdefault(sysid, []).append(t)
                if changed:  # on any tick: a mode held for less than N ticks shows too
                    self.last_mode[sysid] = t.mode
                    self.mode_ticks.setdefault(sysid, []).append(t)

    def on_sample(self, r: tm.Received) -> None:
        if r.stream == "text":
            with self.lock:
                self.texts.append(r)

    def on_alive(self, sysid: int, up: bool) -> None:
        self.alive[sysid] = up
        say(f"vehicle {sysid} {'up' if up else 'LOST'}")
        if not up and not any(self.alive.values()):
            self.lost_at = time.monotonic()

    def flush(self, sc: RerunScene) -> None:
        with self.lock:
            ticks, self.ticks = self.ticks, {}
            modes, self.mode_ticks = self.mode_ticks, {}
            texts, self.texts = self.texts, []
        for sysid, ts in modes.items():
            sc.modes_of(sysid, scene.rows_from_ticks(ts))
        for sysid, ts in ticks.items():
            good = [t for t in ts if t.attitude is not None and t.position is not None]
            try:
                recs = scene.rows_from_ticks(good)
            except ValueError:  # a body of another length: not this build's schema
                continue
            sc.records(sysid, recs)
            self.shown += int(recs.ticks.size)
        for r in texts:
            v = r.value
            sc.text(r.sysid, v.t_us, v.tick, v.severity, v.text)


def _ask_plans(sub: tm.TelemetrySubscriber, sc: RerunScene, feed: ViewFeed) -> None:
    for sysid, up in list(feed.alive.items()):
        if not up:
            continue
        try:
            doc = sub.query(sysid, tm.PLAN, 1.0).get(sysid)
            if doc is not None:
                sc.plan(sysid, scene.plan_from_doc(doc), json.dumps(doc, sort_keys=True))
        except (ValueError, KeyError, TypeError) as exc:  # an FC that answers otherwise
            say(f"vehicle {sysid}: plan not shown ({exc})")


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--vehicle", default="all", help="sysid or all (default all)")
    ap.add_argument("--save", metavar="FILE.rrd", help="write the recording to FILE.rrd")
    ap.add_argument("--web", action="store_true",
                    help="serve the web viewer (the one inside rerun-sdk) on 127.0.0.1")
    ap.add_argument("--web-port", type=int, default=9090, help="web viewer port (9090)")
    ap.add_argument("--grpc-port", type=int, default=9876,
                    help="port of the Rerun relay the web viewer reads from (9876)")
    ap.add_argument("--every", type=int, default=DEFAULT_EVERY,
                    help=f"show one control tick in N (default {DEFAULT_EVERY})")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    ap.add_argument("--until-lost", action="store_true",
                    help="stop once every vehicle seen has gone (liveliness)")
    tm.add_arguments(ap)


def view(a: argparse.Namespace) -> int:
    if a.every < 1:
        raise ValueError(f"--every {a.every}: must be >= 1")
    settings = tm.settings_from_args(a)
    sysid = vehicle_arg(a.vehicle)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    sys.setswitchinterval(tm.SUBSCRIBER_SWITCH_INTERVAL_S)
    rec, url = open_recording(a.save, a.web, a.web_port, a.grpc_port,
                              time.strftime("flight-%Y%m%d-%H%M%S"))
    sc, feed = RerunScene(rec), ViewFeed(a.every)
    t_end = time.monotonic() + a.duration if a.duration else None
    streams = ["text", "mission_progress"]
    try:
        with tm.TelemetrySubscriber(settings, sysid, feed.on_sample, feed.on_alive, streams,
                                    on_tick=feed.on_tick) as sub:
            say(f"READY viewing={tm.key(sysid or '*', '**')}"
                + (f" file={a.save}" if a.save else "") + (f" web={url}" if url else ""))
            next_plan = 0.0
            while not stop.wait(FLUSH_S):
                feed.flush(sc)
                now = time.monotonic()
                if now >= next_plan:
                    sub.poll_alive(0.3)
                    _ask_plans(sub, sc, feed)
                    next_plan = now + PLAN_POLL_S
                if t_end is not None and now >= t_end:
                    break
                if a.until_lost and feed.lost_at is not None and \
                        now - feed.lost_at >= LOST_GRACE_S:
                    break
            feed.flush(sc)
            counters = sub.counters
    finally:
        rec.flush()
        rec.disconnect()
    print(f"view: {feed.shown} ticks shown (one in {a.every}), received {counters.received}"
          f", lost {counters.lost} tick samples", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quad-gcs view", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    try:
        return view(ap.parse_args(argv))
    except (tm.TelemetryConfigError, ValueError, OSError) as exc:
        print(f"quad-gcs view: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
