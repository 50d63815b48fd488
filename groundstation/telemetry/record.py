"""``quad-gcs record FILE`` / ``python -m groundstation.telemetry.record FILE``: every
telemetry sample of every vehicle (or one) on the Zenoh network, written to a Parquet file
(pyarrow).

One row per sample, long format: ``sysid``, ``stream``, ``recv_ns`` (arrival, time.time_ns),
``tick``, ``t_us``, ``pub_ns`` (from the sample), ``seq`` (of the tick sample a per-tick
stream came in, null otherwise: a gap is a lost sample), then the fields of every schema as
``<stream>.<field>`` columns (null in the rows of other streams), ``frame`` (bytes of a raw
MAVLink frame). In pandas: ``df = pandas.read_parquet(FILE); df[df.stream == "attitude"]``.
Rows are written in row groups every ``FLUSH_S``, so a killed recorder loses at most that.

Prints ``READY subscribed=...`` once subscribed; stops on SIGINT/SIGTERM, after
``--duration`` s, or with ``--until-lost`` once every vehicle it saw has gone.
"""

from __future__ import annotations

import argparse
import faulthandler
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common import telemetry as tm
from common.clock import prepare_realtime, rt_priority_problem

FLUSH_S = 0.5
_SAY = threading.Lock()


def say(line: str) -> None:
    """One whole line to stdout (zenoh threads and the main thread both report)."""
    with _SAY:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()
LOST_GRACE_S = 0.3  # after the last vehicle went: samples still in flight
NO_VEHICLE_NOTE_S = 5.0  # says so, with its links, while no vehicle has been seen


def _arrow_type(pa: Any, t: type) -> Any:
    return {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}[t]


def arrow_schema() -> Any:
    import pyarrow as pa

    cols = [pa.field("sysid", pa.int32()), pa.field("stream", pa.string()),
            pa.field("recv_ns", pa.int64()), pa.field("tick", pa.int64()),
            pa.field("t_us", pa.int64()), pa.field("pub_ns", pa.int64()),
            pa.field("seq", pa.int64())]
    for name in tm.STREAMS:
        for fname, ftype in tm.schema_types(name)[3:]:
            cols.append(pa.field(f"{name}.{fname}", _arrow_type(pa, ftype)))
    cols.append(pa.field("frame", pa.binary()))
    return pa.schema(cols)


class Recorder:
    """Collects samples from the subscriber's reader thread; ``flush`` writes them from the
    caller's. Tick samples are kept whole until the flush, then turned into the per-stream
    rows column by column (one row group per flush)."""

    def __init__(self, path: Path) -> None:
        import pyarrow.parquet as pq

        self.schema = arrow_schema()
        self.path = path
        self.writer = pq.ParquetWriter(str(path), self.schema, compression="zstd")
        self.pending: list[tm.Received] = []
        self.pending_ticks: list[tuple[int, int, tm.Tick]] = []
        self.lock = threading.Lock()
        self.rows = 0
        self.bad_ticks = 0  # a stream body of the wrong length (not this build's schema)
        self.alive: dict[int, bool] = {}
        self.lost_at: float | None = None

    def on_sample(self, r: tm.Received) -> None:
        with self.lock:
            self.pending.append(r)

    def on_tick(self, sysid: int, t: tm.Tick, recv_ns: int) -> None:
        with self.lock:
            self.pending_ticks.append((sysid, recv_ns, t))

    def on_alive(self, sysid: int, up: bool) -> None:
        self.alive[sysid] = up
        say(f"vehicle {sysid} {'up' if up else 'LOST'}")
        if not up and not any(self.alive.values()):
            self.lost_at = time.monotonic()

    def _batch(self, cols: dict[str, Any], n: int) -> Any:
        import pyarrow as pa

        arrays = [pa.array(cols[f.name], f.type) if f.name in cols else pa.nulls(n, f.type)
                  for f in self.schema]
        return pa.RecordBatch.from_arrays(arrays, schema=self.schema)

    def _tick_batches(self, ticks: list[tuple[int, int, tm.Tick]]) -> list[Any]:
        out = []
        for stream in tm.TICK_STREAMS:
            fields = [f for f, _ in tm.schema_types(stream)[3:]]
            k = len(fields)
            rows = [(sysid, recv, t, body) for sysid, recv, t in ticks
                    if (body := getattr(t, stream)) is not None]
            good = [r for r in rows if len(r[3]) == k]
            self.bad_ticks += len(rows) - len(good)
            if not good:
                continue
            n = len(good)
            cols: dict[str, Any] = {
                "sysid": [r[0] for r in good], "stream": [stream] * n,
                "recv_ns": [r[1] for r in good], "tick": [r[2].tick for r in good],
                "t_us": [r[2].t_us for r in good], "pub_ns": [r[2].pub_ns for r in good],
                "seq": [r[2].seq for r in good]}
            for fname, col in zip(fields, zip(*(r[3] for r in good), strict=True),
                                  strict=True):
                cols[f"{stream}.{fname}"] = col
            out.append(self._batch(cols, n))
        return out

    def flush(self) -> None:
        import pyarrow as pa

        with self.lock:
            batch, self.pending = self.pending, []
            ticks, self.pending_ticks = self.pending_ticks, []
        batches = self._tick_batches(ticks) if ticks else []
        by_stream: dict[str, list[tm.Received]] = {}
        for r in batch:
            by_stream.setdefault(r.stream, []).append(r)
        for stream, rs in by_stream.items():
            n = len(rs)
            cols: dict[str, Any] = {
                "sysid": [r.sysid for r in rs], "stream": [stream] * n,
                "recv_ns": [r.recv_ns for r in rs], "seq": [r.seq or None for r in rs]}
            if stream == "mavlink_out":
                cols["frame"] = [r.value for r in rs]
            else:
                for fname, _ in tm.schema_types(stream):
                    col = fname if fname in ("tick", "t_us", "pub_ns") else f"{stream}.{fname}"
                    cols[col] = [getattr(r.value, fname) for r in rs]
            batches.append(self._batch(cols, n))
        if not batches:
            return
        table = pa.Table.from_batches(batches, schema=self.schema)
        self.writer.write_table(table, row_group_size=max(1, table.num_rows))
        self.rows += table.num_rows

    def close(self) -> None:
        self.flush()
        self.writer.close()


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("file", help="Parquet file to write")
    ap.add_argument("--vehicle", default="all", help="sysid or all (default all)")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    ap.add_argument("--until-lost", action="store_true",
                    help="stop once every vehicle seen has gone (liveliness)")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="SCHED_FIFO priority 1..99 for the receiving threads (zenoh's and "
                         "the reader that stamps arrivals; the writing stays at normal "
                         "priority); 0 = normal scheduling")
    tm.add_arguments(ap)


