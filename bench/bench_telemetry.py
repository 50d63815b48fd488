"""Benchmark of the telemetry fan-out (issue 6).

A real-time FC at 500 Hz (plant --realtime, FC --realtime, every per-tick stream at the
control rate: 8 streams, 4000 samples/s, plus its MAVLink frames) publishes to N recorder
processes (``python -m groundstation.telemetry.record``), peer to peer (each recorder
connects to the FC's listen endpoint) or through a router (FC and recorders clients of one
``groundstation.telemetry.router``). After --seconds the recorders are stopped and their files
read: samples lost (ticks missing between each recorder's first and last sample, summed
over streams and recorders; and the recorders' own count of tick-sample seq gaps), one-way
latency (arrival - publish, time.time_ns on this machine) p50/p99/max over every per-tick
sample, and the FC's own tick timing. Only samples published inside the measurement
window count (it opens SETTLE_S after the last recorder saw the vehicle: until then the
other recorders are still starting, and the first version of this benchmark counted that).
The recorders' seq-gap count covers their whole recording.

Variants (``--variants``, run interleaved, ``--repeat`` times): ``tick`` (the FC's default
layout, one sample per tick), ``streams`` (one sample per stream per tick, the layout before
issue 6's fan-out work), ``tick+express`` (zenoh express: no batching), ``tick+fc-rt`` (the
FC at ``--rt-priority 50``: its loop at SCHED_FIFO 50, its other threads, zenoh's included,
at 49; a router's threads at 45), ``tick+rt`` (that, and the recorders' receiving threads
at ``--rt-priority 40``).

The machine is shared: each row also gives the CPU used by everything else on the machine
during the run (``others %``, of all cores: /proc/stat busy time minus this run's own
processes) and the load average at its end, so noisy figures can be told apart.

    PYTHONPATH=. python bench/bench_telemetry.py [--seconds 10] [--subscribers 1,3,10]
        [--topologies peer,router] [--variants tick,streams] [--repeat 1]
    PYTHONPATH=. python bench/bench_telemetry.py --lockstep 5

``off`` (no telemetry, no recorders) and ``default`` (the FC's telemetry defaults; with
``--topologies router`` that is what quad-sitl up runs: the FC a client of the hub) give
the FC's real-time timing with and without telemetry side by side. ``--lockstep N``: the
lockstep speed of circle_land with quad-sitl up's default telemetry as a ratio to none.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import telemetry as tm  # noqa: E402
from groundstation.sitl import runner as procs  # noqa: E402
from groundstation.telemetry import report as trp  # noqa: E402
from tests.telemetry_helpers import Proc, free_endpoint, recorder  # noqa: E402

# variant: (FC options, recorder options)
VARIANTS: dict[str, tuple[list[str], list[str]]] = {
    "off": ([], []),  # no telemetry at all (no recorders either): the FC's own timing
    "default": ([], []),  # the FC's telemetry defaults (layout both), as quad-sitl up runs it
    "off+ordinary": (["--rt-priority", "0"], []),  # both at ordinary scheduling
    "default+ordinary": (["--rt-priority", "0"], []),
    "tick": (["--telem-layout", "tick"], []),
    "streams": (["--telem-layout", "streams"], []),
    "tick+express": (["--telem-layout", "tick", "--telem-express"], []),
    "streams+express": (["--telem-layout", "streams", "--telem-express"], []),
    "tick+fc-rt": (["--telem-layout", "tick", "--rt-priority", "50"], []),
    "tick+rt": (["--telem-layout", "tick", "--rt-priority", "50"], ["--rt-priority", "40"])}
TICKS_PER_S = os.sysconf("SC_CLK_TCK")
SETTLE_S = 1.0  # after every recorder saw the vehicle, before the measurement window


def cpu_busy_s() -> float:
    """Busy CPU time of the whole machine (s, every core), from /proc/stat."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = f[3] + f[4]
    return (sum(f[:8]) - idle) / TICKS_PER_S


