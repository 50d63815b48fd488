"""Signing you can see (issue 15): where the FC's key came from, said at start; unsigned
packets from one source told once (then at most every TELL_EVERY_S) naming its address;
quad-gcs status reading the vehicle's SIGNED flag. Real UDP links on 127.0.0.1."""

from __future__ import annotations

import time
from pathlib import Path

from common import mavlink as ml
from fc.vehicle.security import SET_KEY_FILE, TELL_EVERY_S, save_key, start_signing
from groundstation.gcs.commands import signing_line

KEY = bytes(range(32))


def test_start_says_where_the_key_came_from(tmp_path: Path) -> None:
    links = [ml.UdpLink(bind=("127.0.0.1", 0))]
    try:
        s, source, said = start_signing(None, tmp_path, links)
        assert (s, source, said) == (None, "off", "signing off (no key)")
        save_key(tmp_path / SET_KEY_FILE, KEY)
        s, source, said = start_signing(None, tmp_path, links)
        assert s is not None and s.key == KEY and source == "state"
        assert str(tmp_path / SET_KEY_FILE) in said and "earlier run" in said
        assert "--no-signing" in said
        keyfile = tmp_path / "k"
        keyfile.write_text("passphrase:given\n")
        s, source, said = start_signing(str(keyfile), tmp_path, links)
        assert source == "option" and said == f"signing on, key from --signing-key {keyfile}"
        assert s is not None and s.key != KEY  # the option wins over the stored key
    finally:
        links[0].close()


def test_unsigned_packets_are_told_once_per_source_then_rate_limited(tmp_path: Path) -> None:
    fc = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=1)
    a = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", fc.port), sysid=201)
    b = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", fc.port), sysid=202)
    try:
        signing, _, _ = start_signing(None, tmp_path, [fc])
        assert signing is None
        save_key(tmp_path / SET_KEY_FILE, KEY)
        signing, _, _ = start_signing(None, tmp_path, [fc])
        assert signing is not None

        def send(lk: ml.UdpLink, n: int) -> list:
            for _ in range(n):
                lk.send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)))
            lk.send(ml.gcs_heartbeat())  # read-only: let through unsigned
            got: list = []
            deadline = time.monotonic() + 2
            while time.monotonic() < deadline and not any(
                    m.get_type() == "HEARTBEAT" for m, _ in got):
                got += fc.recv(0.1)
            return got

        got = send(a, 3)
        assert [m.get_type() for m, _ in got] == ["HEARTBEAT"]  # the commands dropped
        now = 1000.0
        texts = [t for _, t in signing.tick(now)]
        told = [t for t in texts if "Signing on: unsigned from" in t]
        assert told == [f"Signing on: unsigned from 127.0.0.1:{a.port} dropped (3 so far); "
                        "that client needs the vehicle's key"], texts
        send(a, 2)
        send(b, 1)
        told = [t for _, t in signing.tick(now + 1.0) if "unsigned from" in t]
        assert told == [f"Signing on: unsigned from 127.0.0.1:{b.port} dropped (1 so far); "
                        "that client needs the vehicle's key"]  # a: not again so soon
        told = [t for _, t in signing.tick(now + TELL_EVERY_S + 0.1) if "unsigned from" in t]
        assert told == [f"Signing on: unsigned from 127.0.0.1:{a.port} dropped (5 so far); "
                        "that client needs the vehicle's key"]
        assert not [t for _, t in signing.tick(now + 3 * TELL_EVERY_S) if "unsigned" in t]
    finally:
        for lk in (fc, a, b):
            lk.close()


def test_status_reads_the_signed_flag_of_the_vehicles_heartbeat(tmp_path: Path) -> None:
    fc = ml.UdpLink(bind=("127.0.0.1", 0), sysid=1, compid=1)
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", fc.port), sysid=255)
    try:
        gcs.send(ml.gcs_heartbeat())
        fc.recv(1.0)  # the FC learns the client
        beats = []
        for signed in (False, True):
            if signed:
                fc.enable_signing(KEY)
            fc.send(ml.heartbeat(0, 0, ml.MAV_STATE_STANDBY))
            beats.append(next(m for m, _ in gcs.recv(1.0) if m.get_type() == "HEARTBEAT"))
        assert signing_line(beats[0], False).startswith("signing: off")
        assert signing_line(beats[1], False).startswith("signing: ON: the vehicle signs and "
                                                        "drops unsigned commands")
        assert "--signing-key" in signing_line(beats[1], False)
        assert signing_line(beats[1], True).startswith("signing: on (the vehicle signs;")
        assert signing_line(None, False).startswith("signing: unknown")
    finally:
        fc.close()
        gcs.close()
