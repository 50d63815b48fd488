"""QGroundControl's initial-connect sequence, walked by pymavlink (through common.mavlink)
against `quad-sitl up --gains missions/gains/paper-pso.parm`, in QGC's order and with QGC's
timeouts; every step must be answered. QGC itself is not run here (it has no Debian or PyPI
package); this is what it asks and how long it waits.

Followed: QGC's ``src/Vehicle/InitialConnectStateMachine`` as read in its source at commit
00f162c0, the QGC 4.4 line, whose sequence has both a PROTOCOL_VERSION step and the
standard modes step (run there in daily builds; QGC 5.0 runs it in every build, PR #12385,
and later dropped the PROTOCOL_VERSION step, so this walk is a superset of 5.x's). Its
states in ``_rgStates`` order are

1. REQUEST_MESSAGE AUTOPILOT_VERSION (capabilities, version, uid, git hash);
2. REQUEST_MESSAGE PROTOCOL_VERSION (none: MAVLink 1 for the session);
3. standard modes (``StandardModes::requestMode``): REQUEST_MESSAGE AVAILABLE_MODES with
   param2 = 1, 2, ... until mode_index == number_modes;
4. component information: REQUEST_MESSAGE COMPONENT_METADATA, then the deprecated
   COMPONENT_INFORMATION (UNSUPPORTED: QGC moves on at once);
5. parameters: PARAM_REQUEST_LIST, every index;
6. mission download; 7. geofence download (MISSION_FENCE capability);
8. rally point download (MISSION_RALLY capability);
9. initial connect complete; then the instrument panel and map read their streams.

QGC's timeouts (Vehicle.h): a command is resent after 3000 ms without an ACK, at most 3
times (its response check runs every 500 ms); a requested message must arrive within
1000 ms of the ACK (``RequestMessageCoordinator``); the plan managers (mission, fence,
rally) wait 1500 ms for each answer, 5 tries (``PlanManager``)."""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from common import mavlink as ml
from common.errors import GcsTimeout
from fc.vehicle.standard_modes import AVAILABLE
from groundstation.gcs.client import MavClient
from missions import Fence, FenceCircle, FencePolygon
from missions.rally import RallyPoint
from tests.process.test_sitl_up import start_up, stop_up
from tests.sitl_helpers import ROOT

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]

ACK_TIMEOUT_S = 3.0  # Vehicle::_mavCommandAckTimeoutMSecs
MAX_TRIES = 3  # Vehicle::_mavCommandMaxRetryCount
MESSAGE_WAIT_S = 1.0  # a requested message, after its ACK
PLAN_TIMEOUT_S, PLAN_TRIES = 1.5, 5  # PlanManager: each answer, retries
LAT, LON = 47.397742, 8.545594  # quad-sitl's home
# Not in pymavlink's dialects (QGC's ComponentInformationManager asks for them by number).
COMPONENT_METADATA, COMPONENT_INFORMATION = 397, 395


@dataclass
class Answer:
    result: int
    tries: int
    message: ml.MavMessage | None
    seconds: float


def request_message(c: MavClient, msg_id: int, param2: float = 0.0) -> Answer:
    """QGC's Vehicle::requestMessage: REQUEST_MESSAGE, resent (confirmation + 1) after
    3 s without an ACK, at most 3 tries; the message may come before or after the ACK and
    must come within 1 s of it."""
    known = ml.mavlink.mavlink_map.get(msg_id)
    name = known.msgname if known is not None else f"message {msg_id}"
    t0 = time.monotonic()
    for attempt in range(MAX_TRIES):
        c.link.send(ml.command_long(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id, param2),
                                    confirmation=attempt))
        ack, msg = None, None
        deadline = time.monotonic() + ACK_TIMEOUT_S
        try:
            while ack is None:
                m = c.wait_for(lambda m: m.get_type() in ("COMMAND_ACK", name),
                               deadline - time.monotonic(), "ACK")
                if m.get_type() == "COMMAND_ACK" and m.command == ml.MAV_CMD_REQUEST_MESSAGE:
                    ack = m
                elif m.get_type() == name:
                    msg = m
        except GcsTimeout:
            continue
        if ack.result == ml.MAV_RESULT_ACCEPTED and msg is None:
            msg = c.wait_for(lambda m: m.get_type() == name, MESSAGE_WAIT_S, name)
        return Answer(int(ack.result), attempt + 1, msg, time.monotonic() - t0)
    raise AssertionError(f"REQUEST_MESSAGE {msg_id}: no ACK in {MAX_TRIES} tries")


def _connect_steps(c: MavClient) -> dict[str, Answer]:
    """States 1..4: what REQUEST_MESSAGE gives."""
    out = {"AUTOPILOT_VERSION": request_message(c, ml.message_id("AUTOPILOT_VERSION")),
           "PROTOCOL_VERSION": request_message(c, ml.message_id("PROTOCOL_VERSION"))}
    index = 1
    while True:
        a = request_message(c, ml.message_id("AVAILABLE_MODES"), index)
        out[f"AVAILABLE_MODES {index}"] = a
        if a.message is None or a.message.mode_index >= a.message.number_modes:
            break
        index += 1
    out["COMPONENT_METADATA"] = request_message(c, COMPONENT_METADATA)
    out["COMPONENT_INFORMATION"] = request_message(c, COMPONENT_INFORMATION)
    return out


