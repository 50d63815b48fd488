"""Several vehicles and several clients at once (issue 5).

- Three vehicles side by side (sysid 1, 2, 3), each flown by a different client at the same
  time: MAVSDK on vehicle 1's API port, MAVProxy on vehicle 2's GCS port, `quad-gcs` on
  vehicle 3's listen port; none disturbs another (each ends with its own mission and gains).
- Two clients of one FC uploading missions at once: each has its own transfer (the second
  is not refused while the first is under way), and the one to end last is what the FC
  holds.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from common import mavlink as ml
from groundstation.gcs.client import MavClient
from groundstation.sitl.launcher import Sitl
from missions import mission_path, read_mission_file
from tests.process.test_mavproxy import fly_with_mavproxy
from tests.process.test_mavsdk import MavsdkClient, fly_with_mavsdk, free_port
from tests.sitl_helpers import quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]


def test_three_vehicles_three_clients_at_once(tmp_path: Path) -> None:
    api1, gcs2 = free_port(), free_port()
    obs = [ml.UdpLink(bind=("127.0.0.1", 0), sysid=250 + i, compid=190) for i in range(3)]
    errors: dict[str, BaseException] = {}

    def run(name: str, fn: Any, *args: Any) -> threading.Thread:
        def body() -> None:
            try:
                fn(*args)
            except BaseException as exc:  # reported by the main thread
                errors[name] = exc
        t = threading.Thread(target=body, name=name, daemon=True)
        t.start()
        return t

    try:
        with Sitl(tmp_path, ["--speed", "2"], "off") as sitl:
            v1 = sitl.add_vehicle(1, "none", f"127.0.0.1:{api1}")
            v2 = sitl.add_vehicle(2, f"127.0.0.1:{gcs2}", "none")
            v3 = sitl.add_vehicle(3, "none", "none")
            observers = []
            for lk, v in zip(obs, (v1, v2, v3), strict=True):
                lk.remote = ("127.0.0.1", int(v["listen"]))
                c = MavClient(lk, target_sysid=v["sysid"])
                c.wait_heartbeat(30)
                observers.append(c)
            sdk = MavsdkClient(api1, sysid=1)

            def quad_gcs_flight() -> None:
                conn = ("--connect", f"udpout:127.0.0.1:{v3['listen']}", "--sysid", "3")
                plan = mission_path("circle_land")
                for args in (("mission", "upload", str(plan)), ("arm",), ("takeoff", "1.5"),
                             ("land",)):
                    r = quad_gcs(*conn, *args)
                    assert r.returncode == 0, (args, r.stdout + r.stderr)
                observers[2].wait_for(lambda m: m.get_type() == "HEARTBEAT"
                                      and not m.base_mode & 128, 60, "vehicle 3 disarmed")

            try:
                threads = [run("mavsdk", fly_with_mavsdk, sdk),
                           run("mavproxy", fly_with_mavproxy, gcs2, tmp_path / "mp",
                               observers[1]),
                           run("quad-gcs", quad_gcs_flight)]
                for t in threads:
                    t.join(200)
                assert not any(t.is_alive() for t in threads), "a client did not finish"
            finally:
                sdk.close()
            if errors:
                raise AssertionError(f"clients failed: {errors!r}")
            # Each vehicle holds what its own client gave it, nothing of the others'.
            assert len(observers[0].mission_download()) == 3
            assert len(observers[1].mission_download()) == 5
            want3 = read_mission_file(mission_path("circle_land"))[0]
            assert len(observers[2].mission_download()) == len(want3)
            assert observers[0].param_get("SMC_K_Z") == pytest.approx(0.4, rel=1e-6)
            assert observers[1].param_get("SMC_K_Z") == pytest.approx(0.4, rel=1e-6)
            assert observers[2].param_get("SMC_K_Z") == pytest.approx(0.33234, rel=1e-6)
    finally:
        for lk in obs:
            lk.close()


def test_two_uploaders_at_once_each_completes_the_last_holds(tmp_path: Path) -> None:
    """Two ground stations (the same ids, other addresses) upload at once: each has its own
    transfer, so a second is not refused while the first is under way; the one to end last
    is the mission."""
    a = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    b = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)  # same ids, other address
    try:
        with Sitl(tmp_path, ["--speed", "1"], "off") as sitl:
            v = sitl.add_vehicle(1, "none", "none")
            for lk in (a, b):
                lk.remote = ("127.0.0.1", int(v["listen"]))
            ca, cb = MavClient(a), MavClient(b)
            ca.wait_heartbeat(30)
            cb.wait_heartbeat(30)
            mission = read_mission_file(mission_path("circle_land"))[0]
            # A starts an upload and answers only the first request, then B uploads whole.
            a.send(ml.mission_count(1, 1, len(mission)))
            req = ca.wait_for(lambda m: m.get_type() == "MISSION_REQUEST_INT", 3, "request 0")
            assert req.seq == 0
            cb.mission_upload(mission[:2])
            assert len(ca.mission_download()) == 2
            # A starts again and completes: its mission is the one held.
            ca.mission_upload(mission)
            assert len(cb.mission_download()) == len(mission)
    finally:
        a.close()
        b.close()
