"""Each FC boot logs to a file of its own (fc.process.boot_log_path): two boots in the same
second (a quick restart or reboot) no longer share one, whose stamps would date the second
boot's records by the first's clock."""

from __future__ import annotations

import time
from pathlib import Path

from fc.process import MAX_BOOTS_PER_SECOND, boot_log_path

NOW = time.struct_time((2026, 12, 25, 5, 14, 56, 4, 359, 0))


def test_the_first_boot_of_a_second_has_the_plain_name(tmp_path: Path) -> None:
    (tmp_path / "fc-20261225-051456-2.tlog").write_bytes(b"vehicle 2")  # another vehicle's
    p = boot_log_path(tmp_path, 1, NOW)
    assert p == tmp_path / "fc-20261225-051456-1.tlog"
    assert p.exists() and p.stat().st_size == 0  # taken: no other boot gets this name
    assert (tmp_path / "fc-20261225-051456-2.tlog").read_bytes() == b"vehicle 2"


def test_later_boots_of_the_same_second_get_new_names_that_sort_after(tmp_path: Path) -> None:
    names = []
    for k in range(4):
        p = boot_log_path(tmp_path, 1, NOW)
        assert p.stat().st_size == 0  # new, not an earlier boot's
        p.write_bytes(f"boot {k}".encode())
        names.append(p.name)
    assert names == ["fc-20261225-051456-1.tlog", "fc-20261225-051456-1_02.tlog",
                     "fc-20261225-051456-1_03.tlog", "fc-20261225-051456-1_04.tlog"]
    later = time.struct_time((2026, 12, 25, 5, 14, 57, 4, 359, 0))
    names.append(boot_log_path(tmp_path, 1, later).name)
    assert sorted(names) == names  # the log list's order (name order) is the boots' order
    assert [(tmp_path / n).read_bytes() for n in names[:4]] == [b"boot 0", b"boot 1",
                                                                b"boot 2", b"boot 3"]


def test_past_the_bound_a_name_is_still_new_and_sorts_last(tmp_path: Path) -> None:
    names = [boot_log_path(tmp_path, 1, NOW).name for _ in range(MAX_BOOTS_PER_SECOND)]
    assert names[-1] == f"fc-20261225-051456-1_{MAX_BOOTS_PER_SECOND}.tlog"
    more = [boot_log_path(tmp_path, 1, NOW).name for _ in range(2)]
    assert len(set(names + more)) == len(names) + 2
    assert sorted(names + more) == names + more
