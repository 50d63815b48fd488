"""``quad-gcs``: a command-line ground station for one vehicle over MAVLink (docs/architecture.md
section 9).

Every subcommand checks its input (files, numbers) before it opens a link, so bad input
sends nothing; then it waits for the vehicle's HEARTBEAT and does one job, each wait
bounded by a deadline. Exit codes: 0 done, 1 refused by the vehicle, 2 bad input, usage
or file, 3 no answer in time. :func:`run` is the testable core; ``link_factory`` is the
transport seam (tests pass one returning a MemoryLink).

This module is the command line (the parser, :func:`run`, the exit codes it maps errors
to); the subcommands are :mod:`groundstation.gcs.commands`, the link and the session they
share :mod:`groundstation.gcs.session`.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

from common.errors import CommandRefused, LinkError, LinkTimeout, MissionRefused, ParamRefused
from common.mavlink.modes import USER_MODES
from groundstation.gcs.client import MavClient
from groundstation.gcs.commands import (
    COMMANDS,
    MISSION_RESULTS,
    RESULTS,
    cmd_fence_clear,
    cmd_fence_download,
    cmd_fence_upload,
    cmd_goto,
    cmd_mission_clear,
    cmd_mission_download,
    cmd_mission_upload,
    cmd_mode,
    cmd_params_get,
    cmd_params_load,
    cmd_params_save,
    cmd_params_set,
    cmd_rally_clear,
    cmd_rally_download,
    cmd_rally_upload,
    cmd_status,
    cmd_takeoff,
    cmd_wait_landed,
    run_command,
)
from groundstation.gcs.commands import mode_name as mode_name
from groundstation.gcs.logs import cmd_log_download, cmd_log_erase, cmd_log_list
from groundstation.gcs.session import (
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TIMEOUT,
    EXIT_USAGE,
    LinkFactory,
    Refused,
    Session,
    UsageError,
    open_link,
)
from missions import GainFileError, MissionError

# --- command line ---------------------------------------------------------------------------

Arg = str | tuple[str, dict[str, Any]]


def _leaf(parent: Any, name: str, func: Callable[[Session], int], help_: str, *args: Arg) -> None:
    q = parent.add_parser(name, help=help_, description=help_)
    q.set_defaults(func=func)
    for a in args:
        flag, opts = (a, {}) if isinstance(a, str) else a
        q.add_argument(flag, **opts)


def _simple(what: str, send: Callable[[MavClient, argparse.Namespace], int]
            ) -> Callable[[Session], int]:
    """A subcommand that sends one command and reports its ACK."""
    return lambda s: run_command(s, what, lambda c: send(c, s.args))


AT_HOME = ("--at-home", {"action": "store_true", "help": "move the plan from the file's home "
                         "to the vehicle's (HOME_POSITION), the same metres east and north"})


def _global_options(p: argparse.ArgumentParser) -> None:
    """The options before the command: the link, the ids, the wait, the signing key."""
    p.add_argument("--connect", default="udpin:127.0.0.1:14550",
                   help="udpin:HOST:PORT (bind, the vehicle sends to us; default "
                   "%(default)s) or udpout:HOST:PORT (send to the vehicle's listen port)")
    p.add_argument("--sysid", type=int, default=1, help="target vehicle (default 1)")
    p.add_argument("--gcs-sysid", type=int, default=255, help="our system id (default 255)")
    p.add_argument("--gcs-compid", type=int, default=190, help="our component id (default 190)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds per wait (default 10)")
    p.add_argument("--signing-key", help="sign with this MAVLink 2 key file (as the FC's)")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``quad-gcs`` argument parser; each leaf sets ``func``. ``argv``: the command
    line it will parse (telemetry commands it does not name are not built whole)."""
    p = argparse.ArgumentParser(prog="quad-gcs", description="MAVLink ground station CLI. "
                                "Exit: 0 ok, 1 refused, 2 bad input, 3 no answer in time.")
    _global_options(p)
    top = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    mis, fen, ral, par, lg = (top.add_parser(g, help=h).add_subparsers(
        dest="sub", required=True, metavar="ACTION")
                          for g, h in (("mission", "upload, download, clear, start"),
                                       ("fence", "upload, download, clear (geofence, .plan files)"),
                                       ("rally", "upload, download, clear (rally points, .plan)"),
                                       ("params", "load, save, set, get"),
                                       ("log", "list, download, erase (on-board .tlog)")))
    real: dict[str, Any] = {"type": float}
    force = ("--force", {"action": "store_true", "help": "skip the vehicle's checks"})
    _leaf(mis, "upload", cmd_mission_upload, "upload a .plan or .waypoints file", "file", AT_HOME)
    _leaf(mis, "download", cmd_mission_download, "download to a .plan or .waypoints", "file")
    _leaf(mis, "clear", cmd_mission_clear, "clear the vehicle's mission")
    _leaf(mis, "start", _simple("mission start", lambda c, a: c.mission_start(a.first)),
          "MAV_CMD_MISSION_START (from item FIRST, default 0)",
          ("first", {"type": int, "nargs": "?", "default": 0}))
    _leaf(fen, "upload", cmd_fence_upload, "upload the geoFence of a .plan file", "file")
    _leaf(fen, "download", cmd_fence_download, "download the fence to a .plan file", "file")
    _leaf(fen, "clear", cmd_fence_clear, "clear the vehicle's geofence")
    _leaf(ral, "upload", cmd_rally_upload, "upload the rallyPoints of a .plan file", "file")
    _leaf(ral, "download", cmd_rally_download, "download rally points to a .plan", "file")
    _leaf(ral, "clear", cmd_rally_clear, "clear the vehicle's rally points")
    _leaf(par, "load", cmd_params_load, "set every value of a .parm, read each back", "file")
    _leaf(par, "save", cmd_params_save, "write all parameters to a .parm file", "file")
    _leaf(par, "set", cmd_params_set, "set one parameter", "name", ("value", real))
    _leaf(par, "get", cmd_params_get, "read one parameter", "name")
    _log_commands(lg)
    _leaf(top, "arm", _simple("arm", lambda c, a: c.arm(a.force)), "arm the motors", force)
    _leaf(top, "disarm", _simple("disarm", lambda c, a: c.disarm(a.force)), "disarm", force)
    _leaf(top, "reboot", _simple("reboot", lambda c, a: c.reboot()),
          "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: restart the FC (on the ground; parameters, "
          "mission, fence, rally points and logs kept)")
    _leaf(top, "takeoff", cmd_takeoff, "NAV_TAKEOFF to ALT m above home", ("alt", real))
    _leaf(top, "land", _simple("land", lambda c, a: c.land()), "NAV_LAND here")
    _leaf(top, "rtl", _simple("rtl", lambda c, a: c.rtl()), "NAV_RETURN_TO_LAUNCH")
    _leaf(top, "mode", cmd_mode, "DO_SET_MODE in PX4's modes",
          ("name", {"choices": sorted(USER_MODES)}))
    _leaf(top, "goto", cmd_goto, "offboard step to local NED X Y Z (m)",
          *((axis, {**real, "metavar": axis.upper()}) for axis in "xyz"),
          ("--yaw", {**real, "help": "heading, deg from north (default: not set)"}),
          ("--hold", {**real, "default": 10.0, "help": "stream at most S s (default 10)"}),
          ("--tolerance", {**real, "default": 0.3,
                           "help": "done within M m (default 0.3; 0: stream all of --hold)"}))
    _leaf(top, "status", cmd_status, "mode, armed, SYS_STATUS, landed state, positions, home")
    _leaf(top, "wait-landed", cmd_wait_landed, "wait until on the ground and disarmed",
          ("--timeout", {**real, "dest": "wait_timeout", "help": "seconds (default: --timeout)"}))
    _telemetry_commands(top, argv)
    return p


