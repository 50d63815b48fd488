"""The one numba decorator of the project's kernels, so every kernel compiles the same way.

``cache=True``: compiled code is kept on disk beside the sources, so the JIT cost is paid
once per checkout, not once per process. ``error_model="numpy"``: a division by zero gives
inf/NaN as in numpy instead of a Python exception check on every division (the rollouts
detect non-finite states themselves). fastmath is limited to flags that keep NaN and inf
semantics ("afn": approximate math functions, "contract": fused multiply-add), so
divergence detection with math.isfinite stays valid.

A kernel called (not inlined) from other kernels is compiled once per value of each
constant argument it is passed (numba types a constant as a literal): give it run-time
ints, ``np.int64(AX_PHI)``, through an inline wrapper (``fc.core.control._axis_law``,
``common.mavlink.compiled.frame_into``). ``bench/compile_times.py`` counts the copies.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numba.extending import overload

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


# No fastmath: numba then calls the same libm as CPython's math, so a kernel's numbers are
# those of the same code run by Python, bit for bit (the wire's fields, common.hil).
_EXACT_FLAGS: dict[str, Any] = {"cache": True, "error_model": "numpy"}


def exact_kernel(fn: Any) -> Any:
    """Compile ``fn`` without fastmath and without NRT (it allocates no array): its results
    are those of ``fn`` run by Python, to the bit."""
    flags: dict[str, Any] = {"_nrt": False, **_EXACT_FLAGS}
    return njit(**flags)(fn)


def exact_function(fn: Any) -> Any:
    """An exact kernel's callee compiled once and called, not inlined: numba's inlining
    copies the callee into every call site, and the packet framer inlined five times into
    the plant's step tripled that kernel's compile time (14 s against 5 s, cold)."""
    flags: dict[str, Any] = {"_nrt": False, **_EXACT_FLAGS}
    return njit(**flags)(fn)


def exact_twin(fn: Any) -> Any:
    """The compiled twin of a pure-math Python function (math calls only), inlined into the
    exact kernels that call it: one definition for Python callers and kernels alike."""
    return njit(inline="always", **_EXACT_FLAGS)(fn)


@overload(math.fmod)
def _math_fmod(x: Any, y: Any) -> Any:
    """math.fmod in kernels (numba has no own): C's fmod, as CPython's; it is exact."""
    def impl(x: Any, y: Any) -> Any:  # the same parameters as the typing function's
        return np.fmod(x, y)
    return impl
