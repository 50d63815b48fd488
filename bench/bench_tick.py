"""One lockstep tick piece by piece, trees side by side (issue 23's per-piece table): the
plant and the FC of each tree in one process, no sockets between them, stepping the
paper's plant (ideal sensors, truth path) through a take-off and hold; the mean wall
microseconds of each piece over the ticks after the first second:

- plant: its state datagram packed (``Plant.packets``; nothing left to do where the tree
  frames it with the step), the FC's answer parsed (the plant link's codec), the rotor
  commands taken (``Plant.command``), the physics and sensors (``Plant.advance``, or
  ``Plant.advance_framed`` where the tree has it: the next datagram framed too);
- FC: the state datagram parsed (the FC's plant link's codec), taken (``Vehicle.on_plant``),
  the control tick (``Vehicle.control_tick``) up to the actuator packet's send (failsafes,
  controller, the packet framed and sent) and after it (the log record, the reports).

A tick in lockstep costs the sum of the pieces before each side's send plus two datagram
hops (bench/bench_pingpong.py); this measures the pieces, not the hops. Polling on a CPU
each, the FC's work after its send runs while the plant steps: the tick is then the longer
of the FC's whole work and its work up to the send plus the plant's plus the two hops.

    git worktree add /tmp/before <commit>
    PYTHONPATH=. python bench/bench_tick.py --tree before=/tmp/before --tree after=. \
        [--repeat 3] [--ticks 5000]

Each tree runs through its own modules (PYTHONPATH), through entry points both trees have.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

PIECES = ("plant: state datagram packed", "plant: rotor commands parsed",
          "plant: rotor commands taken", "plant: physics and sensors",
          "fc: state datagram parsed", "fc: state taken", "fc: control tick to the send",
          "fc: after the send")
SKIP_TICKS = 500  # the first second: kernels warm, the vehicle on the ground

TICK_SNIPPET = """
import json, sys, time
import numpy as np
from common import mavlink as ml
from common.mavlink import codec as mlcodec
from common.airframe import QuadParams
from common.frames import Home
from common import hil
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import build_vehicle
from sim_plant.params import Disturbance
from sim_plant.plant import Plant
from sim_plant.sensor_profile import load_profile

ticks, skip = int(sys.argv[1]), int(sys.argv[2])
plant = Plant(QuadParams(), Disturbance("paper"), 1000.0, 500.0, Home(),
              sensors=load_profile("ideal", 500.0))
plant.warm_up()
fc_codec = mlcodec.Codec(1, 1, ml.LinkStats())
plant_codec = mlcodec.Codec(1, hil.PLANT_COMPID, ml.LinkStats())
if hasattr(hil, "StepDecoder"):  # what each side's link decodes with, where the tree has it
    fc_codec.step_decoder = hil.StepDecoder()
    plant_codec.step_decoder = hil.ActuatorDecoder()
gcs, _ = ml.MemoryLink.pair(1, 1, 255, 190)
with ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=1) as fc_port, \\
        ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=hil.PLANT_COMPID) as plant_port:
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, gcs, plant=fc_port)
    (v.warm_up if hasattr(v, "warm_up") else v.flight.warm_up)()
    sums = [0] * 8
    send_actuator, sent_at = v.send_actuator, [0]

    def timed_send(lockstep):
        send_actuator(lockstep)
        sent_at[0] = clock()

    v.send_actuator = timed_send  # the moment of the send, inside the control tick
    fused, framed = hasattr(plant, "advance_framed"), None  # the tree frames with the step
    clock = time.perf_counter_ns
    for k in range(ticks):
        now_s = 1.0 + 0.002 * k
        if k == 300:
            v.flight.arm(True)
            v.flight.takeoff(2.0)
        t0 = clock()
        data = framed if framed is not None else plant.packets(plant_port)
        t1 = clock()
        msgs = fc_codec.parse_datagram(data)
        t2 = clock()
        due = False
        for m in msgs:
            due = v.on_plant(m, now_s) or due
        t3 = clock()
        if due:
            v.control_tick(now_s)
        t4 = clock()
        reply = plant_codec.parse_datagram(v.last_actuator)[0]
        t5 = clock()
        plant.command(reply)
        t6 = clock()
        if fused:
            framed = plant.advance_framed(plant_port)
        else:
            plant.advance()
        t7 = clock()
        if k >= skip:
            ts = sent_at[0] if due else t3
            for i, d in enumerate((t1 - t0, t5 - t4, t6 - t5, t7 - t6, t2 - t1, t3 - t2,
                                   ts - t3, t4 - ts)):
                sums[i] += d
    assert v.flight.x[5] > 1.0, "the vehicle did not take off"
print(json.dumps([s / (ticks - skip) / 1e3 for s in sums]))
"""


def tree_pieces(path: Path, ticks: int) -> list[float]:
    """The tree's mean microseconds per piece (PIECES' order), in a process of its own."""
    env = {**os.environ, "PYTHONPATH": str(path.resolve())}
    out = subprocess.run([sys.executable, "-c", TICK_SNIPPET, str(ticks), str(SKIP_TICKS)],
                         cwd=path, env=env, capture_output=True, text=True, timeout=600,
                         check=True)
    return [float(v) for v in json.loads(out.stdout.strip().splitlines()[-1])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=PATH")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=5000)
    a = ap.parse_args()
    trees = [(name, Path(p)) for name, p in (t.split("=", 1) for t in a.tree)]
    runs: dict[str, list[list[float]]] = {name: [] for name, _ in trees}
    for r in range(a.repeat):  # interleaved: the machine's state changes over minutes
        # ... and in turn first and last: a run right after another ran faster here (every
        # piece, the same code in both trees), so a fixed order favoured the tree after
        for name, path in (trees if r % 2 == 0 else trees[::-1]):
            runs[name].append(tree_pieces(path, a.ticks))
    med = {name: [statistics.median(r[i] for r in rs) for i in range(len(PIECES))]
           for name, rs in runs.items()}
    print("| piece (us, median of " + str(a.repeat) + ") | "
          + " | ".join(name for name, _ in trees) + " |")
    print("|---|" + "---:|" * len(trees))
    for i, piece in enumerate(PIECES):
        print(f"| {piece} | " + " | ".join(f"{med[n][i]:.2f}" for n, _ in trees) + " |")
    for side in ("plant", "fc"):
        rows = [i for i, p in enumerate(PIECES) if p.startswith(side)]
        print(f"| {side}: sum | " + " | ".join(f"{sum(med[n][i] for i in rows):.2f}"
                                             for n, _ in trees) + " |")


if __name__ == "__main__":
    main()
