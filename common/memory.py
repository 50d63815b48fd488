"""What this process holds in memory, and handing freed heap back to the system.

A reboot of the FC (fc/process.py) builds a new boot in the same process; the old boot's
objects are freed, but glibc keeps freed chunks in its arenas (one per thread that
allocated, and a reboot replaces the FC's threads), so the resident size can step up at a
reboot with nothing leaked. ``malloc_trim(0)`` returns the free pages of every arena.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import cache
from typing import Any


def rss_mib() -> float:
    """Resident set size of this process (MiB), from /proc; NaN where there is no /proc."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


@cache
def _libc() -> Any:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    libc = ctypes.CDLL(name)
    return libc if hasattr(libc, "malloc_trim") else None  # glibc only


def release_freed_heap() -> str:
    """Return the heap's free pages to the system; says what it did, in one line."""
    before = rss_mib()
    libc = _libc()
    if libc is None:
        return f"RSS {before:.1f} MiB (no malloc_trim: not glibc)"
    libc.malloc_trim(0)
    return (f"RSS {before:.1f} -> {rss_mib():.1f} MiB after malloc_trim, "
            f"{sys.getallocatedblocks()} Python blocks")