def _log_commands(lg: Any) -> None:
    """``log list|download|erase`` (the vehicle's logs over MAVLink) and ``log export``
    (offline, no link opened)."""
    _leaf(lg, "list", cmd_log_list, "the vehicle's logs: id, size, time")
    _leaf(lg, "download", cmd_log_download, "download log ID to FILE, byte for byte",
          ("id", {"type": int}), "file")
    _leaf(lg, "erase", cmd_log_erase, "erase the vehicle's logs (not the one being written)")
    _leaf(lg, "export", cmd_log_export, "a .tlog or a Zenoh recording (.parquet) as MCAP "
          "with Foxglove's schemas (no link opened)", "file",
          ("--mcap", {"required": True, "metavar": "OUT.mcap", "help": "file to write"}),
          ("--plan", {"metavar": "FILE", "help": "draw this mission file's waypoints and "
                      "fence (about the default home)"}),
          ("--vehicle", {"default": "all", "help": "a recording's vehicle (default: its "
                         "only one)"}),
          ("--every", {"type": int, "default": 5, "help": "one control tick in N (5)"}))


# Zenoh telemetry commands: name -> (module, its entry point, help). Their modules import
# the flight-log layout and with it numba (about 0.3 s), so a parser is given a command's
# arguments only when that command is asked for.
TELEMETRY_COMMANDS = {
    "watch": ("groundstation.telemetry.watch", "watch",
              "live view of every vehicle on the Zenoh network"),
    "view": ("groundstation.telemetry.view", "view",
             "the flight in Rerun: 3-D scene, plots, texts (live)"),
    "record": ("groundstation.telemetry.record", "record",
               "record all telemetry to a Parquet file"),
    "report": ("groundstation.telemetry.report", "run_report",
               "flight summary from a recording (.parquet) or an FC log (.tlog)"),
}


