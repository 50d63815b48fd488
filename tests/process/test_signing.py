"""MAVLink 2 signing (issue 7): with a key on the FC, a signed quad-gcs flies; an unsigned
client and one with the wrong key change nothing; a captured signed packet replayed later is
refused; the signing timestamp persists."""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from common.errors import LinkTimeout, QuadError
from fc.vehicle.security import key_from_file, key_from_passphrase
from groundstation.gcs.client import MavClient
from tests.sitl_helpers import Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]


def client(port: int, key: bytes | None, sysid: int,
           hear: bool = True) -> tuple[ml.UdpLink, MavClient]:
    lk = ml.UdpLink(bind=("127.0.0.1", 0), remote=("127.0.0.1", port), sysid=sysid, compid=190)
    if key is not None:
        lk.enable_signing(key)
    c = MavClient(lk)
    lk.send(ml.gcs_heartbeat())  # so that the listen port knows us
    if hear:  # a client with the wrong key cannot even read the FC's signed packets
        c.wait_heartbeat(10)
    return lk, c


def test_signed_gcs_flies_others_change_nothing_and_replays_are_refused(tmp_path: Path) -> None:
    keyfile = tmp_path / "fc.key"
    keyfile.write_text("passphrase:quad smc sitl\n")
    key = key_from_file(keyfile)
    assert key == key_from_passphrase("quad smc sitl")
    with Vehicle(tmp_path / "v", paused=False, fc_args=["--signing-key", str(keyfile)]) as veh:
        port = int(veh.v["listen"])
        before = veh.client.param_get("SMC_K_Z")  # reading needs no key
        # Unsigned and wrongly signed clients: their writes and commands are dropped.
        for key_used, sysid in ((None, 201), (key_from_passphrase("wrong"), 202)):
            lk, c = client(port, key_used, sysid, hear=key_used is None)
            with pytest.raises((LinkTimeout, QuadError)):
                c.param_set("SMC_K_Z", 0.9, timeout_s=0.5, retries=1)
            with pytest.raises((LinkTimeout, QuadError)):
                c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), timeout_s=0.5,
                               retries=1)
            lk.close()
        assert veh.client.param_get("SMC_K_Z") == before
        # The refused packets are counted where a ground station sees them.
        veh.client.wait_for(lambda m: m.get_type() == "SYS_STATUS" and m.errors_comm >= 4, 5,
                            "SYS_STATUS counting the refused packets")
        hb = veh.client.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3, "heartbeat")
        assert not hb.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
        # A signed client changes things; capture one of its signed packets.
        lk, c = client(port, key, 203)
        captured = lk.pack(ml.param_set(1, 1, "SMC_K_Z", 0.7))
        lk._sendto(captured, ("127.0.0.1", port))
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not math.isclose(
                c.param_get("SMC_K_Z"), 0.7, rel_tol=1e-6):
            time.sleep(0.05)
        assert c.param_get("SMC_K_Z") == pytest.approx(0.7, rel=1e-6)
        c.param_set("SMC_K_Z", 0.5)  # a later signed packet
        lk._sendto(captured, ("127.0.0.1", port))  # the old one again: a replay
        time.sleep(0.5)
        assert c.param_get("SMC_K_Z") == pytest.approx(0.5, rel=1e-6)
        lk.close()
        # The real quad-gcs, signed, arms and takes off.
        listen = veh.listen
        for args in (("arm",), ("takeoff", "1.5")):
            r = quad_gcs("--connect", listen, "--signing-key", str(keyfile), "--gcs-sysid", "204",
                         *args)
            assert r.returncode == 0, r.stdout + r.stderr
        veh.client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.0, 20,
                            "the signed take-off")
        r = quad_gcs("--connect", listen, "--gcs-sysid", "205", "--timeout", "2", "land")
        assert r.returncode == 3  # unsigned: no answer, and no landing
        stamp = json.loads((veh.v["dir"] / "signing.json").read_text())["timestamp"]
        assert stamp > 0
        texts = list(veh.client.statustexts)
    assert any("Signing:" in t and "dropped" in t for t in texts), texts


def _setup(port: int, key: bytes, timestamp: int) -> str:
    """Send SETUP_SIGNING on the FC's setup link, as the launcher does; its answer."""
    lk = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            lk.send_to(ml.setup_signing(1, 1, key, timestamp), ("127.0.0.1", port))
            for m, _ in lk.recv(0.3):
                if m.get_type() == "STATUSTEXT":
                    return str(m.text)
        raise AssertionError("no answer to SETUP_SIGNING")
    finally:
        lk.close()


