"""The one numba decorator of the project's kernels, so every kernel compiles the same way.

``cache=True``: compiled code is kept on disk beside the sources, so the JIT cost is paid
once per checkout, not once per process. ``error_model="numpy"``: a division by zero gives
inf/NaN as in numpy instead of a Python exception check on every division (the rollouts
detect non-finite states themselves). fastmath is limited to flags that keep NaN and inf
semantics ("afn": approximate math functions, "contract": fused multiply-add), so
divergence detection with math.isfinite stays valid.
"""

from __future__ import annotations

from typing import Any

from numba import njit

_FLAGS: dict[str, Any] = {"cache": True, "error_model": "numpy",
                          "fastmath": {"afn", "contract"}}


def kernel(fn: Any) -> Any:
    """Compile ``fn`` as a project kernel (serial)."""
    return njit(**_FLAGS)(fn)


def noalloc_kernel(fn: Any) -> Any:
    """Compile ``fn``, which allocates no array, without numba's reference counting (NRT).

    In a hot loop the counting costs more than the arithmetic: every array view, even one
    taken once per call (``work[0]``), is an atomic increment and decrement (bench/RESULTS.md
    has the figures). Such a kernel fails to compile if it ever allocates, so the rule is
    checked."""
    flags: dict[str, Any] = {"_nrt": False, **_FLAGS}  # numba option without a type stub
    return njit(**flags)(fn)


def inline_kernel(fn: Any) -> Any:
    """A small kernel inlined into its callers."""
    return njit(inline="always", **_FLAGS)(fn)


def parallel_kernel(fn: Any) -> Any:
    """A kernel whose ``prange`` loops run on all cores."""
    return njit(parallel=True, **_FLAGS)(fn)
