"""The on-board log writer (common.mavlink.TlogWriter, issue 7): the control loop only queues;
a thread writes. Real files, a real full device (/dev/full), a real FIFO nobody reads, and
a file whose writes are slow: order kept, drops counted, errors counted and never raised,
close drains with a deadline. Also: a parameter save that hits a full disk is refused."""

from __future__ import annotations

import errno
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from fc.vehicle.params import ParamRegistry


def _packets(n: int) -> list[bytes]:
    with ml.UdpLink() as lk:
        return [lk.pack(ml.debug_float_array(i, "T", i, [float(i)])) for i in range(n)]


_PACKETS = _packets(200)


def packet(i: int) -> bytes:
    return _PACKETS[i]


def test_records_are_written_in_order_and_close_drains(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    w = ml.TlogWriter(path, flush_interval_s=0.5)
    for i in range(5000):
        w.write_packet(packet(i % 200), t_us=1_000 + i)
    w.close()  # at once: nothing has had time to drain yet
    got = list(ml.read_tlog(path))
    assert [t for t, _ in got] == [1_000 + i for i in range(5000)]
    assert [m.array_id for _, m in got] == [i % 200 for i in range(5000)]
    assert w.packets == 5000 and w.dropped == 0 and w.error is None and w.healthy()
    w.write_packet(packet(0))  # after close: ignored, not an error
    assert w.dropped == 0


def test_records_framed_elsewhere_are_queued_counted_and_bounded_as_records(
        tmp_path: Path) -> None:
    """write_records (fc.vehicle.burst's framed records): one item in the queue, counted,
    bounded and written as the records it holds."""
    path = tmp_path / "r.tlog"
    w = ml.TlogWriter(path, max_queued=10, epoch_us=5_000_000)

    def framed(first: int, n: int) -> bytes:
        return b"".join((w.epoch_us + first + i).to_bytes(8, "big") + packet(first + i)
                        for i in range(n))

    w.write_packet(packet(0), t_us=0)
    w.write_records(framed(1, 6), 6)
    assert w.queued == 7
    w.write_records(framed(7, 4), 4)  # 11 > 10: dropped whole, counted as 4
    assert w.queued == 7 and w.dropped == 4
    w.write_packets([packet(7), packet(8), packet(9)], 7)
    w.close()
    got = list(ml.read_tlog(path))
    assert [t for t, _ in got] == [5_000_000 + t for t in (0, 1, 2, 3, 4, 5, 6, 7, 7, 7)]
    assert [m.array_id for _, m in got] == list(range(10))
    assert w.packets == 10 and w.dropped == 4


def test_records_reach_the_file_within_the_drain_interval(tmp_path: Path) -> None:
    path = tmp_path / "b.tlog"
    w = ml.TlogWriter(path, flush_interval_s=0.5, drain_interval_s=0.05)
    try:
        w.write_packet(packet(1), 1)
        deadline = time.monotonic() + 5.0
        while path.stat().st_size == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        # What a killed process leaves: the kernel has it, without close or flush.
        assert [t for t, _ in ml.read_tlog(path)] == [1]
    finally:
        w.close()


STALL_S = 30.0  # a deadline: the test releases the stalled disk within seconds


class StalledFile:
    """A raw file whose writes wait until ``released`` is set (a disk that has stopped
    keeping up), then take ``delay_s`` each."""

    def __init__(self, path: Path, released: threading.Event, delay_s: float) -> None:
        self.f = open(path, "ab", buffering=0)  # noqa: SIM115
        self.released = released
        self.delay_s = delay_s
        self.writes = 0

    def write(self, data: Any) -> int:
        self.released.wait(STALL_S)
        time.sleep(self.delay_s)
        self.writes += 1
        return int(self.f.write(data))

    def fileno(self) -> int:
        return self.f.fileno()

    def close(self) -> None:
        self.f.close()


def test_a_slow_disk_never_blocks_the_writer_and_drops_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "slow.tlog"
    released = threading.Event()
    w = ml.TlogWriter(path, max_queued=200, drain_interval_s=0.01,
                      open_fn=lambda p: StalledFile(p, released, 0.01))
    worst = 0.0
    # 1500 records at up to 1 kHz, as the FC's control loop makes them, while the disk
    # takes none: counted, not timed, as a loaded host's sleeps run long (a 0.3 s write
    # once let all of a slowed loop's records fit the queue).
    n = 1500
    for i in range(n):
        t0 = time.perf_counter()
        w.write_packet(packet(i % 100), t_us=i)
        worst = max(worst, time.perf_counter() - t0)
        time.sleep(0.001)
    assert w.dropped > 0 and not w.healthy()
    released.set()
    w.close(timeout_s=5.0)
    # Every record is either in the file or counted as dropped; the kept ones are in order.
    stamps = [t for t, _ in ml.read_tlog(path)]
    assert len(stamps) == w.packets and w.packets + w.dropped == n
    assert stamps == sorted(stamps)
    # Generous for a shared VM; a write_packet blocked on the disk would take seconds.
    assert worst < 0.05, f"write_packet took {worst * 1e3:.1f} ms"
    from tests.figures import record

    record("log_slow_disk_unit", records=n, written=w.packets, dropped=w.dropped,
           write_packet_worst_ms=round(worst * 1e3, 3))


def test_a_full_disk_is_counted_never_raised(tmp_path: Path) -> None:
    link = tmp_path / "full.tlog"
    link.symlink_to("/dev/full")  # every write fails with ENOSPC
    w = ml.TlogWriter(link, drain_interval_s=0.01)
    for i in range(100):
        w.write_packet(packet(i), t_us=i)
    deadline = time.monotonic() + 5.0
    while w.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert w.error is not None and w.error.errno == errno.ENOSPC
    for i in range(50):  # after the error: dropped at once
        w.write_packet(packet(i), t_us=i)
    w.close()
    assert w.packets == 0 and w.dropped == 150 and w.write_errors >= 1 and not w.healthy()


class FillingFile:
    """A real file on a disk that fills after ``room`` bytes: the write that crosses it goes
    part way (as write(2) does on a full disk), the next one fails with ENOSPC."""

    def __init__(self, path: Path, room: int) -> None:
        self.f = open(path, "ab", buffering=0)  # noqa: SIM115 (closed by close)
        self.room = room

    def write(self, data: Any) -> int:
        left = self.room - self.f.tell()
        if left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return int(self.f.write(bytes(data)[:left]))

    def __getattr__(self, name: str) -> Any:
        return getattr(self.f, name)


def test_a_disk_that_fills_mid_record_leaves_only_whole_records(tmp_path: Path) -> None:
    path = tmp_path / "filling.tlog"
    w = ml.TlogWriter(path, drain_interval_s=0.01, open_fn=lambda p: FillingFile(p, 1000))
    for i in range(100):
        w.write_packet(packet(i), t_us=i)
    w.close()
    assert w.error is not None and w.error.errno == errno.ENOSPC
    read = list(ml.read_tlog(path))
    assert len(read) == w.packets and path.stat().st_size < 1000  # the torn batch cut off


def test_a_log_that_cannot_be_opened_is_an_error_not_an_exception(tmp_path: Path) -> None:
    w = ml.TlogWriter(tmp_path / "no-such-dir" / "x.tlog")
    w.write_packet(packet(1))
    w.close()
    assert w.error is not None and w.error.errno == errno.ENOENT and w.dropped == 1


def test_a_fifo_nobody_reads_fills_the_queue_and_close_keeps_its_deadline(
        tmp_path: Path) -> None:
    fifo = tmp_path / "log.fifo"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # there, but never reads
    try:
        w = ml.TlogWriter(fifo, max_queued=1000, drain_interval_s=0.01)
        worst = 0.0
        for i in range(20_000):  # ~3 MB: far more than a pipe holds
            t0 = time.perf_counter()
            w.write_packet(packet(i % 100), t_us=i)
            worst = max(worst, time.perf_counter() - t0)
            if i % 100 == 0:
                time.sleep(0.001)
        assert w.dropped > 0 and w.error is None
        t0 = time.monotonic()
        w.close(timeout_s=0.5)
        assert time.monotonic() - t0 < 2.0
        assert worst < 0.05, f"write_packet took {worst * 1e3:.1f} ms"
    finally:
        os.close(reader)  # the writer's blocked write now fails (EPIPE): the thread ends
    w._thread.join(5.0)
    assert not w._thread.is_alive()


def test_write_packet_is_thread_safe(tmp_path: Path) -> None:
    path = tmp_path / "t.tlog"
    w = ml.TlogWriter(path, drain_interval_s=0.005)

    def put(base: int) -> None:
        for i in range(2000):
            w.write_packet(packet(i % 50), t_us=base + i)

    threads = [threading.Thread(target=put, args=(k * 10_000,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    w.close()
    stamps = [t for t, _ in ml.read_tlog(path)]
    assert sorted(stamps) == sorted(k * 10_000 + i for k in range(4) for i in range(2000))
    for k in range(4):  # each thread's records in its own order
        mine = [s for s in stamps if k * 10_000 <= s < (k + 1) * 10_000]
        assert mine == sorted(mine)


def test_a_parameter_that_cannot_be_saved_is_refused_and_the_file_kept(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    reg = ParamRegistry(path)
    assert reg.set("SMC_K_Z", 0.5)[0]
    before = path.read_text()
    # The registry writes a temp file beside it, then renames: make that temp file a full disk.
    tmp = tmp_path / ".params.json.tmp"
    tmp.symlink_to("/dev/full")
    seen: list[tuple[str, float]] = []
    reg.add_listener(lambda n, v: seen.append((n, v)))
    ok, why = reg.set("SMC_K_Z", 0.75)
    assert not ok and "not saved" in why and "0.5" in why, why
    assert reg.get("SMC_K_Z") == 0.5 and seen == [] and reg.save_errors == 1
    assert path.read_text() == before and not tmp.exists() and not tmp.is_symlink()
    assert json.loads(before)["params"]["SMC_K_Z"] == 0.5
    # Disk fine again: the change goes through.
    assert reg.set("SMC_K_Z", 0.75)[0] and ParamRegistry(path).get("SMC_K_Z") == 0.75


@pytest.mark.parametrize("n", [1, 3])
def test_close_is_idempotent(tmp_path: Path, n: int) -> None:
    w = ml.TlogWriter(tmp_path / "c.tlog")
    w.write_packet(packet(0), 0)
    for _ in range(n):
        w.close()
    assert w.packets == 1


def test_an_io_error_on_fsync_stops_logging_and_is_counted(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def failing_fsync(fd: int) -> None:
        raise OSError(errno.EIO, "Input/output error")

    path = tmp_path / "eio.tlog"
    w = ml.TlogWriter(path, flush_interval_s=0.0, drain_interval_s=0.01)
    monkeypatch.setattr(os, "fsync", failing_fsync)  # as common.mavlink calls it
    for i in range(10):
        w.write_packet(packet(i), t_us=i)
    deadline = time.monotonic() + 5.0
    while w.error is None and time.monotonic() < deadline:
        time.sleep(0.01)
    w.write_packet(packet(0), t_us=99)
    w.close()
    assert w.error is not None and w.error.errno == errno.EIO and w.write_errors >= 1
    # What reached the kernel before the failed fsync is there and counted as written.
    assert len(list(ml.read_tlog(path))) == w.packets and w.packets + w.dropped == 11


def test_epoch_dates_sim_stamps_and_the_flight_reader_gives_sim_seconds(tmp_path: Path) -> None:
    """``epoch_us``: a stamp given (sim time) is written as epoch_us + t_us, so readers that
    take stamps as Unix time (mavlogdump.py) date the log; one without a stamp gets the wall
    clock. groundstation.sitl.compare.read_flight_log still gives records and status texts
    in sim seconds (the flight's start found from the records)."""
    from fc.core import flightlog
    from groundstation.sitl.compare import read_flight_log

    epoch_us = 1_766_534_400_000_000  # 2025-12-24 00:00:00 UTC
    path = tmp_path / "dated.tlog"
    with ml.UdpLink() as lk, ml.TlogWriter(path, flush_interval_s=0.0,
                                           epoch_us=epoch_us) as w:
        text = ml.statustext(ml.MAV_SEVERITY_INFO, "before the first tick")
        lk.pack(text)
        w.write(text, 1_000)  # logged at the state last flown, before any record
        for k in range(1, 4):
            rec = ml.debug_float_array(k * 2_000, flightlog.RECORD_NAME, 0,
                                       [0.0] * flightlog.WIDTH)
            w.write_packets([lk.pack(rec)], k * 2_000)
        text = ml.statustext(ml.MAV_SEVERITY_INFO, "at tick 3")
        lk.pack(text)
        w.write(text, 6_000)
        before = time.time()
        w.write_packet(lk.pack(ml.gcs_heartbeat()))  # no stamp given: the wall clock
    stamps = [t for t, _ in ml.read_tlog(path)]
    assert stamps[:5] == [epoch_us + t for t in (1_000, 2_000, 4_000, 6_000, 6_000)]
    assert before - 1.0 <= stamps[5] * 1e-6 <= time.time()
    flown = read_flight_log(path)
    assert flown.t_s.tolist() == pytest.approx([0.002, 0.004, 0.006])
    assert flown.texts == [(pytest.approx(0.001), "before the first tick"),
                           (pytest.approx(0.006), "at tick 3")]


def test_reading_some_types_gives_just_those_of_the_whole_read(tmp_path: Path) -> None:
    """read_tlog(path, types): the messages of those types the whole read gives, in order
    with their stamps, the rest passed over by their header's id (v2 and v1 packets); an
    unknown type name is an error naming it."""
    path = tmp_path / "mixed.tlog"
    with ml.UdpLink() as lk, ml.TlogWriter(path, flush_interval_s=0.0) as w:
        for k in range(30):
            msg = (ml.debug_float_array(k, "T", k, [float(k)]), ml.gcs_heartbeat(),
                   ml.statustext(ml.MAV_SEVERITY_INFO, f"text {k}"))[k % 3]
            w.write_packet(lk.pack(msg), t_us=10 * k)
        v1 = ml.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)  # a MAVLink 1 packet
        w.write_packet(bytes(v1.statustext_encode(6, b"v1 text").pack(v1, force_mavlink1=True)),
                       t_us=400)
    whole = [(t, m.get_type(), m.to_dict()) for t, m in ml.read_tlog(path)]
    some = [(t, m.get_type(), m.to_dict())
            for t, m in ml.read_tlog(path, ("STATUSTEXT", "DEBUG_FLOAT_ARRAY"))]
    assert some == [r for r in whole if r[1] != "HEARTBEAT"] and len(some) == 21
    assert some[-1][2]["text"] == "v1 text"
    texts = [m.text for _, m in ml.read_tlog(path, ("STATUSTEXT",))]
    assert texts == [f"text {k}" for k in range(2, 30, 3)] + ["v1 text"]
    with pytest.raises(KeyError, match="NO_SUCH_MESSAGE"):
        list(ml.read_tlog(path, ("NO_SUCH_MESSAGE",)))
