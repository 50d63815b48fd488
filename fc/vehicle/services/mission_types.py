"""The three mission types of the MAVLink mission protocol, FC side: one object each for
the mission, the geofence (missions.fence) and the rally points (missions.rally), as
pymavlink's ``mavwp.py`` has one ``MissionItemProtocol`` per type. The transfers they share
(count, request, item, ack, timeouts, retries) are fc.vehicle.services.mission's; a type
says how many items it holds and how one goes out (a download), whether an item that comes
in can be taken (its check, with the MAV_MISSION_RESULT of a refusal), and how a whole
upload or a clear is kept (its commit).

Each type keeps its own store: uploading, clearing or downloading one never touches the
others. A fence item is refused as it arrives for an unknown command (UNSUPPORTED), frame
(UNSUPPORTED_FRAME), vertex count or radius (INVALID_PARAM1), latitude (INVALID_PARAM5_X)
or longitude (INVALID_PARAM6_Y), and the whole fence at the end (polygon vertex counts, a
polygon crossing itself: INVALID); rally points are checked the same way; a refusal names
the values received (x, y as sent). Mission items arrive in the frames clients write:
GLOBAL_RELATIVE_ALT(_INT), AMSL frames with the home altitude, and MISSION (2) for items
without a position (NAV_RETURN_TO_LAUNCH, a NAV_LAND where the vehicle is, DO_ and
CONDITION_ items), as MAVSDK and QGC send them.

The record of an upload under way (:class:`Upload`) is here too, and what a type needs of
the service (:class:`Transfers`), so that this module does not import the service.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from common import mavlink as ml
from common.mavlink import MavMessage
from fc.vehicle.services.params import Sender
from fc.vehicle.services.status import StatusSender
from fc.vehicle.stores import FenceStore, MissionStore, RallyStore
from missions.fence import (
    FenceError,
    fence_from_items,
    fence_item_error,
    is_no_circle,
    no_circles,
)
from missions.model import (
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    SUPPORTED_COMMANDS,
    Fence,
    Mission,
    MissionError,
    MissionItem,
)
from missions.rally import RallyError, RallyPoint, rally_from_items, rally_item_error
from missions.validate import item_error, validate_mission
from missions.wire import (
    ACCEPTED_FRAMES,
    AMSL_FRAMES,
    item_fields,
    item_from_wire,
    position_unset,
    sent_position,
)


def item_to_wire(item: MissionItem, seq: int, target_system: int, target_component: int,
                 current: bool = False, mission_type: int = 0) -> MavMessage:
    """MissionItem -> MISSION_ITEM_INT (missions.wire.item_fields)."""
    return ml.mission_item_int(target_system, target_component, seq, current=int(current),
                               mission_type=mission_type, **item_fields(item))


def item_result(item: MissionItem) -> tuple[int, str] | None:
    """(MAV_MISSION_RESULT, why) if ``item`` cannot be stored, else None."""
    if item.command not in SUPPORTED_COMMANDS:
        return ml.MAV_MISSION_UNSUPPORTED, f"command {item.command} not supported"
    if item.frame not in (MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT):
        return ml.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} not supported"
    problem = item_error(item)
    return None if problem is None else (ml.MAV_MISSION_INVALID, problem)


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why an item that came in is not taken: the MAV_MISSION_RESULT and the words."""

    result: int
    why: str


# A refused fence or rally item's field (FenceError.field, RallyError.field) -> result.
PLACE_RESULTS = {"command": ml.MAV_MISSION_UNSUPPORTED, "frame": ml.MAV_MISSION_UNSUPPORTED_FRAME,
                 "param1": ml.MAV_MISSION_INVALID_PARAM1, "x": ml.MAV_MISSION_INVALID_PARAM5_X,
                 "y": ml.MAV_MISSION_INVALID_PARAM6_Y, "z": ml.MAV_MISSION_INVALID_PARAM7}


Client = tuple[int, int, object]
"""Who runs a transfer: (sysid, compid, link address). Two ground stations often share the
ids 255/190 (quad-gcs, MAVProxy); the address tells them apart."""


def client_of(sender: Sender) -> Client:
    return (sender.sysid, sender.compid, sender.addr)


@dataclass
class Upload:
    """An upload under way: of ``proto``'s type, from ``client``."""

    client: Client
    sender: Sender
    count: int
    proto: ItemProtocol
    items: list[MissionItem] = field(default_factory=list)
    last_sent_s: float = 0.0
    retries: int = 0
    start: int = 0  # a partial upload (MISSION_WRITE_PARTIAL_LIST) replaces start..start+count-1
    partial: bool = False
    base_count: int = 0  # a partial upload: the stored mission's length it was started on


