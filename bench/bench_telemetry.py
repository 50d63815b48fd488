"""Benchmark of the telemetry fan-out (issue 6).

A real-time FC at 500 Hz (plant --realtime, FC --realtime, every per-tick stream at the
control rate: 8 streams, 4000 samples/s, plus its MAVLink frames) publishes to N recorder
processes (``python -m groundstation.record``), peer to peer (each recorder connects to the
FC's listen endpoint) or through a router (FC and recorders clients of one
``groundstation.zenoh_router``). After --seconds the recorders are stopped and their files
read: samples lost (ticks missing between each recorder's first and last sample, summed
over streams and recorders), one-way latency (arrival - publish, time.time_ns on this
machine) p50/p99/max over every per-tick sample, and the FC's own tick timing.

    PYTHONPATH=. python bench/bench_telemetry.py [--seconds 10] [--subscribers 1,3,10]
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import telemetry as tm  # noqa: E402
from groundstation import procs  # noqa: E402
from groundstation import telemetry_report as trp  # noqa: E402
from tests.telemetry_helpers import Proc, free_endpoint, recorder  # noqa: E402


def run(tmp: Path, n_subs: int, topology: str, seconds: float) -> dict[str, object]:
    tmp.mkdir(parents=True, exist_ok=True)
    children: list[procs.Child] = []
    router = None
    recs: list[Proc] = []
    ep = free_endpoint()
    try:
        if topology == "router":
            router = Proc("groundstation.zenoh_router", "--listen", ep)
            router.wait_line("READY", 20.0)
            zfc = ["--zenoh-mode", "client", "--zenoh-connect", ep, "--zenoh-listen", "none"]
        else:
            zfc = ["--zenoh-listen", ep, "--zenoh-connect", "none"]
        plant = procs.start("plant", ["sim_plant", "--port", "0", "--realtime"], tmp)
        children.append(plant)
        fc = procs.start("fc", ["fc", "--plant", f"127.0.0.1:{plant.ready['port']}",
                                "--realtime", "--gcs-target", "none", "--api-target", "none",
                                "--listen", "none", "--state-dir", str(tmp / "fc"),
                                "--telemetry", "zenoh", *zfc], tmp)
        children.append(fc)
        mode = ["--zenoh-mode", "client"] if topology == "router" else []
        recs = [recorder(tmp / f"rec{i}.parquet", ep, *mode) for i in range(n_subs)]
        for r in recs:
            r.wait_line("vehicle 1 up", 30.0)
        time.sleep(seconds)
        for r in recs:
            r.stop()
    finally:
        for r in recs:
            r.stop()
        procs.stop_all(children)
        if router is not None:
            router.stop()
    lost, total = 0, 0
    lat: list[np.ndarray] = []
    for i in range(n_subs):
        df = trp.read_recording(tmp / f"rec{i}.parquet")
        st = trp.stream_stats(df, 1)
        for s in tm.TICK_STREAMS:
            lost += int(st[s]["missing"])
            total += int(st[s]["samples"])
        tick = df[df.stream.isin(list(tm.TICK_STREAMS))]
        lat.append((tick.recv_ns - tick.pub_ns).to_numpy(dtype=np.float64) * 1e-6)
    all_lat = np.concatenate(lat)
    text = (tmp / "fc.stderr").read_text()
    m = re.search(r"\|jitter\| p99 ([\d.]+) ms max ([\d.]+) ms overruns (\d+)", text)
    return {"topology": topology, "subs": n_subs, "samples": total, "lost": lost,
            "p50": float(np.percentile(all_lat, 50)), "p99": float(np.percentile(all_lat, 99)),
            "max": float(all_lat.max()),
            "fc_jitter_p99": m.group(1) if m else "?", "overruns": m.group(3) if m else "?"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--subscribers", default="1,3,10")
    ap.add_argument("--topologies", default="peer,router")
    a = ap.parse_args()
    print("| topology | subscribers | samples received | lost | latency p50 ms | p99 ms | "
          "max ms | FC abs(jitter) p99 ms | FC overruns |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for topo in a.topologies.split(","):
            for n in (int(x) for x in a.subscribers.split(",")):
                r = run(Path(d) / f"{topo}{n}", n, topo, a.seconds)
                print(f"| {r['topology']} | {r['subs']} | {r['samples']} | {r['lost']} | "
                      f"{r['p50']:.3f} | {r['p99']:.3f} | {r['max']:.2f} | "
                      f"{r['fc_jitter_p99']} | {r['overruns']} |", flush=True)


if __name__ == "__main__":
    main()
