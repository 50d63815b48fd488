"""groundstation.warm: the install's compile step runs every kernel group and says so."""

from __future__ import annotations

import re
import threading
import time

import pytest

from groundstation import warm

SAID = re.compile(r"compiling (.+) kernels \.\.\. \d+\.\d s")
TICK = re.compile(r"still compiling \.\.\. \d+ s")  # every warm.TICK_S while it compiles


@pytest.mark.timeout(960)  # cold, the groups compile for minutes; after `make`, seconds
def test_every_kernel_group_compiles_and_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    assert warm.main() == 0
    first, *said, last = [line for line in capsys.readouterr().out.splitlines()
                          if not TICK.fullmatch(line)]
    assert all(name in first for name in warm.GROUPS)
    ended = [m.group(1) for m in map(SAID.fullmatch, said) if m]
    assert len(ended) == len(said) and sorted(ended) == sorted(warm.GROUPS)
    assert last.startswith("kernels compiled and cached in ")


def test_a_long_compile_says_it_is_still_compiling(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(warm, "TICK_S", 0.05)
    done = threading.Event()
    ticker = threading.Thread(target=warm._ticker, args=(time.perf_counter(), done))
    ticker.start()
    time.sleep(0.3)
    done.set()
    ticker.join(5.0)
    lines = capsys.readouterr().out.splitlines()
    assert not ticker.is_alive() and len(lines) >= 2 and all(map(TICK.fullmatch, lines))
