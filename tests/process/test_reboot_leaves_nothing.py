"""A reboot leaves nothing of the old boot behind (issue 26): an FC in real time with its
Zenoh session on (as the soak and `quad-sitl up` run it) is rebooted on the ground a few
times; after each, the old boot's objects are freed before the new one starts (the FC says
so if they are not: "previous boot still held"), and its open file descriptors are the
same. Before, the old boot was kept by the signal handlers' closures and by zenoh's hold on
the queryables' callbacks: the soak's RSS grew 15 MB (the tick record) at some reboots and
its fds by one at each. The freed heap goes back to the system (malloc_trim): the RSS at
which each reboot ends is the same."""

from __future__ import annotations

import re
from pathlib import Path

import psutil
import pytest

from bench.missions_back_to_back import Gcs, free_udp_port, wait_ready
from bench.reboot_ready import ZENOH_ON, reboot_times
from groundstation.sitl.launcher import Sitl

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
REBOOTS = 4


def test_reboots_in_real_time_free_the_old_boot_and_keep_the_fds(tmp_path: Path) -> None:
    port = free_udp_port()
    with Sitl(tmp_path, ["--realtime"], sensors="px4-gazebo", estimator="ekf") as sitl:
        v = sitl.add_vehicle(1, f"127.0.0.1:{port}", "none", fc_args=[*ZENOH_ON, "--realtime"])
        fc = psutil.Process(v["fc"].pid)
        gcs = Gcs(port)
        try:
            wait_ready(gcs, 30.0)
            fds = [fc.num_fds()]
            for _ in range(REBOOTS):
                reboot_times(gcs)  # ready again (or it raises)
                fds.append(fc.num_fds())
        finally:
            gcs.close()
        assert fc.pid == v["fc"].pid and fc.is_running()
    said = (tmp_path / "vehicle1" / "fc1.stderr").read_text()
    assert said.count("fc: rebooting") == REBOOTS, said[-2000:]
    assert "previous boot still held" not in said, said[-2000:]
    assert len(set(fds)) == 1, fds
    # The freed boot's heap is handed back: the RSS each reboot ends at is the same. Before
    # malloc_trim, glibc kept the 15 MB tick record of every boot after the first resident.
    after = [float(m) for m in re.findall(r"-> ([0-9.]+) MiB after malloc_trim", said)]
    assert len(after) == REBOOTS and max(after) - min(after) < 2.0, after
