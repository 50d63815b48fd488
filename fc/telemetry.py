"""Telemetry observers of the FC process (issue 6: Zenoh fan-out).

``add_arguments`` adds the command-line options; ``observers`` builds the observers the
options ask for (fc.__main__.Observer protocol). With telemetry off there are none.
"""

from __future__ import annotations

import argparse
from typing import Any


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--telemetry", default="off", choices=("off",),
                    help="telemetry fan-out (off)")


def observers(args: argparse.Namespace, proc: Any) -> list[Any]:
    return []
