"""Telemetry observers of the FC process: the Zenoh fan-out (docs/architecture.md section 10).

``observers`` builds the observers the
options ask for (fc.process.Observer protocol). With ``--telemetry off`` (the default) there
are none and no session is opened.

Off the control path: ``on_tick``, ``on_text`` and ``on_mavlink_out`` copy what they need
into a bounded queue with ``put_nowait`` and return; when the queue is full the item is
dropped and counted (``drops`` in the status queryable). A background thread encodes and
publishes (CongestionControl.DROP, so a stalled subscriber fills a zenoh queue that drops
rather than blocking that thread for long). Rates: every per-tick stream at the control
rate, or one tick in N with ``--telem-decimate NAME=N,...`` (command line, read at start).
Layout (``--telem-layout``): every stream due on a tick goes out in one sample on
``uav/<sysid>/telem/tick`` (common.telemetry.Tick, with a seq that shows losses): one
encode and one put per tick instead of eight, which is what lets the fan-out keep up at
the control rate (bench/RESULTS.md); ``streams`` puts one key per stream (docs/architecture.md
section 10's ``uav/<sysid>/telem/attitude`` ...); ``both`` (the default) sends the tick sample every
tick and the per-stream keys one tick in ``--telem-stream-decimate`` (for plain Zenoh clients; our
subscribers take the tick sample and skip the per-stream copies).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import queue
import sys
import threading
import time
from typing import Any

from common.state_layout import N_ROTORS, X_EULER, X_EULER_RATE, X_POS, X_VEL

TICK, FRAME, TEXT, STOP = 0, 1, 2, 3
CLOSE_TIMEOUT_S = 3.0
# The publisher thread runs Python code between puts; when a real-time control loop wakes
# it must get the GIL back soon, not after CPython's default 5 ms switch interval.
SWITCH_INTERVAL_S = 0.0005


def observers(args: argparse.Namespace, proc: Any) -> list[Any]:
    if args.telemetry == "off":
        return []
    return [ZenohTelemetry(args, proc)]


def _signed_sqrt(v: float) -> float:
    return math.copysign(math.sqrt(abs(v)), v)


class ZenohTelemetry:
    """The FC's Zenoh publisher: a bounded queue fed by the control loop, drained by a thread."""

    def __init__(self, a: argparse.Namespace, proc: Any) -> None:
        from common import telemetry as tm  # zenoh only when asked for

        self.tm = tm
        settings = tm.settings_from_args(a)
        decim = {name: 1 for name in tm.TICK_STREAMS}
        decim.update(tm.parse_decimation(a.telem_decimate))
        if a.telem_queue < 1:
            raise tm.TelemetryConfigError(f"--telem-queue {a.telem_queue}: must be >= 1")
        self.stream_every = int(getattr(a, "telem_stream_decimate", 1))
        if self.stream_every < 1:
            raise tm.TelemetryConfigError(f"--telem-stream-decimate {self.stream_every}: "
                                          "must be >= 1")
        self.decimation = decim
        self._decims = tuple(sorted({d for d in decim.values() if d > 0}))
        self._every_tick = 1 in self._decims
        self.proc = proc
        self.sysid = int(proc.sysid)
        self.q: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=a.telem_queue)
        self.drops = {"tick": 0, "frame": 0, "text": 0}
        self.published: dict[str, int] = dict.fromkeys((*tm.STREAMS, tm.TICK.name), 0)
        self.put_errors = 0
        self.last: tuple[Any, ...] | None = None
        self.progress: bytes | None = None
        self.layout = a.telem_layout
        self.seq = 0  # tick samples published (the Tick schema's seq)
        self._mission = (-1, -1)
        self.pub = tm.VehiclePublisher(settings, self.sysid, express=a.telem_express)
        self.pub.answer("status", self._status)
        self.pub.answer("gains", self._gains)
        self.pub.answer(tm.STREAMS["mission_progress"].suffix, self._progress)
        self.pub.answer(tm.PLAN, self._plan)
        self._closed = False
        if getattr(a, "realtime", False):
            # Lockstep keeps CPython's default: there the publisher is busy, and a loop made to
            # hand it the GIL every 0.5 ms ran slower (bench/RESULTS.md, Zenoh telemetry).
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.thread = threading.Thread(target=self._run, name="zenoh-telemetry", daemon=True)
        self.thread.start()

    # --- the control loop's side: copy, enqueue, return --------------------------------------
    def on_tick(self, proc: Any) -> None:
        tick = proc.ticks
        mission = proc.services.mission
        mstate = (mission.current_seq, len(proc.store.get()))
        due = self._every_tick or any(tick % d == 0 for d in self._decims)
        if not due and mstate == self._mission:
            return
        f = proc.flight
        item = (TICK, tick, proc.state_t_us, f.armed, f.mode, f.x.copy(), f.ref.copy(),
                f.out.copy(), mstate if mstate != self._mission else None, due)
        self._mission = mstate
        try:
            self.q.put_nowait(item)
        except queue.Full:
            self.drops["tick"] += 1

    def on_text(self, severity: int, text: str) -> None:
        try:
            self.q.put_nowait((TEXT, self.proc.ticks, self.proc.state_t_us, severity, text))
        except queue.Full:
            self.drops["text"] += 1

    def on_mavlink_out(self, buf: bytes) -> None:
        try:
            self.q.put_nowait((FRAME, buf))
        except queue.Full:
            self.drops["frame"] += 1

    def close(self) -> None:
        """Publish what is queued (bounded wait), then close the session."""
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        try:
            self.q.put((STOP,), timeout=CLOSE_TIMEOUT_S)
        except queue.Full:
            pass
        self.thread.join(max(0.0, deadline - time.monotonic()))
        d = self.drops
        print(f"fc: telemetry published {sum(self.published.values())} samples, dropped "
              f"{d['tick']} ticks {d['frame']} frames {d['text']} texts before publishing, "
              f"{self.put_errors} put errors", file=sys.stderr, flush=True)
        self.pub.close()

    # --- the publisher thread ----------------------------------------------------------------
    def _run(self) -> None:
        get = self.q.get
        while True:
            item = get()
            kind = item[0]
            try:
                if kind == TICK:
                    self._publish_tick(item)
                elif kind == FRAME:
                    self._put("mavlink_out", item[1])
                elif kind == TEXT:
                    _, tick, t_us, sev, text = item
                    self._put("text", self.tm.encode((tick, t_us, time.time_ns(), sev, text)))
                else:
                    return
            except Exception as exc:  # noqa: BLE001 (telemetry never takes the FC down)
                self.put_errors += 1
                if self.put_errors <= 3:
                    print(f"fc: telemetry error {exc!r}", file=sys.stderr, flush=True)

    def _put(self, stream: str, payload: bytes) -> None:
        self.pub.put(stream, payload)
        self.published[stream] += 1

    def _publish_tick(self, item: tuple[Any, ...]) -> None:
        from fc.core.control import C_B, C_D, N_AXES, O_ERR, O_OMEGA, O_SAT, O_SURF, O_U, O_UEQ

        _, tick, t_us, armed, mode, x, ref, out, mstate, due = item
        self.last = (tick, t_us, armed, mode)
        enc = self.tm.encode
        pub_ns = time.time_ns()
        head = [tick, t_us, pub_ns]
        if mstate is not None:
            self.progress = enc((*head, mstate[0], mstate[1]))
            self._put("mission_progress", self.progress)
        if not due:
            return
        d = self.decimation
        xs = x.tolist()
        o = out.tolist()
        body: dict[str, Any] = {}
        for name in self.tm.TICK_STREAMS:
            n = d[name]
            if n > 0 and tick % n == 0:
                body[name] = None
        if "attitude" in body:
            body["attitude"] = xs[X_EULER] + xs[X_EULER_RATE]
        if "position" in body:
            body["position"] = xs[X_POS] + xs[X_VEL]
        if "reference" in body:
            body["reference"] = ref.tolist()
        if "smc_error" in body:
            body["smc_error"] = o[O_ERR:O_ERR + N_AXES]
        if "smc_surface" in body:
            body["smc_surface"] = o[O_SURF:O_SURF + N_AXES]
        if "smc_terms" in body:
            # u_eq (6), u_sw (6), U1..U4, phi_d, theta_d, saturation
            body["smc_terms"] = o[O_UEQ:O_SAT + 1]
        if "rotor_cmd" in body:
            cfg = self.proc.flight.cfg
            b, dd = float(cfg[C_B]), float(cfg[C_D])
            u1, u2, u3, u4 = o[O_U:O_U + 4]
            base, roll, pitch, yaw = u1 / (4 * b), u2 / (2 * b), u3 / (2 * b), u4 / (4 * dd)
            body["rotor_cmd"] = [_signed_sqrt(base - pitch + yaw), _signed_sqrt(base - roll - yaw),
                                 _signed_sqrt(base + pitch + yaw), _signed_sqrt(base + roll - yaw),
                                 *o[O_OMEGA:O_OMEGA + N_ROTORS]]
        if "mode" in body:
            main_mode, sub_mode = mode
            body["mode"] = [bool(armed), int(main_mode), int(sub_mode)]
        if not body:
            return
        if self.layout != "streams":
            self.seq += 1
            self._put(self.tm.TICK.name, enc([*head, self.seq,
                                              *(body.get(n) for n in self.tm.TICK_STREAMS)]))
        if self.layout == "streams" or (self.layout == "both"
                                        and tick % self.stream_every == 0):
            for name, values in body.items():
                self._put(name, enc(head + values))

    # --- queryables (zenoh threads: read only) -------------------------------------------------
    def _status(self) -> tuple[bytes, str]:
        last = self.last
        doc: dict[str, Any] = {
               "sysid": self.sysid, "tick": None, "t_us": None, "armed": None, "mode": None,
               "drops": dict(self.drops), "published": dict(self.published),
               "put_errors": self.put_errors, "queue": self.q.qsize(),
               "layout": self.layout, "tick_seq": self.seq,
               "stream_decimate": self.stream_every,
               "queue_max": self.q.maxsize, "decimation": self.decimation,
               "mission": {"current_seq": self._mission[0], "count": self._mission[1]}}
        link_status = getattr(self.proc, "link_status", None)
        if link_status is not None:
            doc["links"] = link_status()
        if last is not None:
            tick, t_us, armed, mode = last
            doc.update(tick=tick, t_us=t_us, armed=bool(armed), mode=list(mode))
        return json.dumps(doc).encode(), self.tm.JSON_ENCODING

    def _gains(self) -> tuple[bytes, str]:
        return json.dumps(self.proc.registry.values()).encode(), self.tm.JSON_ENCODING

    def _plan(self) -> tuple[bytes, str]:
        """Home, mission, fence and the GF_MAX_* limits as stored (WGS84; NaN as null): what
        a viewer draws the flight against (groundstation.telemetry.scene)."""
        store, reg = self.proc.store, self.proc.registry
        doc = {"home": list(self.proc.flight.home),
               "mission": [dataclasses.asdict(i) for i in store.get()],
               "fence": dataclasses.asdict(store.fence.get()),
               "gf_max_hor_m": reg.get("GF_MAX_HOR_DIST"),
               "gf_max_ver_m": reg.get("GF_MAX_VER_DIST")}
        return self.tm.encode_json(doc), self.tm.JSON_ENCODING

    def _progress(self) -> tuple[bytes, str]:
        if self.progress is None:
            raise LookupError("no mission progress published yet")
        return self.progress, self.tm.STREAMS["mission_progress"].encoding
