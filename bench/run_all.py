"""Run every benchmark in turn (`make bench`); each prints its figures, which go into
bench/RESULTS.md with the command that produced them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_core.py", "bench_sitl.py", "bench_tune.py", "compare_peers.py"]


def main() -> int:
    failed = []
    for name in SCRIPTS + sorted(p.name for p in HERE.glob("bench_*.py")
                                 if p.name not in SCRIPTS):
        print(f"== {name}", flush=True)
        rc = subprocess.call([sys.executable, str(HERE / name)], cwd=HERE.parent,
                             env={"PYTHONPATH": str(HERE.parent), **__import__("os").environ})
        if rc:
            failed.append(name)
    if failed:
        print("failed: " + ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
