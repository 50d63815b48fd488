"""MAVLink 2 signing keys as files and passphrases, shared by the FC and the ground station.

Stdlib only. A key file holds 32 raw bytes, 64 hexadecimal characters, or
``passphrase:TEXT`` (hashed with SHA-256, the MAVLink convention MAVProxy's ``signing
setup`` uses). The FC's signing policy (which messages may come unsigned, the persisted
timestamp) is fc.vehicle.security.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

KEY_BYTES = 32


class SigningKeyError(ValueError):
    """A key file or passphrase that cannot be used; the message says why."""


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the passphrase (the MAVLink convention, as MAVProxy's `signing setup`)."""
    if not passphrase:
        raise SigningKeyError("empty passphrase")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def key_from_file(path: str | os.PathLike[str]) -> bytes:
    """A key file: 32 raw bytes, or 64 hexadecimal characters, or ``passphrase:TEXT``."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read the signing key: {exc.strerror}") from exc
    if len(raw) == KEY_BYTES:
        return raw
    text = raw.decode("utf-8", errors="replace").strip()
    if text.startswith("passphrase:"):
        return key_from_passphrase(text[len("passphrase:"):])
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"{p}: a signing key is 32 bytes, 64 hex digits or "
                              f"'passphrase:...' (got {len(raw)} bytes)")
    return key
