"""``quad-gcs log list|download|erase``: the vehicle's on-board logs over MAVLink's log protocol.

The client side of the microservice the FC serves (fc.vehicle.services.log, PX4's and
ArduPilot's): LOG_REQUEST_LIST -> LOG_ENTRY; LOG_REQUEST_DATA -> LOG_DATA (90-byte chunks);
LOG_REQUEST_END; LOG_ERASE. A download asks for the whole log at once (offset 0, count
0xFFFFFFFF, as MAVProxy and QGC do), keeps every chunk by its offset, and whenever the data
stops for IDLE_S re-requests the missing ranges (MAX_GAP_REQUESTS at a time, as MAVProxy),
until every byte of the listed size is there or ``--timeout`` has passed. The file is
written only when complete, atomically (common.atomic: a temporary file beside it,
fsynced, then renamed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from common import mavlink as ml
from common.atomic import write_atomic
from common.errors import GcsTimeout
from common.mavlink import MavMessage
from groundstation.gcs.client import MavClient
from groundstation.gcs.session import EXIT_OK, Refused, Session, UsageError

CHUNK = 90  # LOG_DATA.data
TO_THE_END = 0xFFFFFFFF
IDLE_S = 0.3  # no LOG_DATA this long: re-request what is missing
LIST_IDLE_S = 0.5  # no more LOG_ENTRY this long after one: the list is complete
MAX_GAP_REQUESTS = 20


@dataclass(frozen=True, slots=True)
class LogInfo:
    id: int
    size: int
    time_utc: int


def _request_data(c: MavClient, log_id: int, ofs: int, count: int) -> None:
    c.link.send(ml.mavlink.MAVLink_log_request_data_message(c.ts, c.tc, log_id, ofs, count))


def log_list(c: MavClient, timeout_s: float) -> list[LogInfo]:
    """The vehicle's logs (LOG_REQUEST_LIST, resent when nothing answers)."""
    deadline = time.monotonic() + timeout_s
    got: dict[int, LogInfo] = {}
    total: int | None = None
    while total is None or len(got) < total:
        left = deadline - time.monotonic()
        if left <= 0:
            if total is not None and got:
                break  # some entries lost: show what came
            raise GcsTimeout(f"log list: no LOG_ENTRY from system {c.ts} within {timeout_s:g} s")
        if total is None:
            c.link.send(ml.mavlink.MAVLink_log_request_list_message(c.ts, c.tc, 0, 0xFFFF))
        try:
            m = c.wait_for(lambda m: m.get_type() == "LOG_ENTRY",
                           min(left, LIST_IDLE_S if total is not None else 1.0), "LOG_ENTRY")
        except GcsTimeout:
            if total is not None:
                break
            continue
        total = int(m.num_logs)
        if total and int(m.id) >= 1:
            got[int(m.id)] = LogInfo(int(m.id), int(m.size), int(m.time_utc))
    return [got[i] for i in sorted(got)]


def _missing(have: bytearray, n: int) -> list[tuple[int, int]]:
    """Runs of chunks not received: (first chunk, chunks)."""
    runs: list[tuple[int, int]] = []
    i = 0
    while i < n:
        if have[i]:
            i += 1
            continue
        j = i
        while j < n and not have[j]:
            j += 1
        runs.append((i, j - i))
        i = j
    return runs


def log_download(c: MavClient, info: LogInfo, timeout_s: float) -> tuple[bytes, int]:
    """The log's ``info.size`` bytes and how many re-requests it took."""
    size, log_id = info.size, info.id
    n = -(-size // CHUNK)
    buf, have = bytearray(size), bytearray(n)
    count = 0
    retries = 0
    deadline = time.monotonic() + timeout_s
    _request_data(c, log_id, 0, TO_THE_END)
    while count < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise GcsTimeout(f"log download {log_id}: {count * CHUNK} of {size} bytes after "
                             f"{timeout_s:g} s ({retries} re-requests)")
        try:
            m = c.wait_for(lambda m: m.get_type() == "LOG_DATA" and int(m.id) == log_id,
                           min(left, IDLE_S), "LOG_DATA")
        except GcsTimeout:
            for first, chunks in _missing(have, n)[:MAX_GAP_REQUESTS]:
                _request_data(c, log_id, first * CHUNK, chunks * CHUNK)
                retries += 1
            continue
        ofs, k = int(m.ofs), int(m.count)
        if k == 0 or ofs % CHUNK or ofs >= size:
            continue  # the end marker, or nothing we asked for
        i = ofs // CHUNK
        k = min(k, size - ofs, CHUNK)
        if not have[i]:
            buf[ofs:ofs + k] = bytes(m.data[:k])
            have[i] = 1
            count += 1
    c.link.send(ml.mavlink.MAVLink_log_request_end_message(c.ts, c.tc))
    return bytes(buf), retries


def _when(t: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t)) + " UTC" if t else "-"


def cmd_log_list(s: Session) -> int:
    logs = log_list(s.client(), s.timeout)
    if not logs:
        print(f"log: system {s.args.sysid} has no logs")
        return EXIT_OK
    print(f"{'id':>4} {'size_bytes':>12}  time")
    for e in logs:
        print(f"{e.id:>4} {e.size:>12}  {_when(e.time_utc)}")
    return EXIT_OK


def cmd_log_download(s: Session) -> int:
    out = Path(s.args.file)
    if s.args.id < 1:
        raise UsageError(f"log id {s.args.id}: ids start at 1 (see `quad-gcs log list`)")
    if not out.parent.is_dir():
        raise UsageError(f"{out}: directory {out.parent} does not exist")
    c = s.client()
    t0 = time.monotonic()
    logs = {e.id: e for e in log_list(c, s.timeout)}
    info = logs.get(s.args.id)
    if info is None:
        have = ", ".join(map(str, sorted(logs))) or "none"
        raise Refused(f"log {s.args.id}: system {s.args.sysid} has no such log (ids: {have})")
    data, retries = log_download(c, info, max(0.0, s.timeout - (time.monotonic() - t0)))
    write_atomic(out, data)
    dt = time.monotonic() - t0
    print(f"log: downloaded log {info.id} to {out}: {len(data)} bytes in {dt:.2f} s "
          f"({len(data) / max(dt, 1e-9) / 1e3:.0f} kB/s, {retries} re-requests)")
    return EXIT_OK


def _erase_said(m: MavMessage) -> bool:
    return m.get_type() == "STATUSTEXT" and str(m.text).startswith("Log erase")


def cmd_log_erase(s: Session) -> int:
    c = s.client()
    deadline = time.monotonic() + s.timeout
    while True:
        c.link.send(ml.mavlink.MAVLink_log_erase_message(c.ts, c.tc))
        try:
            c.wait_for(_erase_said, min(1.0, max(0.01, deadline - time.monotonic())),
                       "STATUSTEXT")
            break
        except GcsTimeout:
            if time.monotonic() >= deadline:
                raise GcsTimeout(f"log erase: no answer from system {s.args.sysid} within "
                                 f"{s.timeout:g} s") from None
    left = log_list(c, max(1.0, deadline - time.monotonic()))  # also joins the text's chunks
    said = next((t for t in reversed(c.statustexts) if t.startswith("Log erase")), "")
    print(f"log: {said}; {len(left)} log(s) left")
    return EXIT_OK
