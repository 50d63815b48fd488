"""STATUSTEXT, the FC's one sender: every text the vehicle says (refusals of parameters,
missions and commands, failsafes, mode changes) goes to every ground-station link and to
the on-board log, and to whoever listens (stderr, the telemetry fan-out).

Texts longer than the 50-character field are sent as MAVLink 2 chunks (id, chunk_seq);
one counter numbers every chunked text the vehicle sends.
"""

from __future__ import annotations

from collections.abc import Callable

from common import mavlink as ml
from common.mavlink import Link, MavMessage

TEXT_FIELD_CHARS = 50


class StatusSender:
    """STATUSTEXT to ``link``; each message also to ``log`` (the on-board log), and each
    whole text to every callable in ``listeners`` (severity, text)."""

    def __init__(self, link: Link, log: Callable[[MavMessage], None] | None = None,
                 listeners: list[Callable[[int, str], None]] | None = None) -> None:
        self.link = link
        self.log = log
        self.listeners = listeners if listeners is not None else []
        self._next_id = 1

    def send(self, severity: int, text: str) -> None:
        n = TEXT_FIELD_CHARS
        parts = [text[i:i + n] for i in range(0, len(text), n)] or [""]
        chunk_id = 0
        if len(parts) > 1:
            chunk_id, self._next_id = self._next_id, self._next_id % 65535 + 1
        for seq, part in enumerate(parts):
            msg = ml.statustext(severity, part)
            if chunk_id:
                msg.id, msg.chunk_seq = chunk_id, seq
            self.link.send(msg)
            if self.log is not None:
                self.log(msg)
        for listener in self.listeners:
            listener(severity, text)
