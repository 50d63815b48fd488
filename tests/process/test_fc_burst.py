"""The FC's compiled lockstep loop (fc.vehicle.burst) and the plant's (sim_plant.burst)
against the Python loops: `quad-sitl fly` both ways, the FC's log the same record for
record (sim time, type, payload), and the compiled run's plain ticks in its loops."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from common.mavlink.tlog import read_tlog
from groundstation.sitl import runner
from tests.sitl_helpers import PSO

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
pytestmark = [pytest.mark.timeout(300), pytest.mark.usefixtures("kernels_warm")]

FLIGHTS = {
    # The paper's loop and disturbance on the truth: a mission to a landing.
    "circle_land": ("circle_land", "--disturbance", "paper", "--lockstep-wait", "spin"),
    # PX4's envelope at a sharp corner in turbulence, the pair asleep in their waits.
    "corner": (str(MISSIONS / "corner.plan"), "--loop", "envelope", "--turbulence", "light",
               "--wind", "2,1,0", "--lockstep-wait", "block"),
}


def fly(tmp: Path, name: str, loop: str) -> tuple[list[tuple[int, int, bytes]], str]:
    """The FC's log of the flight (sim us from its first record, message id, payload) up to
    its disarm, and what the FC said on stderr."""
    rep = tmp / f"{name}-{loop}"
    done = runner.run(["groundstation.sitl.launcher", "fly", *FLIGHTS[name], "--gains",
                       str(PSO), "--report", str(rep), "--lockstep-loop", loop], 200)
    assert done.returncode == 0, done.stdout + done.stderr
    (tlog,) = (rep / "sitl" / "vehicle1" / "logs").glob("*.tlog")
    records = [(t_us, m.get_msgId(), bytes(m.get_payload())) for t_us, m in read_tlog(tlog)]
    t0 = records[0][0]
    return [(t - t0, i, p) for t, i, p in records], \
        (rep / "sitl" / "vehicle1" / "fc1.stderr").read_text()


def ticks_said(stderr: str) -> tuple[int, int]:
    m = re.search(r"fc: lockstep ticks: (\d+) in the compiled loop, (\d+) in Python", stderr)
    assert m is not None, stderr
    return int(m.group(1)), int(m.group(2))


@pytest.mark.parametrize("name", sorted(FLIGHTS))
def test_the_compiled_loops_fly_the_flight_the_python_loops_fly(tmp_path: Path,
                                                                name: str) -> None:
    py_log, py_err = fly(tmp_path, name, "python")
    c_log, c_err = fly(tmp_path, name, "compiled")
    # The same to the last record both have: after the disarm the FC ticks on until it is
    # stopped, a wall-clock moment.
    n = min(len(py_log), len(c_log))
    assert n > 40_000
    first = next((i for i in range(n) if py_log[i] != c_log[i]), None)
    assert first is None, (first, py_log[first][:2], c_log[first][:2])
    compiled, in_python = ticks_said(c_err)
    assert compiled > 0.8 * (compiled + in_python), c_err
    assert ticks_said(py_err)[0] == 0
