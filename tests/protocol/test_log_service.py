"""The log microservice (fc.vehicle.services.log) and `quad-gcs log` over MemoryLink: the list,
downloads byte for byte (also with LOG_DATA lost on the way), erase, bad ids and offsets,
the log being written, and the bounded batch per tick."""

import random
import threading
import time

import pytest

from common import mavlink as ml
from common.frames import Home
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services.log import CHUNKS_PER_TICK
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import NoLog, build_vehicle
from groundstation.gcs import cli as gcs_cli
from groundstation.gcs.client import MavClient
from groundstation.gcs.logs import log_download, log_list


class WritingLog(NoLog):
    """A FlightLog whose file is ``path`` (the log being written)."""

    def __init__(self, path):
        self.path = path


class Fc:
    """The vehicle (build_vehicle) pumped by a thread over a MemoryLink, as the FC shell does."""

    def __init__(self, log_dir, current=None):
        self.link = ml.MemoryLink(1, 1, name="fc")
        self.vehicle = build_vehicle(ParamRegistry(None), MissionStore(None),
                                     Home(47.397742, 8.545594, 488.0), 1, self.link,
                                     log=WritingLog(current) if current else None,
                                     log_dir=log_dir)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            for m, addr in self.link.recv(0.002):
                self.vehicle.on_gcs(m, addr, time.monotonic())
            self.vehicle.poll(time.monotonic())

    def gcs_link(self, sysid=255, compid=190):
        link = ml.MemoryLink(sysid, compid, name=f"gcs{sysid}.{compid}.{random.random()}")
        self.link.connect(link)
        return link

    def client(self):
        c = MavClient(self.gcs_link(), 1, 1)
        c.wait_heartbeat(5.0)
        return c

    def gcs(self, *argv):
        return gcs_cli.run(["--timeout", "10", *argv],
                           link_factory=lambda spec, sysid, compid: self.gcs_link(sysid, compid))

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)


@pytest.fixture
def logs(tmp_path):
    """Three finished logs (sizes: not a multiple of 90, a multiple, empty) and the one being
    written, named by start time as the FC names them."""
    d = tmp_path / "logs"
    d.mkdir()
    rng = random.Random(1)
    sizes = {"fc-20260101-000000-1.tlog": 12_345, "fc-20260102-000000-1.tlog": 90 * 40,
             "fc-20260103-000000-1.tlog": 0, "fc-20260104-000000-1.tlog": 5_000}
    for name, n in sizes.items():
        (d / name).write_bytes(rng.randbytes(n))
    (d / "notes.txt").write_text("not a log")
    return d, d / "fc-20260104-000000-1.tlog"


def test_list_gives_ids_in_name_order_with_sizes(logs, capsys):
    d, current = logs
    with Fc(d, current) as fc:
        got = log_list(fc.client(), 5.0)
        assert [(e.id, e.size) for e in got] == [(1, 12_345), (2, 3_600), (3, 0), (4, 5_000)]
        assert all(e.time_utc > 0 for e in got)
        assert fc.gcs("log", "list") == 0
        rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
        assert [(int(r[0]), int(r[1])) for r in rows] == [(1, 12_345), (2, 3_600), (3, 0),
                                                          (4, 5_000)]


def test_no_logs_is_said(tmp_path, capsys):
    with Fc(tmp_path) as fc:
        assert log_list(fc.client(), 5.0) == []
        assert fc.gcs("log", "list") == 0
        assert "has no logs" in capsys.readouterr().out


@pytest.mark.parametrize("log_id", [1, 2, 3])
def test_download_is_the_file_byte_for_byte(logs, tmp_path, log_id, capsys):
    d, current = logs
    out = tmp_path / f"got{log_id}.tlog"
    with Fc(d, current) as fc:
        assert fc.gcs("log", "download", str(log_id), str(out)) == 0
    want = sorted(d.glob("*.tlog"))[log_id - 1].read_bytes()
    assert out.read_bytes() == want
    assert f"{len(want)} bytes" in capsys.readouterr().out


def test_download_survives_lost_log_data(logs, tmp_path, capsys):
    """A quarter of the LOG_DATA never arrives: the client re-requests the gaps."""
    d, current = logs
    rng = random.Random(7)
    with Fc(d, current) as fc:
        fc.link.send_filter = lambda m: m.get_type() != "LOG_DATA" or rng.random() > 0.25
        out = tmp_path / "lossy.tlog"
        assert fc.gcs("log", "download", "1", str(out)) == 0
        assert fc.link.stats.dropped_by_filter > 10
    assert out.read_bytes() == (d / "fc-20260101-000000-1.tlog").read_bytes()
    retries = int(capsys.readouterr().out.split("(")[-1].split()[2])
    assert retries > 0


