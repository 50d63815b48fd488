"""Shared fixtures. The numba kernels are compiled (or loaded from numba's on-disk cache) once
per test session, here, rather than inside whichever test happens to run first."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

# Tests under these folders start real processes (or real fuzzers); `pytest -m "not process"`
# runs the rest: the pure core and the protocol logic over the in-memory link.
_PROCESS_DIRS = ("process", "fuzz")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if Path(item.fspath).parent.name in _PROCESS_DIRS:
            item.add_marker(pytest.mark.process)


@pytest.fixture(scope="session")
def kernels_warm() -> None:
    from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
    from groundstation.tuning.scenarios import hover
    from groundstation.tuning.sim import evaluate_batch, simulate

    g = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
    scn = hover(duration_s=0.1)
    simulate(scn, g)
    evaluate_batch(scn, g[None, :])