def proc_cpu_s(pid: int) -> float:
    """CPU time (s) of a live process, user + system, its threads included."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(f[11]) + int(f[12])) / TICKS_PER_S


def wait_quiet(max_wait_s: float, others_max: float) -> float:
    """Wait (bounded) for a second in which the rest of the machine uses at most
    ``others_max`` % of the CPUs (nothing of this benchmark runs then); returns the last
    second's figure, whatever it was."""
    ncpu = os.cpu_count() or 1
    deadline = time.monotonic() + max_wait_s
    while True:
        b0, t0 = cpu_busy_s(), time.monotonic()
        time.sleep(1.0)
        pct = 100 * (cpu_busy_s() - b0) / (time.monotonic() - t0) / ncpu
        if pct <= others_max or time.monotonic() >= deadline:
            return pct


def run_off(tmp: Path, seconds: float, fc_extra: list[str]) -> dict[str, object]:
    """The same real-time FC with no telemetry: its tick timing only."""
    tmp.mkdir(parents=True, exist_ok=True)
    children: list[procs.Child] = []
    try:
        plant = procs.start("plant", ["sim_plant", "--port", "0", "--realtime"], tmp)
        children.append(plant)
        fc = procs.start("fc", ["fc", "--plant", f"127.0.0.1:{plant.ready['port']}",
                                "--realtime", "--gcs-target", "none", "--api-target", "none",
                                "--listen", "none", "--state-dir", str(tmp / "fc"),
                                *fc_extra], tmp)
        children.append(fc)
        pids = [plant.pid, fc.pid]
        time.sleep(SETTLE_S)
        own0, busy0, t0 = sum(map(proc_cpu_s, pids)), cpu_busy_s(), time.monotonic()
        time.sleep(seconds)
        own = sum(map(proc_cpu_s, pids)) - own0
        busy, wall = cpu_busy_s() - busy0, time.monotonic() - t0
    finally:
        procs.stop_all(children)
    text = (tmp / "fc.stderr").read_text()
    m = re.search(r"\|jitter\| p99 ([\d.]+) ms max ([\d.]+) ms overruns (\d+)", text)
    ncpu = os.cpu_count() or 1
    return {"topology": "-", "subs": 0, "samples": 0, "lost": 0, "seq_lost": 0,
            "p50": float("nan"), "p99": float("nan"), "max": float("nan"),
            "fc_jitter_p99": m.group(1) if m else "?", "overruns": m.group(3) if m else "?",
            "ours": 100 * own / wall / ncpu, "others": max(0.0, 100 * (busy - own) / wall / ncpu),
            "load": Path("/proc/loadavg").read_text().split()[0]}


