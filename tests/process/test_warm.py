"""groundstation.warm: the install's compile step runs every kernel group and says so."""

from __future__ import annotations

import re

import pytest

from groundstation import warm

SAID = re.compile(r"compiling (.+) kernels \.\.\. \d+\.\d s")


@pytest.mark.timeout(960)  # cold, the groups compile for minutes; after `make`, seconds
def test_every_kernel_group_compiles_and_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    assert warm.main() == 0
    first, *said, last = capsys.readouterr().out.splitlines()
    assert all(name in first for name in warm.GROUPS)
    ended = [m.group(1) for m in map(SAID.fullmatch, said) if m]
    assert len(ended) == len(said) and sorted(ended) == sorted(warm.GROUPS)
    assert last.startswith("kernels compiled and cached in ")