def test_setup_signing_on_the_launchers_link_only_kept_never_logged(tmp_path: Path) -> None:
    key = key_from_passphrase("handed over by the launcher")
    logs = []
    with Vehicle(tmp_path / "v", paused=False, fc_args=["--setup-port", "0"]) as veh:
        port = int(veh.v["listen"])
        setup_port = int(veh.v["fc"].ready["setup"])
        # On a GCS link SETUP_SIGNING is not trusted: nothing changes.
        veh.gcs.send(ml.setup_signing(1, 1, key, 0))
        lk, c = client(port, None, 201)
        c.param_set("SMC_K_Z", 0.95)  # unsigned still works
        lk.close()
        # From the launcher's link: signing on, unsigned writes refused, signed ones taken.
        assert _setup(setup_port, key, 0) == "Signing: key set by the launcher"
        lk, c = client(port, None, 202)
        with pytest.raises((LinkTimeout, QuadError)):
            c.param_set("SMC_K_Z", 0.9, timeout_s=0.5, retries=1)
        lk.close()
        lk, c = client(port, key, 203)
        c.param_set("SMC_K_Z", 0.8)
        lk.close()
        key_file = veh.v["dir"] / "signing-key.bin"
        assert key_file.read_bytes() == key and (key_file.stat().st_mode & 0o077) == 0
        logs.append(Path(veh.v["log"]))
    # Restarted on the same state: the key is kept, signing is on from the start.
    with Vehicle(tmp_path / "v", paused=False, fc_args=["--setup-port", "0"]) as veh:
        port = int(veh.v["listen"])
        lk, c = client(port, None, 204)
        with pytest.raises((LinkTimeout, QuadError)):
            c.param_set("SMC_K_Z", 0.9, timeout_s=0.5, retries=1)
        lk.close()
        # An all-zero key switches it off again and forgets the kept key.
        assert _setup(int(veh.v["fc"].ready["setup"]), bytes(32), 0) == \
            "Signing: off (set by the launcher)"
        lk, c = client(port, None, 205)
        c.param_set("SMC_K_Z", 0.85)
        lk.close()
        assert not key_file.exists()
        logs.append(Path(veh.v["log"]))
        state = veh.v["dir"]
    # The key appears nowhere in the FC's logs or its state files.
    for f in [*logs, *state.rglob("*")]:
        if f.is_file():
            assert key not in f.read_bytes(), f


def test_a_key_left_by_an_earlier_run_is_said_and_no_signing_lets_mavsdk_fly(
        tmp_path: Path) -> None:
    """Issue 15: after `quad-sitl up --signing-key K`, a plain `quad-sitl up` on the same
    state dir signs with the stored key and says so (launcher and FC, per vehicle); an
    unsigned client's dropped packet is told once on the FC's stderr, naming its address;
    `--no-signing` removes the key, says signing is off, and MAVSDK (unsigned) takes off
    and lands."""
    from tests.process.test_mavsdk import MavsdkClient, free_port, healthy, wait_until
    from tests.process.test_sitl_up import start_up, stop_up

    keyfile = tmp_path / "key"
    keyfile.write_text("passphrase:left behind\n")
    state = tmp_path / "state"
    base = ("--state-dir", str(state), "--telemetry", "off", "--gcs-target", "none")
    proc, lines = start_up(*base, "--signing-key", str(keyfile), "--api-base", str(free_port()))
    stop_up(proc)
    assert "vehicle 1 signing: on, key from --signing-key" in "".join(lines), lines
    assert (state / "vehicle1" / "signing-key.bin").exists()

    # A plain run on the same state dir: signing ON, the stored key named, the way out too.
    proc, lines = start_up(*base, "--api-base", str(free_port()))
    text = "".join(lines)
    try:
        assert "vehicle 1 signing: ON, with the key an earlier run left in " \
               f"{state / 'vehicle1' / 'signing-key.bin'}" in text, text
        assert "--no-signing" in text
        listen = int(re.search(r"listens on udpout:127\.0\.0\.1:(\d+)", text).group(1))
        lk, c = client(listen, None, 201)
        for _ in range(3):  # unsigned commands: dropped, told once for this address
            lk.send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)))
            time.sleep(0.1)
        where = f"unsigned from 127.0.0.1:{lk.port} dropped"
        told = c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and where in str(m.text)
                          .replace("\x00", "") or False, 5, "the drop told")
        assert told is not None
        lk.close()
    finally:
        stop_up(proc)
    fc_err = (state / "vehicle1" / "fc1.stderr").read_text()
    assert "signing on, key from " in fc_err and "set by a launcher in an earlier run" in fc_err
    assert fc_err.count(f"Signing on: unsigned from 127.0.0.1:{lk.port}") == 1, fc_err

    # --no-signing: the key goes, the launcher says signing is off, MAVSDK flies (at 3x, as
    # PX4 users run MAVSDK against a sped-up SITL: its waits are on the vehicle's state).
    api = free_port()
    proc, lines = start_up(*base, "--no-signing", "--api-base", str(api), "--speed", "3")
    sdk = None
    try:
        text = "".join(lines)
        assert "vehicle 1 signing: off (--no-signing removed the key left in" in text, text
        assert not (state / "vehicle1" / "signing-key.bin").exists()
        sdk = MavsdkClient(api, sysid=1)
        wait_until(lambda: healthy(sdk), 30, "MAVSDK health all good")
        sdk.action.set_takeoff_altitude(2.0)
        sdk.action.arm()
        sdk.action.takeoff()
        wait_until(lambda: sdk.rel_alt() > 1.8, 30, "climb to 2 m")
        sdk.action.land()
        wait_until(lambda: not sdk.tel.armed(), 40, "landed and disarmed")
        assert abs(sdk.rel_alt()) < 0.2
    finally:
        if sdk is not None:
            sdk.close()
        stop_up(proc)
