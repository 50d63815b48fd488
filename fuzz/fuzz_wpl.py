"""Fuzz target "wpl": arbitrary bytes as a WPL 110 `.waypoints` file (missions.wpl.read_wpl,
via missions.read_mission_file).

Either the file parses to a mission that validates (missions.validate) with a usable home,
and writing it back (wpl_text) and reading that again gives the same mission and home; or
the reader raises MissionError. Any other exception is a crash.
"""

from __future__ import annotations

import sys

import atheris

from fuzz._support import Scratch, instrumented, same_mission

with instrumented(__name__ == "__main__"):
    from missions import read_mission_file
    from missions.model import MissionError
    from missions.validate import home_error, validate_mission
    from missions.wpl import wpl_text

SCRATCH = Scratch()


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    path = SCRATCH.write("input.waypoints", data)
    try:
        mission, home = read_mission_file(path)
    except MissionError:
        return
    validate_mission(mission)  # raises (a crash) if the reader let a bad mission through
    assert home is None or home_error(home) is None, f"home {home} accepted"
    again = SCRATCH.write("again.waypoints", wpl_text(mission, home).encode())
    mission2, home2 = read_mission_file(again)
    assert same_mission(mission, mission2), f"round trip changed {mission} to {mission2}"
    assert home2 == home, f"round trip changed home {home} to {home2}"


def main() -> None:
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
