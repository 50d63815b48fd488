"""Fuzz target "parm": arbitrary bytes as a `.parm` gain/parameter file (missions.gains
read_parm and read_gains).

Either read_parm gives ids declared in common.parameters with values that pass their
declaration, and write_parm then read_parm gives the same values bit for bit; or it raises
GainFileError. read_gains likewise gives a GainSet equal to the file's twelve gains or
raises GainFileError. Any other exception is a crash.
"""

from __future__ import annotations

import sys

import atheris

from fuzz._support import Scratch, instrumented

with instrumented(__name__ == "__main__"):
    from common.parameters import GAIN_NAMES, SPEC_BY_NAME
    from missions.gains import GainFileError, read_gains, read_parm, write_parm

SCRATCH = Scratch()


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    path = SCRATCH.write("input.parm", data)
    try:
        params = read_parm(path)
    except GainFileError:
        params = None
    if params is not None:
        for name, value in params.items():
            spec = SPEC_BY_NAME.get(name)
            assert spec is not None and spec.check(value) is None, f"{name} = {value!r} taken"
        again = SCRATCH.path / "again.parm"
        write_parm(again, params)
        assert read_parm(again) == params, "write_parm / read_parm round trip differs"
    try:
        gains = read_gains(path)
    except GainFileError:
        assert params is None or any(n not in params for n in GAIN_NAMES), \
            "read_gains refused a file read_parm took with all twelve gains"
        return
    assert params is not None and gains.to_params() == {n: params[n] for n in GAIN_NAMES}


def main() -> None:
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
