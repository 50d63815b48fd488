"""The ground-station side of the MAVLink microservices, used by ``quad-gcs``.

Every method waits with a deadline on ``time.monotonic()`` and raises a typed error
(:class:`GcsTimeout`, :class:`CommandRefused`, :class:`ParamRefused`,
:class:`MissionRefused`). While waiting it sends a GCS HEARTBEAT at 1 Hz. Messages that
are not what a wait looks for are kept in ``self.statustexts`` (STATUSTEXT) or handed to
``on_message``.
"""

from __future__ import annotations

import collections
import math
import struct
import time
from collections.abc import Callable

from common import mavlink as ml
from common.errors import CommandRefused, GcsTimeout, MissionRefused, ParamRefused
from common.mavlink import Link, MavMessage
from missions.fence import fence_from_items, fence_to_items
from missions.model import Fence, Mission, MissionItem
from missions.rally import RallyPoint, rally_from_items, rally_to_items

Predicate = Callable[[MavMessage], bool]


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _transfer_name(mission_type: int) -> str:
    """How errors name a transfer of ``mission_type``: "fence", else "mission"."""
    return "fence" if mission_type == ml.MAV_MISSION_TYPE_FENCE else "mission"


REFUSAL_GRACE_S = 0.3  # after a PARAM_VALUE that is not the value set, wait this for one


