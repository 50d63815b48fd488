"""Missions back to back on one vehicle with plain pymavlink (issue 26), by the code of
bench/missions_back_to_back.py (its run of a hundred is in bench/RESULTS.md): px4-gazebo
sensors and the EKF, lockstep unpaced; each mission armed only once SYS_STATUS says the
pre-arm check is healthy, and every ARM then accepted; every mission completed (finished,
landed, disarmed at home); the vehicle ready again within 2 s of each landing."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import missions_back_to_back as b2b

pytestmark = [pytest.mark.timeout(400), pytest.mark.usefixtures("kernels_warm")]
MISSIONS = 5


def test_five_missions_back_to_back_each_armed_when_ready(tmp_path: Path) -> None:
    flown = b2b.fly_missions(tmp_path, MISSIONS, ["--unpaced"])
    print(b2b.summary(flown))
    assert len(flown) == MISSIONS
    assert all(f.completed for f in flown), [f.texts for f in flown]
    assert not [f.refusals for f in flown if f.refusals]
    # After each landing (not the first: that waits for the boot's alignment) ready again
    # within the 2 s (wall; the pair runs faster than real time).
    assert max(f.ready_wait_s for f in flown[1:]) < 2.0
