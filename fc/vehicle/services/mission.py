"""MAVLink mission protocol, FC side (MISSION_ITEM_INT; the wire format is missions.wire,
the persisted stores fc.vehicle.stores). One cohesive thing: the protocol's one transfer
state machine, which the mission, fence and rally types share.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(seq) per item (re-sent after
``item_timeout_s``, up to ``max_retries`` times) -> MISSION_ACK. The stored mission changes
only when a whole, valid upload ends; every error or cancellation leaves it as it was.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT/MISSION_REQUEST ->
MISSION_ITEM_INT; the client's final MISSION_ACK ends it. Time comes in as ``now_s``.
mission_type FENCE (the geofence, missions.fence) runs the same transfers on its own store,
independent of the mission: uploading, clearing or downloading one never touches the other.
A fence upload is checked item by item as it arrives (unknown command UNSUPPORTED, frame
UNSUPPORTED_FRAME, vertex count or radius INVALID_PARAM1, latitude INVALID_PARAM5_X,
longitude INVALID_PARAM6_Y) and as a whole at the end (polygon vertex counts, a polygon
crossing itself: INVALID); a refused upload leaves the stored fence as it was; a refusal
names the values received (x, y as sent). mission_type RALLY (missions.rally) runs the same
transfers on the rally store (fc.vehicle.stores.RallyStore), checked the same way.
Mission items arrive in the frames clients write: GLOBAL_RELATIVE_ALT(_INT), AMSL frames
with the home altitude, and MISSION (2) for items without a position (NAV_RETURN_TO_LAUNCH,
a NAV_LAND where the vehicle is, DO_ and CONDITION_ items), as MAVSDK and QGC send them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from common import mavlink as ml
from common.mavlink import Link, MavMessage
from fc.vehicle.services.params import Sender
from fc.vehicle.services.status import StatusSender
from fc.vehicle.stores import FenceStore, MissionStore, RallyStore
from missions.fence import FenceError, fence_from_items, fence_item_error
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
from missions.validate import item_error
from missions.wire import (
    ACCEPTED_FRAMES,
    AMSL_FRAMES,
    item_fields,
    item_from_wire,
    position_unset,
    sent_position,
)

__all__ = ["FenceStore", "MissionService", "MissionStore", "item_from_wire", "item_result",
           "item_to_wire"]

log = logging.getLogger(__name__)


# --- item conversion (missions.wire) ---------------------------------------------------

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


# --- protocol ------------------------------------------------------------------------------

Client = tuple[int, int, object]
"""Who runs a transfer: (sysid, compid, link address). Two ground stations often share the
ids 255/190 (quad-gcs, MAVProxy); the address tells them apart."""


def _client(sender: Sender) -> Client:
    return (sender.sysid, sender.compid, sender.addr)


@dataclass
class _Upload:
    client: Client
    sender: Sender
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_sent_s: float = 0.0
    retries: int = 0
    start: int = 0  # a partial upload (MISSION_WRITE_PARTIAL_LIST) replaces start..start+count-1
    partial: bool = False
    mission_type: int = ml.MAV_MISSION_TYPE_MISSION

    @property
    def what(self) -> str:
        return _WHAT.get(self.mission_type, "mission")


_WHAT = {ml.MAV_MISSION_TYPE_FENCE: "fence", ml.MAV_MISSION_TYPE_RALLY: "rally"}


# A refused fence item's field (missions.fence.FenceError.field) -> MAV_MISSION_RESULT.
_FENCE_RESULTS = {"command": ml.MAV_MISSION_UNSUPPORTED, "frame": ml.MAV_MISSION_UNSUPPORTED_FRAME,
                  "param1": ml.MAV_MISSION_INVALID_PARAM1, "x": ml.MAV_MISSION_INVALID_PARAM5_X,
                  "y": ml.MAV_MISSION_INVALID_PARAM6_Y, "z": ml.MAV_MISSION_INVALID_PARAM7}


def _unset(msg: MavMessage) -> tuple[str, str] | None:
    """A fence or rally item is a place: x = y = 0 (or INT32_MAX) is refused as no position."""
    return ("x", "no position") if position_unset(msg) else None


class MissionService:
    """The mission protocol server over a store with ``get()``/``set(mission)``."""

    def __init__(self, store: MissionStore, link: Link, status: StatusSender | None = None,
                 item_timeout_s: float = 1.5, max_retries: int = 5, max_items: int = 1000,
                 on_changed: Callable[[Mission], None] | None = None,
                 on_set_current: Callable[[int], bool] | None = None,
                 home_alt_m: float | None = None) -> None:
        self.store = store
        # The geofence: the store's own (MissionStore.fence), or one kept here for a store
        # that has none (a bare get()/set() store in tests).
        self.fences: FenceStore = getattr(store, "fence", None) or FenceStore(None)
        self.rally: RallyStore = getattr(store, "rally", None) or RallyStore(None)
        self.on_rally_changed: Callable[[], None] | None = None
        self.link = link
        self.status = status or StatusSender(link)
        self.item_timeout_s = item_timeout_s
        self.max_retries = max_retries
        self.max_items = max_items
        self.on_changed = on_changed
        self.on_set_current = on_set_current
        self.home_alt_m = home_alt_m
        self.upload: _Upload | None = None
        self.current_seq = 0
        self.counters = {"denied": 0, "cancelled": 0, "timeouts": 0, "retries": 0,
                         "ignored": 0, "rejected": 0, "accepted": 0}
        self._last_done: tuple[Client, int, int] | None = None  # client, last seq, type

    # replies -------------------------------------------------------------------------------

    def _reply(self, sender: Sender, msg: MavMessage) -> None:
        """To the sender only when the link can address it (two clients may share ids)."""
        send_to = getattr(self.link, "send_to", None)
        if sender.addr is not None and send_to is not None:
            send_to(msg, sender.addr)
        else:
            self.link.send(msg)

    def _ack(self, sender: Sender, result: int, mission_type: int = 0) -> None:
        self._reply(sender, ml.mission_ack(sender.sysid, sender.compid, result, mission_type))

    def _request(self, up: _Upload, now_s: float) -> None:
        seq = up.start + len(up.items)
        self._reply(up.sender, ml.mission_request_int(up.sender.sysid, up.sender.compid, seq,
                                                      up.mission_type))
        up.last_sent_s = now_s

    def _refuse(self, sender: Sender, result: int, mission_type: int, text: str) -> None:
        """A request refused: counted, answered with ``result``, told in a STATUSTEXT."""
        self.counters["rejected"] += 1
        self._ack(sender, result, mission_type)
        self.status.send(ml.MAV_SEVERITY_ERROR, text)

    def _fail(self, up: _Upload, result: int, why: str) -> None:
        self.upload = None
        self._refuse(up.sender, result, up.mission_type, f"{up.what} upload refused: {why}")

    def send_current(self, mission_state: int = 0) -> None:
        """Broadcast MISSION_CURRENT (seq, total items)."""
        self.link.send(ml.mission_current(self.current_seq, len(self.store.get()), mission_state))

    def send_item_reached(self, seq: int) -> None:
        self.link.send(ml.mission_item_reached(seq))

    # upload --------------------------------------------------------------------------------

    def _busy_for(self, sender: Sender) -> bool:
        return self.upload is not None and self.upload.client != _client(sender)

    def handle_count(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        count, mtype = int(msg.count), int(msg.mission_type)
        if self._busy_for(sender):
            self.counters["denied"] += 1
            self._ack(sender, ml.MAV_MISSION_DENIED, mtype)
            return
        self.upload = None  # the same client starting again restarts the transfer
        fence = mtype == ml.MAV_MISSION_TYPE_FENCE
        rally = mtype == ml.MAV_MISSION_TYPE_RALLY
        if mtype != ml.MAV_MISSION_TYPE_MISSION and not fence and not rally:
            self._ack(sender, ml.MAV_MISSION_ACCEPTED if count == 0 else
                      ml.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > self.max_items:
            self._refuse(sender, ml.MAV_MISSION_NO_SPACE, mtype,
                         f"{_WHAT.get(mtype, 'mission')} of {count} items refused: "
                         f"at most {self.max_items}")
            return
        if count == 0:
            if fence or rally:
                self._commit_places(sender, (), mtype)
            else:
                self._commit(sender, ())
            return
        self.upload = _Upload(_client(sender), sender, count, mission_type=mtype)
        self._request(self.upload, now_s)

    def handle_write_partial_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """Replace items start..end of the stored mission (end -1 or = start: one item).

        The spec's partial write; the new items are asked for one by one as in a full
        upload and stored only once all have arrived and the whole mission validates."""
        start, end, mtype = int(msg.start_index), int(msg.end_index), int(msg.mission_type)
        if self._busy_for(sender):
            self.counters["denied"] += 1
            self._ack(sender, ml.MAV_MISSION_DENIED, mtype)
            return
        self.upload = None
        if mtype != ml.MAV_MISSION_TYPE_MISSION:
            self._ack(sender, ml.MAV_MISSION_UNSUPPORTED, mtype)
            return
        n = len(self.store.get())
        end = start if end < 0 else end
        if not (0 <= start <= end < n):
            self._refuse(sender, ml.MAV_MISSION_INVALID_SEQUENCE, 0,
                         f"partial upload {start}..{end} refused: "
                         f"the mission has items 0..{n - 1}")
            return
        self.upload = _Upload(_client(sender), sender, end - start + 1, start=start,
                              partial=True)
        self._request(self.upload, now_s)

    def handle_item(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        up = self.upload
        client = _client(sender)
        if up is None or up.client != client:
            # A repeat of the last item after our ACK got lost: ACK again.
            if self._last_done == (client, int(msg.seq), int(msg.mission_type)):
                self._ack(sender, ml.MAV_MISSION_ACCEPTED, int(msg.mission_type))
            else:
                self.counters["ignored"] += 1
            return
        seq, expected = int(msg.seq), up.start + len(up.items)
        if int(msg.mission_type) != up.mission_type:
            self._fail(up, ml.MAV_MISSION_UNSUPPORTED, f"mission_type {msg.mission_type}")
            return
        if seq < expected:  # duplicate of an item we have: ask again for the one we need
            self._request(up, now_s)
            return
        if seq > expected or seq >= up.start + up.count:
            self._fail(up, ml.MAV_MISSION_INVALID_SEQUENCE, f"item {seq}, expected {expected}")
            return
        if up.mission_type == ml.MAV_MISSION_TYPE_FENCE:
            self._fence_item(up, msg, sender, now_s)
            return
        if up.mission_type == ml.MAV_MISSION_TYPE_RALLY:
            self._rally_item(up, msg, sender, now_s)
            return
        frame = int(msg.frame)
        if frame not in ACCEPTED_FRAMES and not (frame in AMSL_FRAMES and
                                                 self.home_alt_m is not None):
            self._fail(up, ml.MAV_MISSION_UNSUPPORTED_FRAME, f"item {seq}: frame {frame}")
            return
        item = item_from_wire(msg, self.home_alt_m)
        bad = item_result(item)
        if bad is not None:
            why = bad[1]
            if position_unset(msg) and "latitude" in why:
                why = f"{sent_position(msg)} is no position, and {item.name} needs one"
            self._fail(up, bad[0], f"item {seq} ({item.name}): {why}")
            return
        if not self._took_last(up, item, now_s):
            return
        if up.partial:
            old = self.store.get()
            new = (*old[:up.start], *up.items, *old[up.start + up.count:])
            self._commit(sender, tuple(new), keep_current=True)
            return
        self._commit(sender, tuple(up.items))

    def _commit(self, sender: Sender, mission: Mission, keep_current: bool = False) -> None:
        if mission:
            try:
                from missions.validate import validate_mission
            except ImportError:  # validator not installed: the per-item checks stand
                pass
            else:
                try:
                    validate_mission(mission)
                except MissionError as exc:
                    self._refuse(sender, ml.MAV_MISSION_INVALID, 0, f"mission refused: {exc}")
                    return
        try:
            self.store.set(mission)
        except OSError as exc:
            self._refuse(sender, ml.MAV_MISSION_ERROR, 0, f"mission not saved: {exc}")
            return
        self.counters["accepted"] += 1
        self._last_done = (_client(sender), len(mission) - 1, ml.MAV_MISSION_TYPE_MISSION)
        if not keep_current or self.current_seq >= len(mission):
            self.current_seq = 0
        self._ack(sender, ml.MAV_MISSION_ACCEPTED)
        if self.on_changed is not None:
            self.on_changed(mission)
        self.send_current()

    def _fence_item(self, up: _Upload, msg: MavMessage, sender: Sender, now_s: float) -> None:
        seq = int(msg.seq)
        # No home altitude: a fence item's altitude is not used. Every fence item is a
        # place: x, y as sent, so a refusal names the value received.
        item = item_from_wire(msg, raw_position=True)
        bad = _unset(msg) or fence_item_error(item)
        if bad is not None:
            self._fail(up, _FENCE_RESULTS.get(bad[0], ml.MAV_MISSION_INVALID),
                       f"item {seq}: {bad[1]} (sent {sent_position(msg)})")
            return
        if self._took_last(up, item, now_s):
            self._commit_places(sender, tuple(up.items), up.mission_type)

    def _rally_item(self, up: _Upload, msg: MavMessage, sender: Sender, now_s: float) -> None:
        seq = int(msg.seq)
        item = item_from_wire(msg, self.home_alt_m, raw_position=True)
        bad = _unset(msg) or rally_item_error(item)
        if bad is not None:
            self._fail(up, _FENCE_RESULTS.get(bad[0], ml.MAV_MISSION_INVALID),
                       f"item {seq}: {bad[1]} (sent {sent_position(msg)}, z {msg.z})")
            return
        if self._took_last(up, item, now_s):
            self._commit_places(sender, tuple(up.items), up.mission_type)

    def _took_last(self, up: _Upload, item: MissionItem, now_s: float) -> bool:
        """Keep an accepted item of an upload and ask for the next; True once it was the
        last (the upload is then over, for the caller to commit)."""
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, now_s)
            return False
        self.upload = None
        return True

    def _commit_places(self, sender: Sender, items: tuple[MissionItem, ...],
                       mission_type: int) -> None:
        """End a fence or rally upload (a clear: no items): the whole list is checked, kept
        in its store and acknowledged; a refusal or a failed save leaves the store as it
        was."""
        fence = mission_type == ml.MAV_MISSION_TYPE_FENCE
        what = _WHAT[mission_type]
        try:
            kept: Fence | tuple[RallyPoint, ...] = (
                (fence_from_items(items) if items else Fence()) if fence
                else rally_from_items(items))
        except (FenceError, RallyError) as exc:
            self._refuse(sender, _FENCE_RESULTS.get(exc.field, ml.MAV_MISSION_INVALID),
                         mission_type, f"{what} refused: {exc}")
            return
        try:
            if isinstance(kept, Fence):
                self.fences.set(kept)
            else:
                self.rally.set(kept)
        except OSError as exc:
            self._refuse(sender, ml.MAV_MISSION_ERROR, mission_type, f"{what} not saved: {exc}")
            return
        self.counters["accepted"] += 1
        self._last_done = (_client(sender), len(items) - 1, mission_type)
        self._ack(sender, ml.MAV_MISSION_ACCEPTED, mission_type)
        if isinstance(kept, Fence):
            zones = kept.zone_names()
            self.status.send(ml.MAV_SEVERITY_INFO, f"Geofence: {len(zones)} zones stored"
                             if zones else "Geofence: cleared (no zones)")
        else:
            self.status.send(ml.MAV_SEVERITY_INFO, f"Rally: {len(kept)} points stored")
            if self.on_rally_changed is not None:
                self.on_rally_changed()

    def handle_ack(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """A client's MISSION_ACK: ends a download, or cancels its own upload."""
        up = self.upload
        if up is not None and up.client == _client(sender):
            self.upload = None
            self.counters["cancelled"] += 1
            self.status.send(ml.MAV_SEVERITY_WARNING,
                             f"{up.what} upload cancelled by client (result {msg.type})")

    def tick(self, now_s: float) -> None:
        """Re-request a missing item after a timeout; give up after max_retries."""
        up = self.upload
        if up is None or now_s - up.last_sent_s < self.item_timeout_s:
            return
        if up.retries >= self.max_retries:
            self.counters["timeouts"] += 1
            self._fail(up, ml.MAV_MISSION_OPERATION_CANCELLED,
                       f"no item {len(up.items)} after {up.retries} retries")
            return
        up.retries += 1
        self.counters["retries"] += 1
        self._request(up, now_s)

    # download, clear, current --------------------------------------------------------------

    def handle_request_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        mtype = int(msg.mission_type)
        n = len(self.store.get()) if mtype == ml.MAV_MISSION_TYPE_MISSION else \
            len(self.fences.items()) if mtype == ml.MAV_MISSION_TYPE_FENCE else \
            len(self.rally.get()) if mtype == ml.MAV_MISSION_TYPE_RALLY else 0
        self._reply(sender, ml.mission_count(sender.sysid, sender.compid, n, mtype))

    def handle_request_partial_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """MISSION_REQUEST_PARTIAL_LIST: the items are then asked for one by one, as after a
        MISSION_REQUEST_LIST; the answer is the MISSION_COUNT of the whole mission (PX4 and
        ArduPilot do the same), out-of-range indices are refused."""
        n = len(self.store.get())
        start, end = int(msg.start_index), int(msg.end_index)
        end = n - 1 if end < 0 else end
        if int(msg.mission_type) != ml.MAV_MISSION_TYPE_MISSION or not (0 <= start <= end < n):
            self._ack(sender, ml.MAV_MISSION_INVALID_SEQUENCE, int(msg.mission_type))
            return
        self._reply(sender, ml.mission_count(sender.sysid, sender.compid, n))

    def handle_request(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """MISSION_REQUEST_INT or MISSION_REQUEST: answered with MISSION_ITEM_INT."""
        mission, seq, mtype = self.store.get(), int(msg.seq), int(msg.mission_type)
        if mtype in (ml.MAV_MISSION_TYPE_FENCE, ml.MAV_MISSION_TYPE_RALLY):
            items = self.fences.items() if mtype == ml.MAV_MISSION_TYPE_FENCE \
                else self.rally.items()
            if not (0 <= seq < len(items)):
                self._ack(sender, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return
            self._reply(sender, item_to_wire(items[seq], seq, sender.sysid, sender.compid,
                                             mission_type=mtype))
            return
        if mtype != ml.MAV_MISSION_TYPE_MISSION or not (0 <= seq < len(mission)):
            self._ack(sender, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        self._reply(sender, item_to_wire(mission[seq], seq, sender.sysid, sender.compid,
                                         current=seq == self.current_seq))

    def handle_clear_all(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        mtype = int(msg.mission_type)
        if self._busy_for(sender):
            self._ack(sender, ml.MAV_MISSION_DENIED, mtype)
            return
        if mtype in (ml.MAV_MISSION_TYPE_FENCE, ml.MAV_MISSION_TYPE_RALLY):
            self.upload = None
            self._commit_places(sender, (), mtype)
            return
        if mtype == ml.MAV_MISSION_TYPE_ALL:
            self.upload = None
            self._clear_everything(sender)
            return
        if mtype != ml.MAV_MISSION_TYPE_MISSION:
            self._ack(sender, ml.MAV_MISSION_ACCEPTED, mtype)  # nothing of that type is held
            return
        self.upload = None
        self._commit(sender, ())

    def _clear_everything(self, sender: Sender) -> None:
        """MISSION_CLEAR_ALL with MAV_MISSION_TYPE_ALL: mission, fence and rally points, one
        ACK of type ALL, as the mission protocol says."""
        everything = ml.MAV_MISSION_TYPE_ALL
        try:
            self.store.set(())
            self.fences.set(Fence())
            self.rally.set(())
        except OSError as exc:
            self._refuse(sender, ml.MAV_MISSION_ERROR, everything,
                         f"clear all: not saved: {exc}")
            return
        self.counters["accepted"] += 1
        self.current_seq = 0
        self._ack(sender, ml.MAV_MISSION_ACCEPTED, everything)
        self.status.send(ml.MAV_SEVERITY_INFO, "Mission, geofence and rally points cleared")
        if self.on_changed is not None:
            self.on_changed(())
        if self.on_rally_changed is not None:
            self.on_rally_changed()
        self.send_current()

    def handle_set_current(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        seq = int(msg.seq)
        if not (0 <= seq < len(self.store.get())):
            self.status.send(ml.MAV_SEVERITY_WARNING, f"set current: no mission item {seq}")
            return
        if self.on_set_current is not None and not self.on_set_current(seq):
            self.status.send(ml.MAV_SEVERITY_WARNING, f"set current {seq} refused now")
            return
        self.current_seq = seq
        self.send_current()
