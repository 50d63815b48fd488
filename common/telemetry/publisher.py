"""The vehicle side of telemetry: :class:`VehiclePublisher`.

The lease that decides how fast a dead vehicle is seen lost is the publisher's
(``ZenohSettings.lease_ms``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import zenoh

from common.telemetry.options import ZenohSettings
from common.telemetry.schema import STREAMS, TICK, key
from common.telemetry.session import close_session, open_session


class VehiclePublisher:
    """Publishers of one vehicle (CongestionControl.DROP: a full link drops, never blocks),
    its liveliness token and its queryables. ``put`` may be called from one thread only."""

    def __init__(self, settings: ZenohSettings, sysid: int, express: bool = False) -> None:
        self.sysid = sysid
        self.session = open_session(settings)
        self._pubs: dict[str, Any] = {}
        self._queryables: list[Any] = []
        self._replies: dict[str, Callable[[], tuple[bytes, str]]] = {}
        try:
            for s in (*STREAMS.values(), TICK):
                self._pubs[s.name] = self.session.declare_publisher(
                    key(sysid, s.suffix), encoding=zenoh.Encoding(s.encoding),
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA, express=express)
            self._token = self.session.liveliness().declare_token(key(sysid, "alive"))
        except Exception:
            close_session(self.session)
            raise

    def put(self, stream: str, payload: bytes) -> None:
        self._pubs[stream].put(payload)

    def all_matched(self) -> bool:
        """Every stream's publisher has a subscriber that matches it (zenoh's matching
        status): what a reader of every stream waits for before it counts samples."""
        return all(p.matching_status.matching for p in self._pubs.values())

    def answer(self, suffix: str, reply: Callable[[], tuple[bytes, str]]) -> None:
        """Declare a queryable on ``uav/<sysid>/<suffix>``; ``reply()`` -> (payload, encoding).
        It runs on a zenoh thread: it must only read."""
        k = key(self.sysid, suffix)
        self._replies[k] = reply
        replies = self._replies  # emptied by close(): zenoh may hold on_query for a while

        def on_query(q: Any) -> None:
            answer = replies.get(k)
            if answer is None:
                q.reply_err(b"closed")
                return
            try:
                payload, enc = answer()
                q.reply(k, payload, encoding=zenoh.Encoding(enc))
            except Exception as exc:  # noqa: BLE001 (an answer, not a crash of the FC)
                q.reply_err(repr(exc).encode())

        self._queryables.append(self.session.declare_queryable(k, on_query))

    def close(self) -> None:
        """Undeclare everything, then close the session. The queryables go first and by
        name, and their answers are let go: zenoh holds their callbacks (for a while even
        after the undeclare), which held whoever answers (the FC), a cycle Python's
        collector cannot see through; an FC rebooted in its process kept the old one alive,
        with its session's shared-memory file (one more fd a reboot) and its tick record."""
        self._replies.clear()
        try:
            for q in self._queryables:
                q.undeclare()
            for p in self._pubs.values():
                p.undeclare()
            self._token.undeclare()
        finally:
            self._queryables.clear()
            self._pubs.clear()
            close_session(self.session)