class Transfers(Protocol):
    """What a mission type needs of the transfers it takes part in (the mission service)."""

    current_seq: int
    home_alt_m: float | None
    status: StatusSender
    on_changed: Callable[[Mission], None] | None
    on_rally_changed: Callable[[], None] | None

    def refuse(self, sender: Sender, result: int, mission_type: int, text: str) -> None: ...

    def accepted(self, sender: Sender, last_seq: int, mission_type: int) -> None: ...

    def send_current(self, mission_state: int = 0) -> None: ...


class ItemProtocol:
    """One mission type's part in the transfers of ``service``."""

    mission_type: int
    what: str  # the type's name in STATUSTEXTs: "mission", "fence", "rally"
    refusals: tuple[type[Exception], ...]  # what ``parse`` raises for a list it refuses

    def __init__(self, service: Transfers) -> None:
        self.service = service

    # download -------------------------------------------------------------------------------
    def stored(self) -> Sequence[MissionItem]:
        """The items held, as a download sends them."""
        raise NotImplementedError

    def count(self) -> int:
        return len(self.stored())

    def is_current(self, seq: int) -> bool:
        return False

    def download(self, seq: int, sender: Sender) -> MavMessage | None:
        """MISSION_ITEM_INT ``seq`` for ``sender``; None if there is no such item."""
        items = self.stored()
        if not 0 <= seq < len(items):
            return None
        return item_to_wire(items[seq], seq, sender.sysid, sender.compid,
                            current=self.is_current(seq), mission_type=self.mission_type)

    # upload ---------------------------------------------------------------------------------
    def check(self, msg: MavMessage, seq: int) -> MissionItem | Refusal:
        """Item ``seq`` of an upload as it will be kept, or why it is refused."""
        raise NotImplementedError

    def uploaded(self, up: Upload) -> tuple[MissionItem, ...]:
        """What the type holds once upload ``up`` has all its items."""
        return tuple(up.items)

    def parse(self, items: tuple[MissionItem, ...]) -> Any:
        """The whole list as the store keeps it; raises one of ``refusals``."""
        raise NotImplementedError

    def refusal_result(self, exc: Exception) -> int:
        return int(ml.MAV_MISSION_INVALID)

    def save(self, kept: Any) -> None:
        """Into the store; OSError if it cannot be saved (the store then is as it was)."""
        raise NotImplementedError

    def announce(self, kept: Any, up: Upload | None) -> None:
        """After the ACK of what upload ``up`` (None: a clear) left: tell whoever needs it."""

    def commit(self, sender: Sender, items: tuple[MissionItem, ...],
               up: Upload | None = None) -> None:
        """End upload ``up`` (or a clear, no items): the whole list is checked, kept in the
        store and acknowledged; a refusal or a failed save leaves the store as it was."""
        svc = self.service
        try:
            kept = self.parse(items)
        except self.refusals as exc:
            svc.refuse(sender, self.refusal_result(exc), self.mission_type,
                       f"{self.what} refused: {exc}")
            return
        try:
            self.save(kept)
        except OSError as exc:
            svc.refuse(sender, ml.MAV_MISSION_ERROR, self.mission_type,
                       f"{self.what} not saved: {exc}")
            return
        svc.accepted(sender, len(items) - 1, self.mission_type)
        self.announce(kept, up)


class MissionProtocol(ItemProtocol):
    """The mission (MissionStore), the only type with partial lists and a current item."""

    mission_type = ml.MAV_MISSION_TYPE_MISSION
    what = "mission"
    refusals = (MissionError,)

    def __init__(self, service: Transfers, store: MissionStore) -> None:
        super().__init__(service)
        self.store = store

    def stored(self) -> Mission:
        return self.store.get()

    def is_current(self, seq: int) -> bool:
        return seq == self.service.current_seq

    def check(self, msg: MavMessage, seq: int) -> MissionItem | Refusal:
        frame, home_alt_m = int(msg.frame), self.service.home_alt_m
        if frame not in ACCEPTED_FRAMES and not (frame in AMSL_FRAMES and
                                                 home_alt_m is not None):
            return Refusal(ml.MAV_MISSION_UNSUPPORTED_FRAME, f"item {seq}: frame {frame}")
        item = item_from_wire(msg, home_alt_m)
        bad = item_result(item)
        if bad is None:
            return item
        why = bad[1]
        if position_unset(msg) and "latitude" in why:
            why = f"{sent_position(msg)} is no position, and {item.name} needs one"
        return Refusal(bad[0], f"item {seq} ({item.name}): {why}")

    def uploaded(self, up: Upload) -> tuple[MissionItem, ...]:
        """A partial upload replaces items start..start+count-1 of the stored mission."""
        if not up.partial:
            return tuple(up.items)
        old = self.store.get()
        return (*old[:up.start], *up.items, *old[up.start + up.count:])

    def parse(self, items: tuple[MissionItem, ...]) -> Mission:
        if items:
            validate_mission(items)
        return items

    def save(self, kept: Mission) -> None:
        self.store.set(kept)

    def announce(self, kept: Mission, up: Upload | None) -> None:
        """A new mission starts at item 0; a partial upload keeps the current item if it is
        still there."""
        svc = self.service
        if up is None or not up.partial or svc.current_seq >= len(kept):
            svc.current_seq = 0
        if svc.on_changed is not None:
            svc.on_changed(kept)
        svc.send_current()