def _check_identity(steps: dict[str, Answer]) -> None:
    av = steps["AUTOPILOT_VERSION"].message
    assert av is not None
    for bit in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_C_CAST",
                "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "MISSION_FENCE",
                "MISSION_RALLY"):
        assert av.capabilities & getattr(ml, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    assert av.flight_sw_version >> 24 == 0 and (av.flight_sw_version >> 8) & 0xFFFF, \
        hex(av.flight_sw_version)  # 0.x.y: the package's version
    assert av.uid != 0
    pv = steps["PROTOCOL_VERSION"].message
    assert pv is not None and pv.max_version == 200 and pv.min_version == 100
    names = [str(steps[f"AVAILABLE_MODES {i}"].message.mode_name)  # type: ignore[union-attr]
             for i in range(1, len(AVAILABLE) + 1)]
    assert names == [m.name for m in AVAILABLE]
    for name in ("COMPONENT_METADATA", "COMPONENT_INFORMATION"):
        assert steps[name].result == ml.MAV_RESULT_UNSUPPORTED and steps[name].tries == 1


def _parameters(c: MavClient) -> tuple[int, int]:
    """State 5: PARAM_REQUEST_LIST; (param_count, indices received in the first pass)."""
    c.link.send(ml.param_request_list(1, 1))
    seen: set[int] = set()
    count = -1
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and (count < 0 or len(seen) < count):
        m = c.wait_for(lambda m: m.get_type() == "PARAM_VALUE", deadline - time.monotonic(),
                       "PARAM_VALUE")
        count = int(m.param_count)
        seen.add(int(m.param_index))
    return count, len(seen)


def _prepare_plan(c: MavClient) -> tuple[Fence, tuple[RallyPoint, ...]]:
    """A fence and a rally point, as an earlier session left them, for QGC to download."""
    d = 0.001
    fence = Fence((FencePolygon(True, ((LAT - d, LON - d), (LAT + d, LON - d),
                                       (LAT + d, LON + d), (LAT - d, LON + d))),),
                  (FenceCircle(False, (LAT + d / 2, LON), 20.0),))
    rally: tuple[RallyPoint, ...] = ((LAT + d / 2, LON + d / 2, 15.0),)
    c.fence_upload(fence)
    c.rally_upload(rally)
    return fence, rally


def _panel(c: MavClient, seconds: float) -> Counter[str]:
    """What the instrument panel and map get over ``seconds``."""
    counts: Counter[str] = Counter()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for m, _ in c.link.recv(min(0.1, max(0.0, end - time.monotonic()))):
            counts[m.get_type()] += 1
    return counts


def test_qgc_initial_connect_sequence_is_answered_in_full(tmp_path: Path) -> None:
    gcs = ml.UdpLink(bind=("127.0.0.1", 0), sysid=255, compid=190)
    api = ml.UdpLink(bind=("127.0.0.1", 0))
    api_port = api.port
    api.close()
    proc, lines = start_up("--gcs-target", f"127.0.0.1:{gcs.port}", "--api-base",
                           str(api_port), "--state-dir", str(tmp_path), "--gains",
                           str(ROOT / "missions/gains/paper-pso.parm"), "--speed", "1")
    try:
        assert any("SITL up" in line for line in lines), "".join(lines)
        c = MavClient(gcs)
        c.wait_heartbeat(30.0)
        fence, rally = _prepare_plan(c)
        steps = _connect_steps(c)
        _check_identity(steps)
        count, first_pass = _parameters(c)
        assert count > 100 and first_pass == count, (count, first_pass)
        assert c.mission_download(PLAN_TIMEOUT_S, PLAN_TRIES) == ()
        got_fence = c.fence_download(PLAN_TIMEOUT_S, PLAN_TRIES)
        assert len(got_fence.polygons) == 1 and len(got_fence.circles) == 1
        got_rally = c.rally_download(PLAN_TIMEOUT_S, PLAN_TRIES)
        assert len(got_rally) == 1 and got_rally[0] == pytest.approx(rally[0], abs=1e-6)
        counts = _panel(c, 10.0)
        # PX4's rates: VFR_HUD 4 Hz, ALTITUDE 1 Hz; the map's GLOBAL_POSITION_INT 5 Hz.
        assert 36 <= counts["VFR_HUD"] <= 44 and 9 <= counts["ALTITUDE"] <= 11, counts
        for name in ("HEARTBEAT", "SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE",
                     "HOME_POSITION", "GPS_RAW_INT", "BATTERY_STATUS", "EXTENDED_SYS_STATE",
                     "CURRENT_MODE"):
            assert counts[name] > 0, (name, counts)
        hud = c.wait_for(lambda m: m.get_type() == "VFR_HUD", 1.0, "VFR_HUD")
        assert math.isfinite(hud.alt) and abs(hud.alt - 488.0) < 1.0  # home's AMSL
        slowest = max(steps.values(), key=lambda a: a.seconds)
        print(f"QGC connect: {len(steps)} REQUEST_MESSAGE steps, every one on its first "
              f"try: {all(a.tries == 1 for a in steps.values())}; slowest "
              f"{slowest.seconds * 1000:.0f} ms; {count} parameters in one pass; "
              f"VFR_HUD {counts['VFR_HUD'] / 10:.1f} Hz, ALTITUDE "
              f"{counts['ALTITUDE'] / 10:.1f} Hz")
        assert all(a.tries == 1 for a in steps.values())
        flat = [c for v in got_fence.polygons[0].vertices for c in v]
        assert flat == pytest.approx([c for v in fence.polygons[0].vertices for c in v],
                                     abs=1e-6)
    finally:
        stop_up(proc)
        gcs.close()
