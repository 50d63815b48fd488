"""Benchmark (issue 5): the FC with three clients attached, all streams at their defaults.

1. Real time, 500 Hz, --seconds (default 30): tick period p50/p99, |jitter| p99 and overruns
   from the FC's own report, with three clients (on the GCS port, the API port and the
   listen port, each sending a GCS heartbeat at 1 Hz and reading everything), and without.
2. Lockstep circle_land (unpaced): wall time with no extra client and with three.

    PYTHONPATH=. python bench/bench_clients.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl import runner as procs
from groundstation.sitl.launcher import Sitl, _fly_mission, resume_plant, wait_armable
from missions import mission_path

sys.path.insert(0, str(Path(__file__).resolve().parent))


class Listener:
    """A client that reads everything it is sent and says hello at 1 Hz."""

    def __init__(self, link: ml.UdpLink, remote: tuple[str, int] | None = None) -> None:
        self.link = link
        self.remote = remote
        self.received = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                if self.remote is not None:
                    self.link.send_to(ml.gcs_heartbeat(), self.remote)
                else:
                    self.link.send(ml.gcs_heartbeat())
            self.received += len(self.link.recv(0.1))

    def start(self) -> Listener:
        self.thread.start()
        return self

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.link.close()


def realtime(seconds: float, tmp: Path, clients: bool) -> str:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    api = ml.UdpLink(bind=("127.0.0.1", 0), sysid=245, compid=190)
    plant = procs.start("plant-rt", ["sim_plant", "--port", "0", "--realtime"], tmp)
    fc = procs.start("fc-rt", ["fc", "--realtime", "--plant", f"127.0.0.1:{plant.ready['port']}",
                               "--gcs-target", f"127.0.0.1:{gcs.port}" if clients else "none",
                               "--api-target", f"127.0.0.1:{api.port}" if clients else "none",
                               "--listen", "0", "--state-dir", str(tmp / "fc")], tmp)
    listeners = []
    try:
        if clients:
            third = ml.UdpLink(bind=("127.0.0.1", 0), sysid=240, compid=190)
            listeners = [Listener(gcs).start(), Listener(api).start(),
                         Listener(third, ("127.0.0.1", int(fc.ready["listen"]))).start()]
        time.sleep(seconds)
    finally:
        fc.stop()
        plant.stop()
        for lst in listeners:
            lst.close()
        if not clients:
            gcs.close()
            api.close()
    text = fc.stderr_tail(50)
    m = re.search(r"fc: realtime ticks.*", text)
    got = f" (clients received {[lst.received for lst in listeners]} messages)" if clients else ""
    return (m.group(0) if m else text) + got


def lockstep(tmp: Path, clients: bool) -> float:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    extra: list[Listener] = []
    with Sitl(tmp, ["--unpaced"], "paper", start_paused=True) as sitl:
        api = ml.UdpLink(bind=("127.0.0.1", 0), sysid=245, compid=190)
        v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}",
                             f"127.0.0.1:{api.port}" if clients else "none")
        c = MavClient(gcs)
        c.wait_heartbeat(30)
        wait_armable(c)
        if clients:
            third = ml.UdpLink(bind=("127.0.0.1", 0), sysid=240, compid=190)
            extra = [Listener(api).start(),
                     Listener(third, ("127.0.0.1", int(v["listen"]))).start()]
        t: dict[str, float] = {}

        def resume() -> None:
            resume_plant(gcs, v["plant_port"])
            t["start"] = time.monotonic()

        _fly_mission(c, mission_path("circle_land"), 120.0, resume)
        wall = time.monotonic() - t["start"]
        for lst in extra:
            lst.close()
        if not clients:
            api.close()
    gcs.close()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        walls = {}
        for clients in (False, True, False, True):
            w = lockstep(Path(d) / f"ls-{clients}-{time.monotonic_ns()}", clients)
            walls.setdefault(clients, []).append(w)
        best0, best3 = min(walls[False]), min(walls[True])
        print(f"lockstep circle_land: {best0:.2f} s wall with the GCS alone, {best3:.2f} s with "
              f"three clients ({100 * (best3 / best0 - 1):+.1f} %), best of 2")
        print("real time, no client:     " + realtime(a.seconds, Path(d) / "rt0", False))
        print("real time, three clients: " + realtime(a.seconds, Path(d) / "rt3", True))


if __name__ == "__main__":
    main()
