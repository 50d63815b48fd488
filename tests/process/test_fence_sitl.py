"""The uploaded geofence in the real FC process (issue 7): `quad-gcs fence upload` of the
shipped example, an FC restart that keeps it, and an offboard flight out of the inclusion
polygon that ends in GF_ACTION (RTL), reported by STATUSTEXT naming the zone."""

from __future__ import annotations

import math
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import RTL
from fc.core import flightlog
from fc.core.geofence import local_zones, zone_violation
from fc.vehicle.stores import FenceStore
from groundstation.sitl import runner as procs
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import wait_armable
from missions import read_plan_fence, write_plan
from missions.model import Fence, FenceCircle
from tests.sitl_helpers import ROOT, Vehicle, quad_gcs

pytestmark = [pytest.mark.timeout(180), pytest.mark.usefixtures("kernels_warm")]
EXAMPLE = ROOT / "missions" / "fence_example.plan"
LAT, LON = Home().lat_deg, Home().lon_deg


def test_polygon_fence_uploaded_kept_across_a_restart_and_a_breach_returns_home(
        tmp_path: Path) -> None:
    fence, _ = read_plan_fence(EXAMPLE)
    zones = local_zones(fence, Home())
    # Lockstep paced at 3 x real time: the client must see positions inside the fence
    # before the breach, and ground-station streams run on wall time (unpaced, the flight
    # to the edge can be over between two of them).
    with Vehicle(tmp_path, pacing=["--speed", "3.0"], paused=False) as veh:
        c = veh.client
        up = quad_gcs("--connect", veh.listen, "fence", "upload", str(EXAMPLE))
        assert up.returncode == 0, up.stderr
        c.param_set("GF_ACTION", 3.0)  # RTL
        # The FC stops and starts again on the same state directory: the fence is kept.
        fc = veh.v["fc"]
        os.kill(fc.pid, signal.SIGTERM)
        fc.proc.wait(10)
        assert FenceStore(veh.v["dir"] / "fence.json").get() == fence
        while veh.gcs.recv(0.1):  # what the old FC said last is not the new one speaking
            pass
        c._pending.clear()
        fc2 = procs.start("fc-restarted", [
            "fc", "--plant", f"127.0.0.1:{veh.v['plant_port']}", "--gcs-target",
            f"127.0.0.1:{veh.gcs.port}", "--api-target", "none", "--listen",
            str(veh.v["listen"]),  # the same client port again, for quad-gcs
            "--state-dir", str(veh.v["dir"])], tmp_path, cpu=0)  # with its plant, as Sitl does
        veh.sitl.children.append(fc2)
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 20, "heartbeat of the new FC")
        wait_armable(c)
        assert len(c.mission_download(mission_type=ml.MAV_MISSION_TYPE_FENCE)) == 6
        st = c.wait_for(lambda m: m.get_type() == "SYS_STATUS", 5, "SYS_STATUS")
        fence_bit = ml.MAV_SYS_STATUS_GEOFENCE
        assert st.onboard_control_sensors_present & fence_bit  # a fence acts now
        assert st.onboard_control_sensors_health & fence_bit  # and the vehicle is inside

        c.arm()
        c.takeoff(2.0)
        c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "takeoff complete" in m.text,
                   30, "take-off complete")
        target = (8.0, 0.0, -2.0)  # NED: 8 m north, through the polygon's edge at ~4.7 m
        for _ in range(5):
            c.goto_local_ned(target, 0.0)
            time.sleep(0.02)
        c.set_mode(6)  # offboard
        last_inside_ms = None
        breach_text = None
        after_text_ms = None
        rtl_seen = False
        next_sp = 0.0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (after_text_ms is None or not rtl_seen):
            if time.monotonic() >= next_sp:
                c.goto_local_ned(target, 0.0)
                next_sp = time.monotonic() + 0.05
            m = c.wait_for(lambda m: m.get_type() in ("LOCAL_POSITION_NED", "STATUSTEXT",
                                                      "HEARTBEAT"), 5, "position or text")
            if m.get_type() == "HEARTBEAT":
                rtl_seen = rtl_seen or (breach_text is not None and ml.px4_decode_custom_mode(
                    m.custom_mode) == RTL)
            elif m.get_type() == "LOCAL_POSITION_NED":
                if breach_text is not None:
                    after_text_ms = m.time_boot_ms  # the FC's sim time just after the text
                elif zone_violation(zones, m.y, m.x) is None:  # (east, north)
                    last_inside_ms = m.time_boot_ms
            elif "Geofence" in c.statustexts[-1] and c.statustexts[-1].endswith("rtl"):
                breach_text = c.statustexts[-1]
        assert breach_text is not None, list(c.statustexts)
        assert breach_text.startswith("Geofence: outside inclusion polygon 1 ("), breach_text
        beyond_m = float(re.search(r"\(([\d.]+) m beyond", breach_text).group(1))  # type: ignore[union-attr]
        assert beyond_m < 0.2  # caught at the edge, not somewhere past it
        assert last_inside_ms is not None and after_text_ms is not None
        assert rtl_seen, "no RTL after the breach"
        home = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                          and math.hypot(m.x, m.y) < 0.5, 60, "back over home")
        assert home.time_boot_ms > after_text_ms
        c.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Landing detected" in m.text, 60,
                   "landing at home")
        # On the ground at home, now inside an exclusion circle: arming is refused, saying why.
        no_home = tmp_path / "no-home.plan"
        write_plan(no_home, (), None, Fence(circles=(FenceCircle(False, (LAT, LON), 2.0),)))
        assert quad_gcs("--connect", veh.listen, "fence", "upload", str(no_home)).returncode == 0
        refused = quad_gcs("--connect", veh.listen, "arm")
        assert refused.returncode == 1, refused
        assert "Preflight Fail: outside the geofence: inside exclusion circle 1" in refused.stderr
        down = tmp_path / "down.plan"
        assert quad_gcs("--connect", veh.listen, "fence", "download", str(down)).returncode == 0
        assert read_plan_fence(down)[0].circles[0].radius_m == 2.0
    # The restarted FC's log (complete once it has stopped): every control tick's state and
    # every STATUSTEXT stamped with the tick's sim time. Detection = text time - first tick
    # whose position is outside the fence.
    log = read_flight_log(fc2.ready["log"])
    x = flightlog.columns(log.rows)["x"]
    outside = [zone_violation(zones, float(e), float(n)) is not None
               for e, n in zip(x[:, 3], x[:, 4], strict=True)]
    t_cross = float(log.t_s[outside.index(True)])
    t_text = next(t for t, text in log.texts if text.startswith("Geofence: outside"))
    detect_s = t_text - t_cross
    tick_s = float(np.median(np.diff(log.t_s)))
    assert 0.0 <= detect_s <= tick_s + 1e-9, (detect_s, tick_s)  # in the tick it crossed
    landed = [t for t, text in log.texts if text.startswith("Landing detected")]
    assert landed and landed[-1] > t_text  # RTL ended on the ground, disarmed
    from tests.figures import record

    record("geofence_polygon_breach", outcome="rtl, landed at home, disarmed",
           detect_sim_s=round(detect_s, 4), control_tick_s=round(tick_s, 4),
           beyond_edge_m=beyond_m, landed_after_sim_s=round(landed[-1] - t_text, 2),
           back_home_sim_s=round((home.time_boot_ms - after_text_ms) * 1e-3, 2))
