"""The FC's telemetry command-line options (fc.telemetry reads them), declared once so a
launcher (quad-sitl up) can take the same options and pass them on to each FC.

``add_arguments`` adds them to a parser; ``forward_argv`` turns parsed values back into FC
arguments. No zenoh import: only the option helpers of common.telemetry.
"""

from __future__ import annotations

import argparse

from common.argv import OptionUnused, flag

# Layout "both" (the default): the tick sample at the control rate, and each per-tick
# stream on its own docs/architecture.md section 10 key (uav/<sysid>/telem/attitude ...) for plain
# Zenoh clients, one tick in STREAM_DECIMATE (50 Hz at 500 Hz).
STREAM_DECIMATE = 10


def add_arguments(ap: argparse.ArgumentParser, telemetry: str = "off") -> None:
    """The FC's telemetry options; ``telemetry``: the default of ``--telemetry`` (the FC:
    off; quad-sitl up: zenoh)."""
    from common import telemetry as tm

    g = ap.add_argument_group("telemetry (Zenoh fan-out)")
    g.add_argument("--telemetry", default=telemetry, choices=("off", "zenoh"),
                   help="telemetry fan-out (default %(default)s)")
    tm.add_arguments(g, lease_ms=1000)
    g.add_argument("--telem-decimate", default="",
                   help="per-tick stream rates, NAME=N publishes one tick in N (0 = off), "
                        "e.g. all=1,rotor_cmd=5; streams: attitude position reference "
                        "smc_error smc_surface smc_terms rotor_cmd mode")
    g.add_argument("--telem-queue", type=int, default=8192,
                   help="items held for the publisher thread before dropping (default "
                        "%(default)s)")
    g.add_argument("--telem-layout", default="both", choices=tm.LAYOUTS,
                   help="per-tick streams as one sample per tick on uav/<sysid>/telem/tick "
                        "(tick), one sample per stream on its own key (streams), or both "
                        "(default: the tick sample every tick, the per-stream keys one tick "
                        "in --telem-stream-decimate)")
    g.add_argument("--telem-stream-decimate", type=int, default=STREAM_DECIMATE,
                   help="layout both: the per-stream keys (uav/<sysid>/telem/attitude ...) "
                        "carry one tick in N of what the tick sample carries (default "
                        "%(default)s: 50 Hz at 500 Hz)")
    g.add_argument("--telem-express", action="store_true",
                   help="send each sample at once instead of batching (zenoh express)")


def forward_argv(a: argparse.Namespace, instance: int = 0) -> list[str]:
    """These options, as parsed by a launcher that also called ``add_arguments`` (quad-sitl
    up), back into FC command-line arguments; vehicle ``instance`` (0-based) listens on the
    given ports + instance. Empty with telemetry off."""
    from common import telemetry as tm

    if a.telemetry == "off":
        return []
    ap = argparse.ArgumentParser(add_help=False)
    add_arguments(ap)
    out: list[str] = []
    for act in ap._actions:
        if not act.option_strings:
            continue
        value = getattr(a, act.dest)
        if act.nargs == 0:  # a flag
            out += [act.option_strings[0]] if value else []
            continue
        if act.dest == "zenoh_listen":
            value = tm.offset_endpoints(value, instance)
        out += [act.option_strings[0], str(value)]
    return out


def option_dests() -> tuple[str, ...]:
    """The dests of the options that act only with telemetry on (all but --telemetry)."""
    ap = argparse.ArgumentParser(add_help=False)
    add_arguments(ap)
    return tuple(act.dest for act in ap._actions
                 if act.option_strings and act.dest != "telemetry")


def refuse_unused(a: argparse.Namespace, given: set[str]) -> None:
    """OptionUnused for a telemetry option ``given`` with --telemetry off: it would do
    nothing (issue 24)."""
    if a.telemetry != "off":
        return
    unused = [d for d in option_dests() if d in given]
    if unused:
        raise OptionUnused(f"{flag(unused[0])}: telemetry is off (--telemetry off), so it "
                           "would do nothing; drop it, or use --telemetry zenoh")
