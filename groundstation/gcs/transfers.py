"""What `quad-gcs mission|fence|rally upload|download|clear` do, written once: a Transfer
object per mission type (MISSION, FENCE, RALLY) says how its file is read and checked, how
its items go up and come down through the client, and how the report names them. Each
checks its input (file names, file contents) before it opens a link, so bad input sends
nothing.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Generic, TypeVar

import missions
from common import mavlink as ml
from common.mavlink import MavMessage
from groundstation.gcs.client import MavClient
from groundstation.gcs.session import EXIT_OK, Session, UsageError, read_until
from missions.fence import fence_from_items
from missions.model import Fence, Mission
from missions.rally import RallyPoint, rally_from_items, rally_to_items

LatLonAlt = tuple[float, float, float]  # latitude deg, longitude deg, altitude m AMSL
_T = TypeVar("_T")


def check_suffix(path: str, allowed: Sequence[str]) -> None:
    p = Path(path)
    if p.suffix.lower() not in allowed:
        raise UsageError(f"{path}: unknown file type {p.suffix or '(none)'!r}; "
                         f"use one of {', '.join(allowed)}")
    if not p.parent.is_dir():
        raise UsageError(f"{path}: directory {p.parent} does not exist")


def request_home(c: MavClient, until_s: float) -> MavMessage | None:
    """HOME_POSITION by REQUEST_MESSAGE; None if refused or not sent by ``until_s``."""
    c.link.send(ml.request_message(c.ts, c.tc, ml.MAVLINK_MSG_ID_HOME_POSITION))
    while (m := read_until(c, {"HOME_POSITION", "COMMAND_ACK"}, until_s)) is not None:
        if m.get_type() == "HOME_POSITION":
            return m
        if m.command == ml.MAV_CMD_REQUEST_MESSAGE and m.result != ml.MAV_RESULT_ACCEPTED:
            return None
    return None


class Transfer(Generic[_T]):
    """What `quad-gcs mission|fence|rally upload|download|clear` move (``_T``: a Mission, a
    Fence, rally points) and how; one object per mission type (MISSION, FENCE, RALLY)."""

    name: str  # the subcommand, and how the report names it
    mission_type: int  # MAV_MISSION_TYPE_*
    suffixes: tuple[str, ...]  # the files a download may write
    nothing: str  # what a vehicle that holds none holds ("no mission")

    def read(self, path: str) -> _T:
        """The file's items for an upload, refused (raising) before anything is sent."""
        raise NotImplementedError

    def to_items(self, got: _T) -> Mission:
        """The mission items of ``got``, as they go on the wire."""
        raise NotImplementedError

    def from_items(self, items: Mission) -> _T:
        """What downloaded ``items`` describe; MissionError if they make none."""
        raise NotImplementedError

    def uploaded(self, got: _T) -> str:
        """What an upload sent, for its report ("3 items")."""
        raise NotImplementedError

    def notes(self, path: str) -> list[str]:
        """What to say after an upload of ``path`` (what it holds that was not sent)."""
        return []

    def empty(self, got: _T) -> bool:
        raise NotImplementedError

    def write(self, path: str, got: _T, home: LatLonAlt | None) -> str:
        """Write a download with the vehicle's home (None: none sent); what to report."""
        raise NotImplementedError


def _home_note(home: LatLonAlt | None) -> str:
    return "" if home else " (no HOME_POSITION: home not written)"


class _MissionTransfer(Transfer[Mission]):
    name, nothing, mission_type = "mission", "no mission", ml.MAV_MISSION_TYPE_MISSION
    suffixes = missions.PLAN_SUFFIXES + missions.WPL_SUFFIXES

    def read(self, path: str) -> Mission:
        mission, _home = missions.read_mission_file(path)
        missions.validate_mission(mission)
        return mission

    def to_items(self, got: Mission) -> Mission:
        return got

    def from_items(self, items: Mission) -> Mission:
        return items

    def uploaded(self, got: Mission) -> str:
        return f"{len(got)} items"

    def notes(self, path: str) -> list[str]:
        if Path(path).suffix.lower() not in missions.PLAN_SUFFIXES:
            return []
        plan = missions.read_plan_file(path)
        notes = []
        if not plan.fence.empty:
            notes.append(f"{path} also holds a geofence, not sent; use `quad-gcs fence upload`")
        if plan.rally:
            notes.append(f"{path} also holds {len(plan.rally)} rally points, not sent; use "
                         "`quad-gcs rally upload`")
        return notes

    def empty(self, got: Mission) -> bool:
        return not got

    def write(self, path: str, got: Mission, home: LatLonAlt | None) -> str:
        missions.write_mission_file(path, got, home)
        return f"downloaded {len(got)} items to {path}" + _home_note(home)


