"""MAVLink 2 signing (issue 7): with a key on the FC, a signed quad-gcs flies; an unsigned
client and one with the wrong key change nothing; a captured signed packet replayed later is
refused; the signing timestamp persists."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest

from common import link as ml
from common.errors import LinkTimeout, QuadError
from fc.security import key_from_file, key_from_passphrase
from groundstation.mavclient import MavClient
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