def test_the_log_being_written_is_a_consistent_prefix(logs, tmp_path):
    d, current = logs
    with Fc(d, current) as fc:
        c = fc.client()
        info = log_list(c, 5.0)[3]
        with current.open("ab") as f:  # the FC writes on meanwhile
            f.write(b"x" * 1000)
        data, _ = log_download(c, info, 5.0)
        assert data == current.read_bytes()[:5_000]
        assert log_list(c, 5.0)[3].size == 6_000  # listed again: the size now


def test_erase_removes_finished_logs_keeps_the_current_one(logs, capsys):
    d, current = logs
    with Fc(d, current) as fc:
        assert fc.gcs("log", "erase") == 0
        out = capsys.readouterr().out
        assert sorted(p.name for p in d.glob("*.tlog")) == [current.name]
        assert "3 log(s) removed" in out and f"{current.name} kept" in out
        assert [e.size for e in log_list(fc.client(), 5.0)] == [5_000]
        assert (d / "notes.txt").exists()


def _log_data(c, timeout_s=2.0):
    return c.wait_for(lambda m: m.get_type() == "LOG_DATA", timeout_s, "LOG_DATA")


def test_bad_id_and_offset_get_an_empty_log_data(logs, tmp_path, capsys):
    d, current = logs
    with Fc(d, current) as fc:
        c = fc.client()
        log_list(c, 5.0)
        for log_id, ofs in ((0, 0), (99, 0), (0xFFFF, 7), (1, 12_345), (1, 0xFFFFFFFF)):
            c.link.send(ml.mavlink.MAVLink_log_request_data_message(1, 1, log_id, ofs, 90))
            m = _log_data(c)
            assert (m.id, m.ofs, m.count) == (log_id, ofs, 0)
        for msg in (ml.mavlink.MAVLink_log_request_list_message(1, 1, 9, 2),
                    ml.mavlink.MAVLink_log_request_list_message(1, 1, 0xFFFF, 0),
                    ml.mavlink.MAVLink_log_request_end_message(1, 1)):
            c.link.send(msg)
        assert fc.gcs("log", "download", "99", str(tmp_path / "x.tlog")) == 1
        assert "no such log" in capsys.readouterr().err
        assert fc.gcs("log", "download", "0", str(tmp_path / "x.tlog")) == 2
        time.sleep(0.1)
        assert fc.vehicle.services.errors == 0
    assert not (tmp_path / "x.tlog").exists()


def test_a_tick_sends_a_bounded_batch_and_end_stops(logs):
    """The vehicle answers a whole-log request CHUNKS_PER_TICK chunks per poll, never at once."""
    d, current = logs
    fc = Fc(d, current)  # not pumped: this test drives the vehicle itself
    c = MavClient(fc.gcs_link(), 1, 1)
    v = fc.vehicle
    for m in (ml.mavlink.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF),
              ml.mavlink.MAVLink_log_request_data_message(1, 1, 1, 0, 0xFFFFFFFF)):
        c.link.send(m)
    for m, addr in fc.link.recv(0.5):
        v.on_gcs(m, addr, 0.0)
    c.link.recv(0.0)  # the LOG_ENTRYs
    svc = v.services
    assert svc.logs.sending
    svc.tick(0.0)
    got = [m for m, _ in c.link.recv(0.1) if m.get_type() == "LOG_DATA"]
    assert [m.ofs for m in got] == [90 * i for i in range(CHUNKS_PER_TICK)]
    c.link.send(ml.mavlink.MAVLink_log_request_end_message(1, 1))
    for m, addr in fc.link.recv(0.5):
        v.on_gcs(m, addr, 0.0)
    svc.tick(0.0)
    assert not svc.logs.sending
    assert not [m for m, _ in c.link.recv(0.05) if m.get_type() == "LOG_DATA"]


def test_a_log_removed_while_listed_ends_the_transfer(logs, tmp_path):
    d, current = logs
    with Fc(d, current) as fc:
        c = fc.client()
        info = log_list(c, 5.0)[0]
        (d / "fc-20260101-000000-1.tlog").unlink()
        c.link.send(ml.mavlink.MAVLink_log_request_data_message(1, 1, info.id, 0, 0xFFFFFFFF))
        assert _log_data(c).count == 0
        assert fc.vehicle.services.errors == 0
