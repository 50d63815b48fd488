"""Each FC boot logs to a file of its own (fc.process.boot_log_path): two boots in the same
second (a quick restart or reboot) no longer share one, whose stamps would date the second
boot's records by the first's clock."""

from __future__ import annotations

import time
from pathlib import Path

from fc.process import MAX_BOOTS_PER_SECOND, boot_log_path

NOW = time.struct_time((2026, 12, 25, 5, 14, 56, 4, 359, 0))


def test_the_first_boot_of_a_second_has_the_plain_name(tmp_path: Path) -> None:
    assert boot_log_path(tmp_path, 1, NOW) == tmp_path / "fc-20261225-051456-1.tlog"
    (tmp_path / "fc-20261225-051456-2.tlog").touch()  # another vehicle's
    assert boot_log_path(tmp_path, 1, NOW).name == "fc-20261225-051456-1.tlog"


def test_later_boots_of_the_same_second_get_new_names_that_sort_after(tmp_path: Path) -> None:
    names = []
    for _ in range(4):
        p = boot_log_path(tmp_path, 1, NOW)
        assert not p.exists()
        p.write_bytes(b"x")
        names.append(p.name)
    assert names == ["fc-20261225-051456-1.tlog", "fc-20261225-051456-1_02.tlog",
                     "fc-20261225-051456-1_03.tlog", "fc-20261225-051456-1_04.tlog"]
    later = time.struct_time((2026, 12, 25, 5, 14, 57, 4, 359, 0))
    names.append(boot_log_path(tmp_path, 1, later).name)
    assert sorted(names) == names  # the log list's order (name order) is the boots' order


def test_past_the_bound_a_name_is_still_new(tmp_path: Path) -> None:
    for _ in range(MAX_BOOTS_PER_SECOND):
        boot_log_path(tmp_path, 1, NOW).touch()
    p = boot_log_path(tmp_path, 1, NOW)
    assert not p.exists() and p.name.startswith("fc-20261225-051456-1_")
