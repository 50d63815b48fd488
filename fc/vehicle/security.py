"""MAVLink 2 signing policy of the FC (issue 7): keys, which messages may come unsigned, and a
signing timestamp that persists and never goes backwards.

With a key set every outgoing packet is signed; an incoming packet that is unsigned, signed
with another key or replayed (an old timestamp) is dropped and counted unless its message is
one that cannot change anything (a heartbeat, a read request). The link (common.mavlink) does
the cryptography through pymavlink; this module decides. Key files and passphrases are
common.signing (the ground station reads them too).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from common.signing import KEY_BYTES, SigningKeyError, key_from_file, key_from_passphrase

__all__ = ["KEY_BYTES", "READ_ONLY_MESSAGES", "Signing", "SigningKeyError", "TimestampStore",
           "key_from_file", "key_from_passphrase", "save_key"]

# Messages that only read: a client without the key may still send them. Everything else
# (commands, PARAM_SET, mission writes, offboard setpoints, SETUP_SIGNING) needs the key.
READ_ONLY_MESSAGES = frozenset({
    "HEARTBEAT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "TIMESYNC", "SYSTEM_TIME",
})


class TimestampStore:
    """The last signing timestamp used (10 us units since 2015), kept in a file so that a
    restarted FC never signs with a timestamp it has used before (a replay window)."""

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = Path(path) if path is not None else None
        self.last = 0
        if self.path is not None and self.path.exists():
            try:
                self.last = int(json.loads(self.path.read_text())["timestamp"])
            except (OSError, ValueError, KeyError, TypeError):
                self.last = 0  # unreadable: the wall clock below still moves forward

    def start(self, now: int) -> int:
        """The timestamp to start signing with: after the stored one, never before now."""
        self.last = max(self.last + 1, now)
        self.save(self.last)
        return self.last

    def save(self, timestamp: int) -> None:
        timestamp = max(int(timestamp), self.last)
        self.last = timestamp
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=".signing-")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump({"timestamp": timestamp}, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def save_key(path: Path, key: bytes) -> None:
    """Keep a key the launcher set (SETUP_SIGNING) for the next start, as PX4 keeps it on its
    SD card: owner-only permissions, written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".key-")
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class Signing:
    """Signing on the FC's ground-station links: key, policy, timestamp kept across restarts,
    and a report of what was dropped."""

    SAVE_EVERY_S = 2.0

    def __init__(self, key: bytes, store_path: Path, links: list[Any],
                 initial_timestamp: int = 0) -> None:
        from common import mavlink as ml  # the FC process shell's links; the policy is above

        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.links = links
        self.store = TimestampStore(store_path)
        start = self.store.start(max(ml.signing_timestamp_now(), int(initial_timestamp)))
        ids = {ml.message_id(name) for name in READ_ONLY_MESSAGES}
        for i, lk in enumerate(links):
            lk.enable_signing(self.key, link_id=i, allow_unsigned=lambda msg_id: msg_id in ids)
            lk.signing_timestamp = start
        self.next_save_s = 0.0
        self.reported = 0

    @classmethod
    def from_file(cls, key_file: str | os.PathLike[str], store_path: Path,
                  links: list[Any]) -> Signing:
        return cls(key_from_file(key_file), store_path, links)

    def dropped(self) -> int:
        """Packets refused for their signature (unsigned, wrong key or replayed)."""
        return sum(lk.signing_counts()["rejected"] for lk in self.links)

    def tick(self, now_s: float) -> list[tuple[int, str]]:
        out: list[tuple[int, str]] = []
        if now_s >= self.next_save_s:
            self.next_save_s = now_s + self.SAVE_EVERY_S
            self.store.save(max(lk.signing_timestamp for lk in self.links))
            n = self.dropped()
            if n > self.reported:
                out.append((4, f"Signing: {n - self.reported} packets dropped ({n} in all)"))
                self.reported = n
        return out

    def close(self) -> None:
        self.store.save(max(lk.signing_timestamp for lk in self.links))

    def disable(self) -> None:
        """Signing off (SETUP_SIGNING with a zero key): the timestamp is kept."""
        self.close()
        for lk in self.links:
            lk.disable_signing()