def _telemetry_commands(top: Any, argv: Sequence[str] | None) -> None:
    """watch, view, record, report: Zenoh telemetry, no MAVLink link opened. With ``argv``,
    only the one it names is built whole (the others are listed by name and help)."""
    for name, (module, entry, help_) in TELEMETRY_COMMANDS.items():
        if argv is not None and name not in argv:
            top.add_parser(name, help=help_)
            continue
        mod = importlib.import_module(module)
        run_ = getattr(mod, entry)
        q = top.add_parser(name, help=help_, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(q)
        q.set_defaults(func=lambda s, run_=run_: _as_usage(run_, s.args))


def _as_usage(run_: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    try:
        return run_(args)
    except ValueError as exc:  # bad endpoint, vehicle id, unreadable recording
        raise UsageError(str(exc)) from exc


def cmd_log_export(s: Session) -> int:
    from groundstation.telemetry import mcap_export

    a = s.args
    try:
        counts = mcap_export.export_file(a.file, a.mcap, a.plan, a.vehicle, a.every)
    except ValueError as exc:  # no records, no such vehicle, a bad --every
        raise UsageError(str(exc)) from exc
    print(f"{a.mcap}: {sum(counts.values())} messages on {len(counts)} channels")
    return EXIT_OK


def _fail(code: int, text: str) -> int:
    print(f"quad-gcs: {text}", file=sys.stderr)
    return code


def run(argv: Sequence[str] | None = None, link_factory: LinkFactory = open_link) -> int:
    """Parse ``argv``, do the subcommand, print what happened; return the exit code."""
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        args = build_parser(argv).parse_args(argv)
    except SystemExit as exc:  # argparse printed the usage error
        return EXIT_USAGE if exc.code else EXIT_OK
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        return _fail(EXIT_USAGE, f"--timeout {args.timeout}: must be a finite number > 0 s")
    s = Session(args, link_factory)
    try:
        return int(args.func(s))
    except CommandRefused as exc:
        what = COMMANDS.get(exc.command, f"command {exc.command}")
        return _fail(EXIT_REFUSED, f"{what} refused by system {args.sysid}: "
                     f"{RESULTS.get(exc.result, f'MAV_RESULT {exc.result}')}{s.why()}")
    except MissionRefused as exc:
        return _fail(EXIT_REFUSED, f"{exc} [{MISSION_RESULTS.get(exc.result, exc.result)}]")
    except (ParamRefused, Refused) as exc:
        return _fail(EXIT_REFUSED, str(exc))
    except LinkTimeout as exc:  # before OSError: a TimeoutError is one
        return _fail(EXIT_TIMEOUT, f"timeout: {exc}")
    except (UsageError, GainFileError, MissionError, LinkError) as exc:
        return _fail(EXIT_USAGE, str(exc))
    except OSError as exc:  # unreadable or unwritable file
        return _fail(EXIT_USAGE, f"{exc.filename or ''}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        return _fail(130, "interrupted")
    finally:
        s.close()


def main() -> None:
    """Entry point of ``quad-gcs``."""
    sys.exit(run())


if __name__ == "__main__":
    main()
