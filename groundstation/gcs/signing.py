"""The launcher's side of MAVLink signing, and making it visible: handing a key
to an FC over its setup link, dropping the key an earlier run left in a vehicle's state
directory (``quad-sitl up --no-signing``), and the line said per vehicle at start: whether
signing is on and where the key came from (the FC's READY field ``signing``: ``option``,
``state`` or ``off``).

An FC keeps a key that SETUP_SIGNING set in ``STATE/signing-key.bin`` and uses it again at
every start (as PX4 keeps its key on the SD card): a later ``quad-sitl up`` without
``--signing-key`` on the same state directory signs too, and clients without the key are
refused. The launcher says so, and ``--no-signing`` (or ``--state-dir`` elsewhere) is the
way out.
"""

from __future__ import annotations

import time
from pathlib import Path

from common import mavlink as ml
from common.errors import QuadError

KEY_FILE = "signing-key.bin"  # as the FC names it (fc.vehicle.security.SET_KEY_FILE)


def hand_over_key(setup_port: int, sysid: int, key: bytes, timeout_s: float = 5.0) -> None:
    """SETUP_SIGNING to one FC on its setup link (resent until it answers)."""
    with ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190) as lk:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            lk.send_to(ml.setup_signing(sysid, 1, key, 0), ("127.0.0.1", setup_port))
            for m, _ in lk.recv(0.3):
                if m.get_type() == "STATUSTEXT":
                    if "key set" not in str(m.text):
                        raise QuadError(f"vehicle {sysid}: {m.text}")
                    return
    raise QuadError(f"vehicle {sysid}: no answer to SETUP_SIGNING within {timeout_s:g} s")


def drop_stored_key(vehicle_dir: Path) -> bool:
    """Remove the key an earlier run left for this vehicle; True if there was one."""
    path = vehicle_dir / KEY_FILE
    if not path.exists():
        return False
    path.unlink()
    return True


def drop_if_asked(vehicle_dir: Path, asked: bool) -> bool | None:
    """--no-signing: :func:`drop_stored_key`'s answer; None when not asked."""
    return drop_stored_key(vehicle_dir) if asked else None


def vehicle_line(sysid: int, vehicle_dir: Path, fc_signing: str, key_option: str | None,
                 dropped: bool | None) -> str:
    """``vehicle N signing: ...``: on or off, and where the key came from (not ``vehicle
    N:``, the one line per vehicle scripts read); ``dropped``: what --no-signing removed
    (None: not asked)."""
    head = f"vehicle {sysid} signing:"
    if key_option:
        return f"{head} on, key from --signing-key {key_option} (handed over in SETUP_SIGNING)"
    if fc_signing == "state":
        return (f"{head} ON, with the key an earlier run left in {vehicle_dir / KEY_FILE}: "
                "clients without that key are refused (unsigned commands dropped); "
                "--no-signing removes it, --signing-key FILE sets another")
    if fc_signing == "option":
        return f"{head} on, key from the FC's --signing-key"
    if dropped is False:  # asked for, with nothing to do: said, not silently ignored
        return f"{head} off (--no-signing: no key was left in {vehicle_dir}, none removed)"
    return f"{head} off" + (f" (--no-signing removed the key left in "
                            f"{vehicle_dir / KEY_FILE})" if dropped else "")
