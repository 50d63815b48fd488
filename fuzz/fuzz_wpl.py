"""Fuzz target "wpl": arbitrary bytes as a WPL 110 `.waypoints` file (missions.wpl.read_wpl,
via missions.read_mission_file).

Either the file parses to a mission that validates (missions.validate) with a usable home,
and writing it back (wpl_text) and reading that again gives the same mission and home; or
the reader raises MissionError. Any other exception is a crash.
"""

from __future__ import annotations

import sys

import atheris

from fuzz._support import Scratch, instrumented, mission_file_round_trip

with instrumented(__name__ == "__main__"):
    import missions.validate  # noqa: F401 (instrumented: the check calls it)
    from missions import read_mission_file  # noqa: F401 (instrumented: the check calls it)
    from missions.wpl import wpl_text

SCRATCH = Scratch()


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    mission_file_round_trip(SCRATCH, data, ".waypoints", wpl_text)


def main() -> None:
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