def run(tmp: Path, n_subs: int, topology: str, seconds: float,
        fc_extra: list[str], rec_extra: list[str] | None = None) -> dict[str, object]:
    tmp.mkdir(parents=True, exist_ok=True)
    children: list[procs.Child] = []
    router = None
    recs: list[Proc] = []
    ep = free_endpoint()
    own_cpu = 0.0
    try:
        if topology == "router":
            router = Proc("groundstation.telemetry.router", "--listen", ep,
                          *(["--rt-priority", "45"] if "--rt-priority" in fc_extra else []))
            router.wait_line("READY", 20.0)
            zfc = ["--zenoh-mode", "client", "--zenoh-connect", ep, "--zenoh-listen", "none"]
        else:
            zfc = ["--zenoh-listen", ep, "--zenoh-connect", "none"]
        plant = procs.start("plant", ["sim_plant", "--port", "0", "--realtime"], tmp)
        children.append(plant)
        fc = procs.start("fc", ["fc", "--plant", f"127.0.0.1:{plant.ready['port']}",
                                "--realtime", "--gcs-target", "none", "--api-target", "none",
                                "--listen", "none", "--state-dir", str(tmp / "fc"),
                                "--telemetry", "zenoh", *zfc, *fc_extra], tmp)
        children.append(fc)
        mode = ["--zenoh-mode", "client"] if topology == "router" else []
        recs = [recorder(tmp / f"rec{i}.parquet", ep, *mode, *(rec_extra or []))
                for i in range(n_subs)]
        for r in recs:
            r.wait_line("vehicle 1 up", 30.0)
        pids = [c.pid for c in children] + [r.pid for r in recs] + \
            ([router.pid] if router else [])
        time.sleep(SETTLE_S)
        own0, busy0, t0 = sum(map(proc_cpu_s, pids)), cpu_busy_s(), time.monotonic()
        win0 = time.time_ns()
        time.sleep(seconds)
        win1 = time.time_ns()
        own_cpu = sum(map(proc_cpu_s, pids)) - own0
        busy = cpu_busy_s() - busy0
        wall = time.monotonic() - t0
        outs = [r.stop()[1] for r in recs]
    finally:
        for r in recs:
            r.stop()
        procs.stop_all(children)
        if router is not None:
            router.stop()
    ncpu = os.cpu_count() or 1
    seq_lost = sum(int(m.group(1)) for o in outs
                   for m in [re.search(r"lost (\d+) tick samples", o)] if m)
    lost, total = 0, 0
    lat: list[np.ndarray] = []
    for i in range(n_subs):
        df = trp.read_recording(tmp / f"rec{i}.parquet")
        # Only the measurement window: not the start-up, when the other recorders are
        # still starting (imports at full CPU), nor the stop.
        df = df[(df.pub_ns >= win0) & (df.pub_ns < win1)]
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
            "seq_lost": seq_lost,
            "p50": float(np.percentile(all_lat, 50)), "p99": float(np.percentile(all_lat, 99)),
            "max": float(all_lat.max()),
            "fc_jitter_p99": m.group(1) if m else "?", "overruns": m.group(3) if m else "?",
            "ours": 100 * own_cpu / wall / ncpu,
            "others": max(0.0, 100 * (busy - own_cpu) / wall / ncpu),
            "load": Path("/proc/loadavg").read_text().split()[0]}


def launcher_fc_args(hub_ep: str) -> list[str]:
    """The telemetry options quad-sitl up gives each FC by default, with the hub moved to
    ``hub_ep`` (groundstation.telemetry.hub)."""
    from common.telemetry import fc_options
    from groundstation.telemetry import hub

    ap = argparse.ArgumentParser()
    fc_options.add_arguments(ap, telemetry="zenoh")
    hub.add_arguments(ap)
    a = ap.parse_args(["--zenoh-hub", hub_ep])
    return fc_options.forward_argv(a, 0) + hub.fc_connect(a)


def lockstep_speed(tmp: Path, telemetry: bool) -> tuple[float, float]:
    """circle_land unpaced in lockstep (as bench_sitl; the launcher's lockstep wait, auto),
    with the telemetry quad-sitl up runs by default (its hub and FC options) or none:
    simulated seconds per wall second from the plant's resume to the disarm, and the FC's
    CPU time per control tick over the same span (us; its telemetry threads included, the
    router's not), which the machine's other work disturbs less."""
    from common import mavlink as ml
    from common.mavlink.modes import MISSION
    from groundstation.gcs.client import MavClient
    from groundstation.sitl.compare import read_flight_log
    from groundstation.sitl.launcher import Sitl, _fly_mission, resume_plant, wait_armable
    from groundstation.telemetry import hub
    from missions import mission_path, read_gains

    tmp.mkdir(parents=True, exist_ok=True)
    router = None
    fc_args: list[str] = []
    if telemetry:
        ep = free_endpoint()
        router = hub.start_hub(ep, tmp)
        fc_args = launcher_fc_args(ep)
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    try:
        with Sitl(tmp / "sitl", ["--unpaced"], "paper", start_paused=True,
                  fc_args=fc_args) as sitl:
            v = sitl.add_vehicle(1, f"127.0.0.1:{gcs.port}", "none")
            c = MavClient(gcs)
            c.wait_heartbeat(30)
            for name, value in read_gains(ROOT / "missions/gains/paper-pso.parm") \
                    .to_params().items():
                c.param_set(name, value)
            wait_armable(c)  # the HEARTBEAT comes at once, before the plant's first state
            t: dict[str, float] = {}

            def resume() -> None:
                t["cpu0"] = proc_cpu_s(v["fc"].pid)
                resume_plant(gcs, v["plant_port"])
                t["start"] = time.monotonic()

            _fly_mission(c, mission_path("circle_land"), 120.0, resume)
            wall = time.monotonic() - t["start"]
            cpu = proc_cpu_s(v["fc"].pid) - t["cpu0"]
    finally:
        gcs.close()
        if router is not None:
            router.stop()
    log = read_flight_log(v["log"])
    armed = log.column("armed")[:, 0] > 0.5
    last = int(np.nonzero(armed)[0][-1])
    first = int(log.first_tick(*MISSION) or 0)
    return float(log.t_s[last]) / wall, 1e6 * cpu / max(1, last - first)


