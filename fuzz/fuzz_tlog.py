"""Fuzz target "tlog": arbitrary bytes as a telemetry log, read by common.mavlink.read_tlog.

The reader must stop cleanly: yield (time stamp, parsed message) pairs, at most one per
record it can frame, and end without an exception, whatever the file holds.
"""

from __future__ import annotations

import logging
import sys

import atheris

from fuzz._support import Scratch, instrumented

with instrumented(__name__ == "__main__"):
    from common import mavlink as ml

SCRATCH = Scratch()
MIN_RECORD = 8 + 12  # time stamp + the smallest MAVLink 1 packet


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    path = SCRATCH.write("input.tlog", data)
    n = 0
    for t_us, msg in ml.read_tlog(path):
        assert isinstance(t_us, int) and 0 <= t_us < 2**64, t_us
        assert msg.get_type() not in ("BAD_DATA", "UNKNOWN"), msg
        n += 1
    assert n <= len(data) // MIN_RECORD + 1, f"{n} messages from {len(data)} bytes"


def main() -> None:
    logging.getLogger("common.mavlink").disabled = True  # a "corrupt record" warning per input
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
