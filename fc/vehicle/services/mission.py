"""MAVLink mission protocol, FC side (MISSION_ITEM_INT; the wire format is missions.wire,
the persisted stores fc.vehicle.stores): the one transfer state machine that the mission,
fence and rally types (fc.vehicle.services.mission_types, one object each) share.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(seq) per item (re-sent after
``item_timeout_s``, up to ``max_retries`` times) -> MISSION_ACK. What a type holds changes
only when a whole, valid upload ends; every error or cancellation leaves it as it was.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT/MISSION_REQUEST ->
MISSION_ITEM_INT; the client's final MISSION_ACK ends it. Time comes in as ``now_s``.
Each client (system, component, address) has its own upload under way, of any type, so a
client that starts a transfer and falls silent blocks no other (PX4 keeps one for all and
answers the others busy: a stranger's lone MISSION_COUNT then locks every ground station
out for the whole retry time); a client's new transfer replaces its own. Whichever upload
ends first is kept first: the last one to end holds. At most ``MAX_UPLOADS`` run at once;
one more replaces the one longest without news. Each type checks its items and keeps them
in its own store. Partial lists (MISSION_WRITE_PARTIAL_LIST, MISSION_REQUEST_PARTIAL_LIST)
are the mission's only.
"""

from __future__ import annotations

from collections.abc import Callable

from common import mavlink as ml
from common.mavlink import Link, MavMessage
from fc.vehicle.services.mission_types import (
    Client,
    FenceProtocol,
    ItemProtocol,
    MissionProtocol,
    RallyProtocol,
    Refusal,
    Upload,
    client_of,
    item_to_wire,
)
from fc.vehicle.services.params import Sender, reply
from fc.vehicle.services.status import StatusSender
from fc.vehicle.stores import FenceStore, MissionStore, RallyStore
from missions.model import Fence, Mission, MissionItem
from missions.wire import item_from_wire

__all__ = ["FenceStore", "MissionService", "MissionStore", "item_from_wire", "item_to_wire"]

MAX_UPLOADS = 8  # uploads under way at once, one per client (the fuzzer's many senders)
MAX_DONE_REMEMBERED = 16  # clients whose last ACK is sent again if their last item repeats


