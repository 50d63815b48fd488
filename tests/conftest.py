"""Shared fixtures. The numba kernels are compiled (or loaded from numba's on-disk cache) once
per test session, here, rather than inside whichever test happens to run first."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def kernels_warm() -> None:
    from common.parameters import PAPER_PSO_K, PAPER_PSO_LAMBDA
    from groundstation.scenarios import hover
    from groundstation.sim import evaluate_batch, simulate

    g = np.array(PAPER_PSO_LAMBDA + PAPER_PSO_K)
    scn = hover(duration_s=0.1)
    simulate(scn, g)
    evaluate_batch(scn, g[None, :])
