"""Which options a command line gave, as opposed to the defaults argparse filled in: what the
launchers and the FC need to refuse an option that would go unused in the combination
given (issue 24: no option silently unused), with a message naming it."""

from __future__ import annotations

import argparse
import copy
from collections.abc import Sequence


class OptionUnused(ValueError):
    """An option given that would do nothing in the combination given; the message names it
    and says why (the commands: error, exit 2)."""


def given_options(ap: argparse.ArgumentParser, argv: Sequence[str] | None) -> set[str]:
    """The ``dest`` of every option ``argv`` gives (subcommands' too), by parsing it again
    with every default suppressed."""
    probe = copy.deepcopy(ap)
    _suppress_defaults(probe)
    return set(vars(probe.parse_args(argv)))


def _suppress_defaults(ap: argparse.ArgumentParser) -> None:
    ap._defaults.clear()  # set_defaults values (func=...)
    for act in ap._actions:
        if isinstance(act, argparse._SubParsersAction):
            for sub in act.choices.values():
                _suppress_defaults(sub)
        elif act.option_strings:
            act.default = argparse.SUPPRESS


def flag(dest: str) -> str:
    """The option of ``dest`` as a user types it (``zenoh_listen`` -> ``--zenoh-listen``:
    the project's options are all named so)."""
    return "--" + dest.replace("_", "-")