class MavClient:
    """A MAVLink client of one vehicle (``target_sysid``, ``target_compid``) over a Link."""

    def __init__(self, link: Link, target_sysid: int = 1, target_compid: int = 1,
                 on_message: Callable[[MavMessage], None] | None = None) -> None:
        self.link = link
        self.ts, self.tc = target_sysid, target_compid
        self.on_message = on_message
        self.statustexts: collections.deque[str] = collections.deque(maxlen=100)
        self.severities: collections.deque[int] = collections.deque(maxlen=100)  # of each
        self.last_heartbeat: MavMessage | None = None
        self._next_hb_s = 0.0
        # A recv returns a batch; what a wait did not consume stays here for the next one.
        self._pending: collections.deque[MavMessage] = collections.deque()
        self._text_id = 0

    # --- waiting ---------------------------------------------------------------------------

    def _from_target(self, m: MavMessage) -> bool:
        if m.get_srcSystem() != self.ts:
            return False
        tsys = getattr(m, "target_system", 0)
        tcomp = getattr(m, "target_component", 0)
        return tsys in (0, self.link.src_system) and tcomp in (0, self.link.src_component)

    def heartbeat_tick(self) -> None:
        """Send a GCS HEARTBEAT if one is due (1 Hz)."""
        now = time.monotonic()
        if now >= self._next_hb_s:
            self.link.send(ml.gcs_heartbeat())
            self._next_hb_s = now + 1.0

    def _add_statustext(self, m: MavMessage) -> None:
        """Keep STATUSTEXTs, joining the chunks of a long one (MAVLink 2 id/chunk_seq)."""
        text, chunk_id = str(m.text), int(m.id)
        if chunk_id and chunk_id == self._text_id and int(m.chunk_seq) > 0 and self.statustexts:
            self.statustexts[-1] += text
        else:
            self.statustexts.append(text)
            self.severities.append(int(m.severity))
        self._text_id = chunk_id

    def texts_at_most(self, severity: int) -> tuple[str, ...]:
        """The kept STATUSTEXTs of ``severity`` or worse (MAV_SEVERITY: lower is worse),
        oldest first; paired newest with newest (a caller may have cleared the texts)."""
        pairs = zip(reversed(self.statustexts), reversed(self.severities))  # noqa: B905
        return tuple(reversed([t for t, sev in pairs if sev <= severity]))

    def reason(self, *names: str) -> str:
        """The newest kept STATUSTEXT that names one of ``names`` (case-insensitive), else the
        newest: a vehicle tells every ground station its refusals, so with other clients
        about (a fuzzer, in the soak) the newest text may answer someone else."""
        for text in reversed(self.statustexts):
            if any(n.lower() in text.lower() for n in names):
                return text
        return self.statustexts[-1] if self.statustexts else ""

    def wait_for(self, pred: Predicate, timeout_s: float, what: str) -> MavMessage:
        """The first message from the vehicle, addressed to us, for which ``pred`` holds."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat_tick()
            left = deadline - time.monotonic()
            if left <= 0:
                raise GcsTimeout(f"no {what} from system {self.ts} within {timeout_s:g} s")
            if not self._pending:
                self._pending.extend(m for m, _addr in self.link.recv(min(left, 0.1)))
            while self._pending:
                m = self._pending.popleft()
                if not self._from_target(m):
                    continue
                t = m.get_type()
                if t == "HEARTBEAT" and m.get_srcComponent() == self.tc:
                    self.last_heartbeat = m
                elif t == "STATUSTEXT":
                    self._add_statustext(m)
                if pred(m):
                    return m
                if self.on_message is not None:
                    self.on_message(m)

    def wait_heartbeat(self, timeout_s: float = 5.0) -> MavMessage:
        return self.wait_for(lambda m: m.get_type() == "HEARTBEAT"
                             and m.get_srcComponent() == self.tc, timeout_s, "HEARTBEAT")

    # --- commands --------------------------------------------------------------------------

    def command_long(self, command: int, params: tuple[float, ...] = (), timeout_s: float = 1.0,
                     retries: int = 3, require_accepted: bool = True) -> int:
        """Send a COMMAND_LONG (resent with rising confirmation) and return the MAV_RESULT.

        Raises CommandRefused unless ACCEPTED when ``require_accepted``; GcsTimeout if no ACK.
        """
        def answer(m: MavMessage) -> bool:
            # From the component asked: the simulator is a component of system 1 too, and
            # a command that reached it (a link that also talks to it) is answered by it.
            return m.get_type() == "COMMAND_ACK" and m.command == command and (
                self.tc == 0 or m.get_srcComponent() == self.tc)

        for attempt in range(retries + 1):
            self.link.send(ml.command_long(self.ts, self.tc, command, params, attempt))
            try:
                ack = self.wait_for(answer, timeout_s, f"ACK of {command}")
            except GcsTimeout:
                continue
            result = int(ack.result)
            if require_accepted and result != ml.MAV_RESULT_ACCEPTED:
                raise CommandRefused(command, result)
            return result
        raise GcsTimeout(f"command {command}: no COMMAND_ACK after {retries + 1} tries")

    def set_mode(self, main: int, sub: int = 0, **kw: float) -> int:
        """MAV_CMD_DO_SET_MODE in PX4's encoding (param1 CUSTOM_MODE_ENABLED, main, sub)."""
        return self.command_long(ml.MAV_CMD_DO_SET_MODE,
                                 (ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub), **kw)  # type: ignore[arg-type]

    def arm(self, force: bool = False) -> int:
        return self.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1, 21196 if force else 0))

    def disarm(self, force: bool = False) -> int:
        return self.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196 if force else 0))

    def reboot(self) -> int:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 1: the autopilot restarts (on the ground)."""
        return self.command_long(ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,))

    def takeoff(self, alt_m: float) -> int:
        """NAV_TAKEOFF to ``alt_m`` above home, here (lat/lon NaN), yaw kept."""
        nan = math.nan
        return self.command_long(ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, alt_m))

    def land(self) -> int:
        nan = math.nan
        return self.command_long(ml.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan))

    def rtl(self) -> int:
        return self.command_long(ml.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def mission_start(self, first: int = 0, last: int = 0) -> int:
        return self.command_long(ml.MAV_CMD_MISSION_START, (first, last))

    def goto_local_ned(self, pos_ned_m: tuple[float, float, float], yaw_ned_rad: float) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (position + yaw); the caller repeats it."""
        t_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self.link.send(ml.set_position_target_local_ned(t_ms, self.ts, self.tc, pos_ned_m,
                                                        yaw_ned_rad))

    # --- parameters ------------------------------------------------------------------------

    def _forget_param_values(self, name: str | None = None) -> None:
        """Drop PARAM_VALUEs already received (for ``name``, or all): the FC broadcasts them
        to every client, so one waiting here may be an answer to somebody else, or an old
        one, not the answer to the request about to be sent."""
        self.link_drain()
        self._pending = collections.deque(
            m for m in self._pending
            if not (m.get_type() == "PARAM_VALUE" and (name is None or m.param_id == name)))

    def link_drain(self) -> None:
        self._pending.extend(m for m, _addr in self.link.recv(0.0))

    def _param_value(self, name: str, timeout_s: float) -> MavMessage:
        return self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                             timeout_s, f"PARAM_VALUE {name}")

    def param_get(self, name: str, timeout_s: float = 1.0, retries: int = 2) -> float:
        for _ in range(retries + 1):
            self._forget_param_values(name)
            self.link.send(ml.param_request_read(self.ts, self.tc, name))
            try:
                return float(self._param_value(name, timeout_s).param_value)
            except GcsTimeout:
                continue
        raise GcsTimeout(f"parameter {name}: no PARAM_VALUE (unknown id?)")

    def param_set(self, name: str, value: float, timeout_s: float = 1.0,
                  retries: int = 2) -> float:
        """Set and read back; ParamRefused when the echoed value is not what was asked."""
        want = _f32(value)
        for _ in range(retries + 1):
            self._forget_param_values(name)
            self.link.send(ml.param_set(self.ts, self.tc, name, value))
            try:
                echo = float(self._param_value(name, timeout_s).param_value)
                # Another value may be a late answer to an earlier request still on its way:
                # a refusal is only believed if no matching echo follows shortly.
                grace = time.monotonic() + REFUSAL_GRACE_S
                while echo != want and not (math.isnan(echo) and math.isnan(value)):
                    left = grace - time.monotonic()
                    if left <= 0:
                        why = self.reason(name)
                        raise ParamRefused(name, value, echo, f"parameter {name}: asked "
                                           f"{value!r}, vehicle kept {echo!r}"
                                           + (f" ({why})" if why else ""))
                    try:
                        echo = float(self._param_value(name, left).param_value)
                    except GcsTimeout:
                        continue
            except GcsTimeout:
                continue
            return echo
        raise GcsTimeout(f"parameter {name}: no PARAM_VALUE after PARAM_SET (unknown id?)")

    def param_list(self, timeout_s: float = 5.0) -> dict[str, float]:
        """Every parameter; missing indices are re-read one by one."""
        self._forget_param_values()
        self.link.send(ml.param_request_list(self.ts, self.tc))
        values: dict[int, tuple[str, float]] = {}
        count: int | None = None
        deadline = time.monotonic() + timeout_s
        idle_s = 0.5
        while count is None or len(values) < count:
            left = deadline - time.monotonic()
            if left <= 0:
                raise GcsTimeout(f"param list: {len(values)} of {count} after {timeout_s:g} s")
            try:
                m = self.wait_for(lambda m: m.get_type() == "PARAM_VALUE", min(left, idle_s),
                                  "PARAM_VALUE")
            except GcsTimeout:
                if count is None:
                    self.link.send(ml.param_request_list(self.ts, self.tc))
                else:
                    missing = next(i for i in range(count) if i not in values)
                    self.link.send(ml.param_request_read(self.ts, self.tc, "", missing))
                continue
            count = int(m.param_count)
            if 0 <= m.param_index < count:
                values[int(m.param_index)] = (str(m.param_id), float(m.param_value))
        return dict(values[i] for i in sorted(values))

    # --- missions --------------------------------------------------------------------------

    def _mission_ack(self, m: MavMessage, what: str = "mission") -> None:
        if int(m.type) != ml.MAV_MISSION_ACCEPTED:
            why = self.reason(what)
            raise MissionRefused(int(m.type), f"{what} refused: MAV_MISSION_RESULT {m.type}"
                                 + (f" ({why})" if why else ""))

    def mission_upload(self, mission: Mission, timeout_s: float = 1.5, retries: int = 5,
                       mission_type: int = ml.MAV_MISSION_TYPE_MISSION) -> None:
        """Upload ``mission`` (items of ``mission_type``); answers MISSION_REQUEST_INT and
        MISSION_REQUEST."""
        from missions.wire import item_fields  # one conversion for both sides

        mt = mission_type
        what = _transfer_name(mt)
        want = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")

        def ours(m: MavMessage) -> bool:
            return m.get_type() in want and int(m.mission_type) == mt

        self.link.send(ml.mission_count(self.ts, self.tc, len(mission), mt))
        tries = 0
        while True:
            try:
                m = self.wait_for(ours, timeout_s, f"{what} request")
            except GcsTimeout:
                tries += 1
                if tries > retries:
                    raise
                self.link.send(ml.mission_count(self.ts, self.tc, len(mission), mt))
                continue
            if m.get_type() == "MISSION_ACK":
                self._mission_ack(m, what)
                return
            seq = int(m.seq)
            if not (0 <= seq < len(mission)):
                self.link.send(ml.mission_ack(self.ts, self.tc, ml.MAV_MISSION_INVALID_SEQUENCE,
                                              mt))
                raise MissionRefused(ml.MAV_MISSION_INVALID_SEQUENCE,
                                     f"vehicle asked for item {seq} of {len(mission)}")
            tries = 0
            self.link.send(ml.mission_item_int(self.ts, self.tc, seq,
                                               current=int(seq == 0 and what == "mission"),
                                               mission_type=mt, **item_fields(mission[seq])))

    def mission_download(self, timeout_s: float = 1.5, retries: int = 5,
                         mission_type: int = ml.MAV_MISSION_TYPE_MISSION) -> Mission:
        """The vehicle's items of ``mission_type`` (the mission by default)."""
        from missions.wire import item_from_wire

        mt = mission_type
        what = _transfer_name(mt)

        def ask(make: Callable[[], MavMessage], pred: Predicate, that: str) -> MavMessage:
            for _ in range(retries + 1):
                self.link.send(make())
                try:
                    return self.wait_for(pred, timeout_s, that)
                except GcsTimeout:
                    continue
            raise GcsTimeout(f"{what} download: no {that} after {retries + 1} tries")

        cnt = ask(lambda: ml.mission_request_list(self.ts, self.tc, mt),
                  lambda m: m.get_type() == "MISSION_COUNT" and int(m.mission_type) == mt,
                  "MISSION_COUNT")
        items: list[MissionItem] = []
        for seq in range(int(cnt.count)):
            def make(s: int = seq) -> MavMessage:
                return ml.mission_request_int(self.ts, self.tc, s, mt)

            def is_item(m: MavMessage, s: int = seq) -> bool:
                return bool(((m.get_type() == "MISSION_ITEM_INT" and m.seq == s)
                             or m.get_type() == "MISSION_ACK") and int(m.mission_type) == mt)
            m = ask(make, is_item, f"item {seq}")
            if m.get_type() == "MISSION_ACK":
                self._mission_ack(m, what)
                raise MissionRefused(int(m.type), "download ended by the vehicle")
            items.append(item_from_wire(m))
        self.link.send(ml.mission_ack(self.ts, self.tc, ml.MAV_MISSION_ACCEPTED, mt))
        return tuple(items)

    def mission_clear(self, timeout_s: float = 1.5, retries: int = 3,
                      mission_type: int = ml.MAV_MISSION_TYPE_MISSION) -> None:
        mt = mission_type
        what = _transfer_name(mt)
        for _ in range(retries + 1):
            self.link.send(ml.mission_clear_all(self.ts, self.tc, mt))
            try:
                m = self.wait_for(lambda m: m.get_type() == "MISSION_ACK"
                                  and int(m.mission_type) == mt, timeout_s, "MISSION_ACK")
            except GcsTimeout:
                continue
            self._mission_ack(m, what)
            return
        raise GcsTimeout(f"{what} clear: no MISSION_ACK")

    # --- geofence (mission_type FENCE) -------------------------------------------------------

    def fence_upload(self, fence: Fence, timeout_s: float = 1.5, retries: int = 5) -> None:
        """Upload ``fence`` (replacing the vehicle's; an empty one clears it)."""
        self.mission_upload(fence_to_items(fence), timeout_s, retries,
                            ml.MAV_MISSION_TYPE_FENCE)

    def fence_download(self, timeout_s: float = 1.5, retries: int = 5) -> Fence:
        """The vehicle's fence; MissionError (missions.fence.FenceError) if it makes none."""
        return fence_from_items(self.mission_download(timeout_s, retries,
                                                      ml.MAV_MISSION_TYPE_FENCE))

    def fence_clear(self, timeout_s: float = 1.5, retries: int = 3) -> None:
        self.mission_clear(timeout_s, retries, ml.MAV_MISSION_TYPE_FENCE)

    def rally_upload(self, points: tuple[RallyPoint, ...], timeout_s: float = 1.5,
                     retries: int = 5) -> None:
        """Upload rally points (lat, lon deg, alt m relative to home), replacing the
        vehicle's; none clears them."""
        self.mission_upload(rally_to_items(points), timeout_s, retries,
                            ml.MAV_MISSION_TYPE_RALLY)

    def rally_download(self, timeout_s: float = 1.5, retries: int = 5) -> tuple[RallyPoint, ...]:
        return rally_from_items(self.mission_download(timeout_s, retries,
                                                      ml.MAV_MISSION_TYPE_RALLY))

    def rally_clear(self, timeout_s: float = 1.5, retries: int = 3) -> None:
        self.mission_clear(timeout_s, retries, ml.MAV_MISSION_TYPE_RALLY)
