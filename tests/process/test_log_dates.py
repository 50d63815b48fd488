"""The FC's on-board .tlog is dated (issue 24): a log from `quad-sitl up` shows today's date
in pymavlink's own mavlogdump.py, and its record stamps are the wall clock at the flight's
start plus simulated time (common.mavlink.TlogWriter's ``epoch_us``), so a lockstep log keeps
its order and its spacing (the control ticks are CTRL_RATE_HZ apart in the stamps exactly as
in sim time). The project's own reader still gives sim seconds
(tests/unit/test_tlog_writer.py: its status texts too)."""

from __future__ import annotations

import datetime
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from fc.core import flightlog
from groundstation.sitl.compare import read_flight_log
from tests.process.test_sitl_up import start_up, stop_up
from tests.sitl_helpers import ROOT

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
FLY_WALL_S = 4.0


def _fly(tmp_path: Path) -> tuple[Path, float, float]:
    """`quad-sitl up` at 4x for FLY_WALL_S; (its FC's log, wall time before, after)."""
    api = ml.UdpLink(bind=("127.0.0.1", 0))  # a free port, nobody listening
    api_port = api.port
    api.close()
    before = time.time()
    proc, lines = start_up("--gains", str(ROOT / "missions/gains/paper-pso.parm"), "--speed",
                           "4", "--gcs-target", "none", "--api-base", str(api_port),
                           "--state-dir", str(tmp_path))
    try:
        logs = [m.group(1) for line in lines if (m := re.search(r"; log (\S+);", line))]
        assert len(logs) == 1, "".join(lines)
        time.sleep(FLY_WALL_S)
    finally:
        stop_up(proc)
    return Path(logs[0]), before, time.time()


def test_tlog_is_dated_in_mavlogdump_and_keeps_sim_spacing(tmp_path: Path) -> None:
    log, before, after = _fly(tmp_path)
    out = subprocess.run([sys.executable, str(MAVLOGDUMP), "--types", "DEBUG_FLOAT_ARRAY",
                          str(log)], capture_output=True, text=True, timeout=120, check=True)
    lines = [ln for ln in out.stdout.splitlines() if "DEBUG_FLOAT_ARRAY" in ln]
    assert len(lines) > 100, out.stdout[:2000]
    # mavlogdump prints each record's stamp as local time: "2026-12-23 23:40:01.23: ..."
    days = {datetime.date.fromtimestamp(t).isoformat() for t in (before, after)}
    first_day, last_day = lines[0][:10], lines[-1][:10]
    assert first_day in days and last_day in days, (lines[0][:40], days)
    stamp = datetime.datetime.strptime(lines[0].split(": ", 1)[0],
                                       "%Y-%m-%d %H:%M:%S.%f").timestamp()
    assert before - 1.0 <= stamp <= after, (stamp, before, after)  # the flight's start
    # The stamps minus the records' sim time: one constant, the flight's start (lockstep
    # order and spacing kept). pymavlink's reader, as mavlogdump reads them.
    from pymavlink import mavutil  # the user's tool, imported in the test only

    mlog = mavutil.mavlink_connection(str(log), dialect="common")
    offsets, stamps = [], []
    while (m := mlog.recv_msg()) is not None:
        if m.get_type() == "DEBUG_FLOAT_ARRAY" and m.name == flightlog.RECORD_NAME:
            stamps.append(m._timestamp)
            offsets.append(m._timestamp - m.time_usec * 1e-6)
    assert len(stamps) > 100
    assert max(offsets) - min(offsets) < 5e-6, (min(offsets), max(offsets))
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert before - 1.0 <= offsets[0] <= after
    # The project's reader: the records' times are sim seconds from 0, as before.
    flown = read_flight_log(log)
    assert flown.t_s[0] == 0.0 and 4.0 < flown.t_s[-1] < 4 * FLY_WALL_S + 8.0
    print(f"\n{len(stamps)} control records dated {first_day} from "
          f"{lines[0].split(': ', 1)[0][11:]}; {flown.t_s[-1]:.1f} s sim; stamp - sim time spread "
          f"{(max(offsets) - min(offsets)) * 1e6:.2f} us")