def vehicle_arg(text: str) -> int | None:
    if text == "all":
        return None
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise ValueError(f"--vehicle {text!r}: a sysid 1..255 or all")
    return int(text)


def record(a: argparse.Namespace) -> int:
    why = rt_priority_problem(a.rt_priority)
    if why is not None:
        raise ValueError(why)
    settings = tm.settings_from_args(a)
    sysid = vehicle_arg(a.vehicle)
    stop = threading.Event()
    # The reader thread stamps arrival times: it must get the GIL back soon while the main
    # thread builds Arrow batches, not after CPython's default switch interval (5 ms).
    sys.setswitchinterval(tm.SUBSCRIBER_SWITCH_INTERVAL_S)

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    faulthandler.register(signal.SIGUSR1)  # kill -USR1 PID: every thread's stack to stderr
    rec = Recorder(Path(a.file))
    t_end = time.monotonic() + a.duration if a.duration else None
    try:
        with tm.TelemetrySubscriber(settings, sysid, rec.on_sample, rec.on_alive,
                                    on_tick=rec.on_tick) as sub:
            # Start-up objects (pyarrow, pandas, zenoh) out of the collector's sight: a full
            # collection over them stalls the reader thread (common.clock).
            # --rt-priority: the receiving threads above ordinary work (arrival times are
            # scheduling on a busy machine), the writer not, so it never delays anyone.
            print(f"record: {prepare_realtime(0, others=a.rt_priority)}", file=sys.stderr,
                  flush=True)
            say(f"READY subscribed={tm.key(sysid or '*', '**')} file={a.file}")
            next_note = time.monotonic() + NO_VEHICLE_NOTE_S
            while not stop.wait(FLUSH_S):
                rec.flush()
                sub.poll_alive(0.5)
                now = time.monotonic()
                if not rec.alive and now >= next_note:
                    next_note = now + NO_VEHICLE_NOTE_S
                    say(f"waiting: no vehicle seen yet; {sub.links()}")
                if t_end is not None and now >= t_end:
                    break
                if a.until_lost and rec.lost_at is not None and \
                        now - rec.lost_at >= LOST_GRACE_S:
                    break
            counters = sub.counters
    finally:
        rec.close()
    lost = ", ".join(f"vehicle {k} {v}" for k, v in sorted(counters.lost_per_vehicle.items()))
    print(f"record: {rec.rows} samples written to {a.file} (received {counters.received}, "
          f"lost {counters.lost} tick samples (seq gaps{': ' + lost if lost else ''}), "
          f"unknown schema {counters.unknown + rec.bad_ticks}, callback errors "
          f"{counters.errors})", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quad-gcs record", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    a = ap.parse_args(argv)
    try:
        return record(a)
    except (tm.TelemetryConfigError, ValueError, OSError) as exc:
        print(f"quad-gcs record: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