class _FenceTransfer(Transfer[Fence]):
    name, nothing, suffixes = "fence", "no fence", missions.PLAN_SUFFIXES
    mission_type = ml.MAV_MISSION_TYPE_FENCE

    def read(self, path: str) -> Fence:
        check_suffix(path, missions.PLAN_SUFFIXES)
        fence, _home = missions.read_plan_fence(path)
        if fence.empty:
            raise UsageError(f"{path}: geoFence has no polygons or circles; to remove the "
                             "vehicle's fence use `quad-gcs fence clear`")
        return fence

    def to_items(self, got: Fence) -> Mission:
        return missions.fence_to_items(got)

    def from_items(self, items: Mission) -> Fence:
        return fence_from_items(items)

    def uploaded(self, got: Fence) -> str:
        return (f"{len(got.polygons)} polygons and {len(got.circles)} circles "
                f"({len(missions.fence_to_items(got))} items)")

    def empty(self, got: Fence) -> bool:
        return got.empty

    def write(self, path: str, got: Fence, home: LatLonAlt | None) -> str:
        missions.write_plan(path, (), home, got)
        return (f"downloaded {len(got.polygons)} polygons and {len(got.circles)} circles "
                f"to {path}" + _home_note(home))


class _RallyTransfer(Transfer[tuple[RallyPoint, ...]]):
    name, nothing, suffixes = "rally", "no rally points", missions.PLAN_SUFFIXES
    mission_type = ml.MAV_MISSION_TYPE_RALLY

    def read(self, path: str) -> tuple[RallyPoint, ...]:
        check_suffix(path, missions.PLAN_SUFFIXES)
        plan = missions.read_plan_file(path, require_mission=False)
        if not plan.rally:
            raise UsageError(f"{path}: rallyPoints has no points; to remove the vehicle's "
                             "use `quad-gcs rally clear`")
        return plan.rally

    def to_items(self, got: tuple[RallyPoint, ...]) -> Mission:
        return rally_to_items(got)

    def from_items(self, items: Mission) -> tuple[RallyPoint, ...]:
        return rally_from_items(items)

    def uploaded(self, got: tuple[RallyPoint, ...]) -> str:
        return f"{len(got)} points"

    def empty(self, got: tuple[RallyPoint, ...]) -> bool:
        return not got

    def write(self, path: str, got: tuple[RallyPoint, ...], home: LatLonAlt | None) -> str:
        missions.write_plan(path, (), home, rally=got)
        return f"downloaded {len(got)} points to {path}"


MISSION, FENCE, RALLY = _MissionTransfer(), _FenceTransfer(), _RallyTransfer()


def upload(s: Session, t: Transfer[_T]) -> int:
    """`<type> upload FILE`: the file read and checked (refused: nothing is sent), sent."""
    got = t.read(s.args.file)
    s.client().mission_upload(t.to_items(got), **s.tries(1.5), mission_type=t.mission_type)
    print(f"{t.name}: uploaded {t.uploaded(got)} from {s.args.file} to system {s.args.sysid}")
    for note in t.notes(s.args.file):
        print(f"{t.name}: {note}")
    return EXIT_OK


def upload_at_home(s: Session) -> int:
    """`mission upload FILE --at-home`: the plan moved from its own home to the vehicle's
    (HOME_POSITION), the same metres east and north of it, then sent: a plan made for one
    place flown by a vehicle whose home is another (a simulator's reference point)."""
    mission, file_home = missions.read_mission_file(s.args.file)
    missions.validate_mission(mission)
    if file_home is None:
        raise missions.MissionError(f"{s.args.file}: no home in the file to move the plan from")
    c = s.client()
    hp = request_home(c, time.monotonic() + s.timeout)
    if hp is None:
        raise missions.MissionError(f"system {s.args.sysid} sent no HOME_POSITION: nowhere to move "
                           "the plan to")
    home = (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
    items = missions.moved(mission, file_home, home)
    c.mission_upload(MISSION.to_items(items), **s.tries(1.5), mission_type=MISSION.mission_type)
    print(f"mission: uploaded {len(items)} items from {s.args.file} to system {s.args.sysid}, "
          f"moved from the plan's home {file_home[0]:.7f}, {file_home[1]:.7f} to the "
          f"vehicle's {home[0]:.7f}, {home[1]:.7f}")
    return EXIT_OK


def download(s: Session, t: Transfer[_T]) -> int:
    """`<type> download FILE`: the file name checked before anything is sent, the
    vehicle's items fetched; if it holds none, that is said and no file written; else they
    are written with the vehicle's home (None without a HOME_POSITION)."""
    check_suffix(s.args.file, t.suffixes)
    c = s.client()
    got = t.from_items(c.mission_download(**s.tries(1.5), mission_type=t.mission_type))
    if t.empty(got):
        print(f"{t.name}: system {s.args.sysid} holds {t.nothing}; {s.args.file} not written")
        return EXIT_OK
    hp = request_home(c, time.monotonic() + min(1.0, s.timeout))
    home = None if hp is None else (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
    print(f"{t.name}: {t.write(s.args.file, got, home)}")
    return EXIT_OK


def clear(s: Session, t: Transfer[_T]) -> int:
    s.client().mission_clear(**s.tries(1.5), mission_type=t.mission_type)
    print(f"{t.name}: cleared on system {s.args.sysid}")
    return EXIT_OK