class PlaceProtocol(ItemProtocol):
    """A type whose every item is a place (fence, rally), kept in ``store``: x = y = 0 (or
    INT32_MAX) is refused as no position, and a refusal names the x, y received."""

    def __init__(self, service: Transfers, store: FenceStore | RallyStore) -> None:
        super().__init__(service)
        self.store = store

    def stored(self) -> tuple[MissionItem, ...]:
        return self.store.items()

    def save(self, kept: Any) -> None:
        self.store.set(kept)

    def refusal_result(self, exc: Exception) -> int:
        assert isinstance(exc, FenceError | RallyError)
        return int(PLACE_RESULTS.get(exc.field, ml.MAV_MISSION_INVALID))

    @staticmethod
    def unset(msg: MavMessage) -> tuple[str, str] | None:
        """(field, why) if ``msg`` gives no position."""
        return ("x", "no position") if position_unset(msg) else None

    @staticmethod
    def refused(seq: int, bad: tuple[str, str] | None, sent: str) -> Refusal | None:
        """The refusal of item ``seq`` for (field, why) ``bad``, naming ``sent``, what was
        received; None if nothing is wrong."""
        if bad is None:
            return None
        return Refusal(PLACE_RESULTS.get(bad[0], ml.MAV_MISSION_INVALID),
                       f"item {seq}: {bad[1]} (sent {sent})")


class FenceProtocol(PlaceProtocol):
    """The geofence (FenceStore)."""

    mission_type = ml.MAV_MISSION_TYPE_FENCE
    what = "fence"
    refusals = (FenceError,)

    def check(self, msg: MavMessage, seq: int) -> MissionItem | Refusal:
        # No home altitude: a fence item's altitude is not used.
        item = item_from_wire(msg, raw_position=True)
        # A zero-radius circle is "no circle" wherever its centre is (MAVSDK sends 0, 0).
        bad = (None if is_no_circle(item) else self.unset(msg)) or fence_item_error(item)
        refusal = self.refused(seq, bad, sent_position(msg))
        return item if refusal is None else refusal

    def parse(self, items: tuple[MissionItem, ...]) -> Fence:
        return fence_from_items(items) if items else Fence()

    def announce(self, kept: Fence, up: Upload | None) -> None:
        dropped = no_circles(up.items) if up is not None else 0
        if dropped:
            # Fits one STATUSTEXT (50 characters).
            self.service.status.send(ml.MAV_SEVERITY_INFO,
                                     f"Geofence: {dropped} circle(s) of radius 0: no circle")
        zones = kept.zone_names()
        self.service.status.send(ml.MAV_SEVERITY_INFO, f"Geofence: {len(zones)} zones stored"
                                 if zones else "Geofence: cleared (no zones)")


class RallyProtocol(PlaceProtocol):
    """The rally points (RallyStore)."""

    mission_type = ml.MAV_MISSION_TYPE_RALLY
    what = "rally"
    refusals = (RallyError,)

    def check(self, msg: MavMessage, seq: int) -> MissionItem | Refusal:
        item = item_from_wire(msg, self.service.home_alt_m, raw_position=True)
        bad = self.unset(msg) or rally_item_error(item)
        refusal = self.refused(seq, bad, f"{sent_position(msg)}, z {msg.z}")
        return item if refusal is None else refusal

    def parse(self, items: tuple[MissionItem, ...]) -> tuple[RallyPoint, ...]:
        return rally_from_items(items)

    def announce(self, kept: tuple[RallyPoint, ...], up: Upload | None) -> None:
        svc = self.service
        svc.status.send(ml.MAV_SEVERITY_INFO, f"Rally: {len(kept)} points stored")
        if svc.on_rally_changed is not None:
            svc.on_rally_changed()