def main_lockstep(repeat: int) -> None:
    print("| round | telemetry off: x real time, FC us CPU/tick | quad-sitl up's default "
          "telemetry: x, us/tick | speed ratio | load |")
    print("|---|---|---|---|---|")
    offs, ons = [], []
    with tempfile.TemporaryDirectory() as d:
        for rep in range(repeat):
            off = lockstep_speed(Path(d) / f"off{rep}", False)
            on = lockstep_speed(Path(d) / f"on{rep}", True)
            offs.append(off)
            ons.append(on)
            print(f"| {rep + 1} | {off[0]:.1f}, {off[1]:.0f} | {on[0]:.1f}, {on[1]:.0f} | "
                  f"{on[0] / off[0]:.2f} | {Path('/proc/loadavg').read_text().split()[0]} |",
                  flush=True)
    xs_off, xs_on = np.median([o[0] for o in offs]), np.median([o[0] for o in ons])
    print(f"| median | {xs_off:.1f}, {np.median([o[1] for o in offs]):.0f} | {xs_on:.1f}, "
          f"{np.median([o[1] for o in ons]):.0f} | {xs_on / xs_off:.2f} | |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--subscribers", default="1,3,10")
    ap.add_argument("--topologies", default="peer,router")
    ap.add_argument("--variants", default="tick", help=f"comma-separated: {', '.join(VARIANTS)}")
    ap.add_argument("--repeat", type=int, default=1, help="rounds, variants interleaved")
    ap.add_argument("--quiet-wait", type=float, default=0.0,
                    help="before each run wait up to S s for the others' CPU use to fall "
                         "to --quiet-below (the figure before the run is printed)")
    ap.add_argument("--quiet-below", type=float, default=10.0, help="%% of all CPUs")
    ap.add_argument("--lockstep", type=int, default=0,
                    help="instead: N rounds of circle_land unpaced in lockstep, telemetry "
                         "off against quad-sitl up's default telemetry, interleaved")
    a = ap.parse_args()
    if a.lockstep:
        main_lockstep(a.lockstep)
        return
    variants = a.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants {v!r}: choose from {', '.join(VARIANTS)}")
    print("| topology | subscribers | variant | samples received | lost (gaps; seq) | "
          "latency p50 ms | p99 ms | max ms | FC abs(jitter) p99 ms | FC overruns | "
          "CPU ours % | others % (before) | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for rep in range(a.repeat):
            for topo in a.topologies.split(","):
                for n in (int(x) for x in a.subscribers.split(",")):
                    for v in variants:
                        before = wait_quiet(a.quiet_wait, a.quiet_below) \
                            if a.quiet_wait > 0 else float("nan")
                        r = run_off(Path(d) / f"off{n}{v}{rep}", a.seconds,
                                    VARIANTS[v][0]) if v.startswith("off") \
                            else run(Path(d) / f"{topo}{n}{v}{rep}", n, topo, a.seconds,
                                     *VARIANTS[v])
                        print(f"| {r['topology']} | {r['subs']} | {v} | {r['samples']} | "
                              f"{r['lost']}; {r['seq_lost']} | "
                              f"{r['p50']:.3f} | {r['p99']:.3f} | {r['max']:.2f} | "
                              f"{r['fc_jitter_p99']} | {r['overruns']} | {r['ours']:.0f} | "
                              f"{r['others']:.0f} ({before:.0f}) | {r['load']} |",
                              flush=True)


if __name__ == "__main__":
    main()
