"""Fuzz target "validate": missions built in code from hostile numbers, through
missions.validate (normalise_item, item_error, validate_mission, home_error) and both
writers.

validate_mission returns or raises MissionError, nothing else, and agrees with item_error
item by item; a mission it takes can be written as `.plan` and as WPL 110 and read back
unchanged, with any home home_error takes (a home it refuses makes the writers refuse too).
"""

from __future__ import annotations

import dataclasses
import sys

import atheris

from fuzz._support import Scratch, hostile_float, hostile_int, instrumented, same_mission

with instrumented(__name__ == "__main__"):
    from missions.model import SUPPORTED_COMMANDS, MissionError, MissionItem
    from missions.plan import plan_text, read_plan
    from missions.validate import home_error, item_error, normalise_item, validate_mission
    from missions.wpl import read_wpl, wpl_text

SCRATCH = Scratch()
COMMANDS = (*SUPPORTED_COMMANDS, 0, 17, 19, 183, 65535)
ANGLES = (47.397742, 8.545594, -47.0, 360.0, -1.0, 3.0)
MAX_ITEMS = 12


def _item(fdp: atheris.FuzzedDataProvider) -> MissionItem:
    values = [hostile_float(fdp, ANGLES) for _ in range(7)]
    return MissionItem(hostile_int(fdp, 0, 65535, COMMANDS),
                       hostile_int(fdp, 0, 255, (3, 6, 2, 0)), *values,
                       autocontinue=fdp.ConsumeIntInRange(0, 7) != 0)


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    fdp = atheris.FuzzedDataProvider(data)
    home = (hostile_float(fdp, ANGLES), hostile_float(fdp, ANGLES), hostile_float(fdp, ANGLES))
    raw = [_item(fdp) for _ in range(fdp.ConsumeIntInRange(0, MAX_ITEMS))]
    mission = tuple(normalise_item(i) if fdp.ConsumeBool() else i for i in raw)
    for item in mission:
        assert normalise_item(normalise_item(item)) == normalise_item(item) or \
            same_mission([normalise_item(normalise_item(item))], [normalise_item(item)]), \
            f"normalise_item is not idempotent on {item}"
    problems = [item_error(i) for i in mission]
    try:
        validate_mission(mission)
    except MissionError:
        assert not mission or any(p is not None for p in problems), \
            f"validate_mission refused a mission item_error takes: {mission}"
        return
    assert mission and all(p is None for p in problems), f"took {mission}: {problems}"
    home_ok = home_error(home) is None
    for text, read, name in ((plan_text, read_plan, "m.plan"), (wpl_text, read_wpl, "m.txt")):
        try:
            written = text(mission, home)
        except MissionError:
            assert not home_ok, f"{text.__name__} refused {mission} with home {home}"
            written = text(mission, None)
        else:
            assert home_ok, f"{text.__name__} wrote home {home} that home_error refuses"
        back, home2 = read(SCRATCH.write(name, written.encode()))
        want = tuple(normalise_item(i) for i in mission)
        assert same_mission(back, want), f"{name}: {mission} came back as {back}"
        if home_ok and home2 is not None:
            assert home2 == home, f"{name}: home {home} came back as {home2}"
    assert dataclasses.is_dataclass(mission[0])


def main() -> None:
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