class MissionService:
    """The mission protocol server over a MissionStore (the mission) and its fence and
    rally stores, one ItemProtocol per mission type (``types``)."""

    def __init__(self, store: MissionStore, link: Link, status: StatusSender | None = None,
                 item_timeout_s: float = 1.5, max_retries: int = 5, max_items: int = 1000,
                 on_changed: Callable[[Mission], None] | None = None,
                 on_set_current: Callable[[int], bool] | None = None,
                 home_alt_m: float | None = None) -> None:
        self.store = store
        self.fences: FenceStore = store.fence
        self.rally: RallyStore = store.rally
        self.on_rally_changed: Callable[[], None] | None = None
        self.link = link
        self.status = status or StatusSender(link)
        self.item_timeout_s = item_timeout_s
        self.max_retries = max_retries
        self.max_items = max_items
        self.on_changed = on_changed
        self.on_set_current = on_set_current
        self.home_alt_m = home_alt_m
        self.mission = MissionProtocol(self, store)
        self.types: dict[int, ItemProtocol] = {p.mission_type: p for p in (
            self.mission, FenceProtocol(self, self.fences), RallyProtocol(self, self.rally))}
        self.uploads: dict[Client, Upload] = {}
        self.current_seq = 0
        self.counters = {"replaced": 0, "cancelled": 0, "timeouts": 0, "retries": 0,
                         "ignored": 0, "rejected": 0, "accepted": 0}
        self._last_done: dict[Client, tuple[int, int]] = {}  # client: last seq, type

    # replies -------------------------------------------------------------------------------

    def _reply(self, sender: Sender, msg: MavMessage) -> None:
        reply(self.link, sender, msg)

    def _ack(self, sender: Sender, result: int, mission_type: int = 0) -> None:
        self._reply(sender, ml.mission_ack(sender.sysid, sender.compid, result, mission_type))

    def _request(self, up: Upload, now_s: float) -> None:
        seq = up.start + len(up.items)
        self._reply(up.sender, ml.mission_request_int(up.sender.sysid, up.sender.compid, seq,
                                                      up.proto.mission_type))
        up.last_sent_s = now_s

    def refuse(self, sender: Sender, result: int, mission_type: int, text: str) -> None:
        """A request refused: counted, answered with ``result``, told in a STATUSTEXT."""
        self.counters["rejected"] += 1
        self._ack(sender, result, mission_type)
        self.status.send(ml.MAV_SEVERITY_ERROR, text)

    def accepted(self, sender: Sender, last_seq: int, mission_type: int) -> None:
        """What ``sender`` sent up to item ``last_seq`` is kept: counted and acknowledged (and
        acknowledged again if that item comes again, the ACK having been lost)."""
        self.counters["accepted"] += 1
        client = client_of(sender)
        self._last_done.pop(client, None)
        self._last_done[client] = (last_seq, mission_type)
        if len(self._last_done) > MAX_DONE_REMEMBERED:
            del self._last_done[next(iter(self._last_done))]
        self._ack(sender, ml.MAV_MISSION_ACCEPTED, mission_type)

    def _fail(self, up: Upload, result: int, why: str) -> None:
        self.uploads.pop(up.client, None)
        self.refuse(up.sender, result, up.proto.mission_type,
                    f"{up.proto.what} upload refused: {why}")

    def send_current(self, mission_state: int = 0) -> None:
        """Broadcast MISSION_CURRENT (seq, total items)."""
        self.link.send(ml.mission_current(self.current_seq, len(self.store.get()), mission_state))

    def send_item_reached(self, seq: int) -> None:
        self.link.send(ml.mission_item_reached(seq))

    # upload --------------------------------------------------------------------------------

    def _start(self, up: Upload, now_s: float) -> None:
        """Upload ``up`` runs in place of its client's own one; if MAX_UPLOADS already run,
        in place of the one longest without news."""
        self.uploads.pop(up.client, None)
        if len(self.uploads) >= MAX_UPLOADS:
            stale = min(self.uploads.values(), key=lambda u: u.last_sent_s)
            del self.uploads[stale.client]
            self.counters["replaced"] += 1
        self.uploads[up.client] = up
        self._request(up, now_s)

    def handle_count(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        count, mtype = int(msg.count), int(msg.mission_type)
        self.uploads.pop(client_of(sender), None)
        proto = self.types.get(mtype)
        if proto is None:  # a type we hold nothing of: an empty list is what we have
            self._ack(sender, ml.MAV_MISSION_ACCEPTED if count == 0 else
                      ml.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > self.max_items:
            self.refuse(sender, ml.MAV_MISSION_NO_SPACE, mtype,
                        f"{proto.what} of {count} items refused: at most {self.max_items}")
            return
        if count == 0:
            proto.commit(sender, ())
            return
        self._start(Upload(client_of(sender), sender, count, proto), now_s)

    def handle_write_partial_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """Replace items start..end of the stored mission (end -1 or = start: one item).

        The spec's partial write; the new items are asked for one by one as in a full
        upload and stored only once all have arrived and the whole mission validates."""
        start, end, mtype = int(msg.start_index), int(msg.end_index), int(msg.mission_type)
        self.uploads.pop(client_of(sender), None)
        if mtype != self.mission.mission_type:
            self._ack(sender, ml.MAV_MISSION_UNSUPPORTED, mtype)
            return
        n = self.mission.count()
        end = start if end < 0 else end
        if not (0 <= start <= end < n):
            self.refuse(sender, ml.MAV_MISSION_INVALID_SEQUENCE, mtype,
                        f"partial upload {start}..{end} refused: "
                        f"the mission has items 0..{n - 1}")
            return
        self._start(Upload(client_of(sender), sender, end - start + 1, self.mission,
                           start=start, partial=True, base_count=n), now_s)

    def handle_item(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        client = client_of(sender)
        up = self.uploads.get(client)
        if up is None:
            # A repeat of the last item after our ACK got lost: ACK again.
            if self._last_done.get(client) == (int(msg.seq), int(msg.mission_type)):
                self._ack(sender, ml.MAV_MISSION_ACCEPTED, int(msg.mission_type))
            else:
                self.counters["ignored"] += 1
            return
        seq, expected = int(msg.seq), up.start + len(up.items)
        if int(msg.mission_type) != up.proto.mission_type:
            self._fail(up, ml.MAV_MISSION_UNSUPPORTED, f"mission_type {msg.mission_type}")
            return
        if seq < expected:  # duplicate of an item we have: ask again for the one we need
            self._request(up, now_s)
            return
        if seq > expected or seq >= up.start + up.count:
            self._fail(up, ml.MAV_MISSION_INVALID_SEQUENCE, f"item {seq}, expected {expected}")
            return
        item = up.proto.check(msg, seq)
        if isinstance(item, Refusal):
            self._fail(up, item.result, item.why)
            return
        if not self._took_last(up, item, now_s):
            return
        if up.partial and self.mission.count() != up.base_count:
            self._fail(up, ml.MAV_MISSION_INVALID_SEQUENCE,
                       "the mission changed during the partial upload")
            return
        up.proto.commit(sender, up.proto.uploaded(up), up)

    def _took_last(self, up: Upload, item: MissionItem, now_s: float) -> bool:
        """Keep an accepted item of an upload and ask for the next; True once it was the
        last (the upload is then over, for the caller to commit)."""
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, now_s)
            return False
        self.uploads.pop(up.client, None)
        return True

    def handle_ack(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """A client's MISSION_ACK: ends a download, or cancels its own upload."""
        up = self.uploads.pop(client_of(sender), None)
        if up is not None:
            self.counters["cancelled"] += 1
            self.status.send(ml.MAV_SEVERITY_WARNING,
                             f"{up.proto.what} upload cancelled by client (result {msg.type})")

    def tick(self, now_s: float) -> None:
        """Re-request a missing item after a timeout; give up after max_retries."""
        for up in [u for u in self.uploads.values()
                   if now_s - u.last_sent_s >= self.item_timeout_s]:
            if up.retries >= self.max_retries:
                self.counters["timeouts"] += 1
                self._fail(up, ml.MAV_MISSION_OPERATION_CANCELLED,
                           f"no item {len(up.items)} after {up.retries} retries")
                continue
            up.retries += 1
            self.counters["retries"] += 1
            self._request(up, now_s)

    # download, clear, current --------------------------------------------------------------

    def handle_request_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        mtype = int(msg.mission_type)
        proto = self.types.get(mtype)
        n = 0 if proto is None else proto.count()
        self._reply(sender, ml.mission_count(sender.sysid, sender.compid, n, mtype))

    def handle_request_partial_list(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """MISSION_REQUEST_PARTIAL_LIST: the items are then asked for one by one, as after a
        MISSION_REQUEST_LIST; the answer is the MISSION_COUNT of the whole mission (PX4 and
        ArduPilot do the same), out-of-range indices are refused."""
        n = self.mission.count()
        start, end = int(msg.start_index), int(msg.end_index)
        end = n - 1 if end < 0 else end
        mtype = int(msg.mission_type)
        if mtype != self.mission.mission_type or not (0 <= start <= end < n):
            self._ack(sender, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        self._reply(sender, ml.mission_count(sender.sysid, sender.compid, n))

    def handle_request(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        """MISSION_REQUEST_INT or MISSION_REQUEST: answered with MISSION_ITEM_INT."""
        mtype = int(msg.mission_type)
        proto = self.types.get(mtype)
        item = None if proto is None else proto.download(int(msg.seq), sender)
        if item is None:
            self._ack(sender, ml.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        self._reply(sender, item)

    def handle_clear_all(self, msg: MavMessage, sender: Sender, now_s: float) -> None:
        mtype = int(msg.mission_type)
        self.uploads.pop(client_of(sender), None)
        proto = self.types.get(mtype)
        if proto is not None:
            proto.commit(sender, ())
            return
        if mtype == ml.MAV_MISSION_TYPE_ALL:
            self._clear_everything(sender)
            return
        self._ack(sender, ml.MAV_MISSION_ACCEPTED, mtype)  # nothing of that type is held

    def _clear_everything(self, sender: Sender) -> None:
        """MISSION_CLEAR_ALL with MAV_MISSION_TYPE_ALL: mission, fence and rally points, one
        ACK of type ALL, as the mission protocol says."""
        everything = ml.MAV_MISSION_TYPE_ALL
        try:
            self.store.set(())
            self.fences.set(Fence())
            self.rally.set(())
        except OSError as exc:
            self.refuse(sender, ml.MAV_MISSION_ERROR, everything, f"clear all: not saved: {exc}")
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
