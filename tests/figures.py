"""Figures the fault and fuzz tests measure, appended to tests/out/figures.jsonl so that
bench/RESULTS.md can quote them with the command that produced them."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

OUT = Path(__file__).resolve().parent / "out" / "figures.jsonl"


def record(name: str, **values: Any) -> None:
    OUT.parent.mkdir(exist_ok=True)
    with OUT.open("a") as f:
        f.write(json.dumps({"test": name, "at": time.strftime("%Y-%m-%d %H:%M:%S"),
                            **values}) + "\n")
