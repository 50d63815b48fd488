"""Zenoh sessions: open and close them, and run a router.

Known traps handled here: every session is closed in ``close`` (and at exit, through
atexit), since a process whose callback subscribers outlive the interpreter hangs at exit;
sessions are only opened in the process that uses them (never across fork).
"""

from __future__ import annotations

import atexit
import json
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from common.telemetry.options import ZenohSettings

_OPEN: set[Any] = set()
_OPEN_LOCK = threading.Lock()


def _close_all_at_exit() -> None:
    with _OPEN_LOCK:
        sessions = list(_OPEN)
        _OPEN.clear()
    for s in sessions:
        try:
            s.close()
        except Exception:  # noqa: BLE001 (exiting: nothing left to tell)
            pass


atexit.register(_close_all_at_exit)


def open_session(settings: ZenohSettings, connect_wait_s: float = 5.0) -> Any:
    """A zenoh session for these settings; closed at exit if the caller forgets."""
    cfg = zenoh.Config.from_json5(json.dumps(settings.config_json()))
    session = zenoh.open(cfg)
    with _OPEN_LOCK:
        _OPEN.add(session)
    if settings.connect and settings.mode != "router":
        # Declarations made before the first link is up were seen to miss the remote
        # liveliness tokens (history) now and then: wait for a link first (bounded; a peer
        # that is not there yet may still come later).
        deadline = time.monotonic() + connect_wait_s
        info = session.info
        while time.monotonic() < deadline and not (list(info.peers_zid())
                                                   or list(info.routers_zid())):
            time.sleep(0.01)
    return session


def close_session(session: Any) -> None:
    with _OPEN_LOCK:
        _OPEN.discard(session)
    session.close()


def run_router(settings: ZenohSettings, stop: threading.Event,
               on_ready: Callable[[], None] | None = None) -> None:
    """A Zenoh router (a session in router mode) until ``stop`` is set."""
    session = open_session(ZenohSettings("router", settings.connect, settings.listen,
                                         settings.lease_ms))
    try:
        if on_ready is not None:
            on_ready()
        while not stop.wait(0.2):
            pass
    finally:
        close_session(session)
