"""The short soak (issue 26, item 4): bench/soak.py for three minutes with every fault of
the hour but the plant killed in the air: ground stations (pymavlink, MAVSDK, MAVProxy)
coming and going, the fuzzer and the fault proxy on all along, the plant killed on the
ground once, the state dir's disk full once. The hour, and its slopes, are bench/RESULTS.md's:
three minutes cannot show a 1 %/h slope under the warm-up."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from groundstation.sitl.runner import ROOT

pytestmark = [pytest.mark.soak, pytest.mark.timeout(330),
              pytest.mark.usefixtures("kernels_warm")]

_spec = importlib.util.spec_from_file_location("soak", ROOT / "bench" / "soak.py")
assert _spec is not None and _spec.loader is not None
soak = importlib.util.module_from_spec(_spec)
sys.modules["soak"] = soak  # its dataclasses look their module up there
_spec.loader.exec_module(soak)


def test_three_minutes_of_churn_and_faults(tmp_path: Path) -> None:
    s = soak.soak(tmp_path / "soak", minutes=2.8, seed=3, minute_s=30.0)
    done = s["done"]
    assert s["unfaulted"] >= 2 and done["unfaulted_flights_all_completed"], s["failed"]
    assert done["stores_intact"], s["stores"]
    assert done["no_traceback"], s["tracebacks"]
    assert done["jitter_p99_within_goal"], s["ticks"]
    events = [e for r in soak.json_rows(tmp_path / "soak") for e in r["events"]]
    assert "plant killed on the ground" in events and "disk full" in events, events
    # The disk full: the FC said so, kept what it had, and stored again after the reboot.
    assert any("No space left" in t or "disk full" in t for t in s["disk_fill"]["texts"])
    assert s["visits"]["started"] >= 10 and s["visits"]["heard"] >= s["visits"]["started"] - 2
    assert s["fuzz_packets"] > 1000
    # No descriptor leak over the run: the FC's count at the end within 2 of the first.
    fds = [r["fc_fds"] for r in soak.json_rows(tmp_path / "soak")]
    assert max(fds) - fds[0] <= 2, fds
