"""Every message the FC sends of its state (fc.vehicle.streams.SENDABLE) answers
MAV_CMD_REQUEST_MESSAGE and SET_MESSAGE_INTERVAL (a rate, -1 off, 0 back to the default),
the standard modes protocol (fc.vehicle.standard_modes) as QGroundControl reads it, and the
default rates of VFR_HUD and ALTITUDE (PX4's 4 Hz and 1 Hz), over the in-memory link with
the vehicle's wall time passed in."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from common import mavlink as ml
from common.frames import Home
from common.mavlink.modes import HOLD, LAND, MISSION, RTL, TAKEOFF
from fc.vehicle.params import ParamRegistry
from fc.vehicle.standard_modes import AVAILABLE
from fc.vehicle.stores import MissionStore
from fc.vehicle.streams import DEFAULT_STREAMS, ON_REQUEST, SENDABLE
from fc.vehicle.vehicle import Vehicle, build_vehicle


def _vehicle() -> tuple[Vehicle, ml.MemoryLink, ml.MemoryLink]:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    return build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc), fc, gcs


def _command(v: Vehicle, fc: ml.MemoryLink, gcs: ml.MemoryLink, cmd: int,
             params: tuple[float, ...], now_s: float) -> tuple[list[int], list[ml.MavMessage]]:
    """Send one COMMAND_LONG; (the ACK results, every message the FC sent)."""
    gcs.send(ml.command_long(1, 1, cmd, params))
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, now_s)
    got = [m for m, _ in gcs.recv(0.0)]
    return [int(m.result) for m in got if m.get_type() == "COMMAND_ACK"], got


def _counts(v: Vehicle, gcs: ml.MemoryLink, start_s: float, seconds: float) -> Counter[str]:
    """What the streams send over ``seconds`` of wall time, polled at 100 Hz."""
    gcs.recv(0.0)
    for k in range(int(seconds * 100)):
        v.poll(start_s + k * 0.01)
    return Counter(m.get_type() for m, _ in gcs.recv(0.0))


@pytest.mark.parametrize("name", SENDABLE)
def test_every_message_is_requestable_and_its_interval_settable(name: str) -> None:
    v, fc, gcs = _vehicle()
    msg_id = ml.message_id(name)
    acks, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id,), 1.0)
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    assert any(m.get_type() == name for m in got), [m.get_type() for m in got]
    # 5 Hz when asked: 10 in 2 s (the first at once).
    acks, _ = _command(v, fc, gcs, ml.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 200_000), 2.0)
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    n = _counts(v, gcs, 2.0, 2.0)[name]
    per = len(AVAILABLE) if name == "AVAILABLE_MODES" else 1  # every mode, each time
    assert 10 * per <= n <= 11 * per, n
    _, got = _command(v, fc, gcs, ml.MAV_CMD_GET_MESSAGE_INTERVAL, (msg_id,), 4.0)
    assert [m.interval_us for m in got if m.get_type() == "MESSAGE_INTERVAL"] == [200_000]
    _command(v, fc, gcs, ml.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, -1), 4.0)
    assert _counts(v, gcs, 4.0, 3.0)[name] == 0
    _command(v, fc, gcs, ml.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 0), 7.0)  # the default
    n = _counts(v, gcs, 7.0, 4.0)[name]
    if name in DEFAULT_STREAMS:
        assert n == pytest.approx(4.0 / DEFAULT_STREAMS[name], abs=1.01 + (
            0 if name != "CURRENT_MODE" else 1)), n
    else:
        assert name in ON_REQUEST and n == 0


def test_instrument_panel_rates_are_px4s() -> None:
    """VFR_HUD at 4 Hz and ALTITUDE at 1 Hz by default (PX4's MAVLINK_MODE_NORMAL)."""
    v, _, gcs = _vehicle()
    counts = _counts(v, gcs, 1.0, 10.0)
    assert 40 <= counts["VFR_HUD"] <= 41 and 10 <= counts["ALTITUDE"] <= 11, counts
    assert 5 <= counts["CURRENT_MODE"] <= 6  # the spec's nominal 0.5 Hz
    assert counts["AVAILABLE_MODES_MONITOR"] == 0  # the mode set never changed


def test_available_modes_one_by_one_as_qgc_asks_and_all_at_once() -> None:
    v, fc, gcs = _vehicle()
    msg_id = ml.message_id("AVAILABLE_MODES")
    seen, index = [], 1
    while True:  # QGC's StandardModes: index 1, then the next until mode_index == number
        acks, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id, index), 1.0)
        modes = [m for m in got if m.get_type() == "AVAILABLE_MODES"]
        assert acks == [ml.MAV_RESULT_ACCEPTED] and len(modes) == 1
        seen.append(modes[0])
        if modes[0].mode_index >= modes[0].number_modes:
            break
        index += 1
    by_name = {str(m.mode_name): m for m in seen}
    assert list(by_name) == ["Hold", "Takeoff", "Mission", "Return", "Land", "Offboard"]
    for name, mode, standard in (("Hold", HOLD, ml.MAV_STANDARD_MODE_NON_STANDARD),
                                 ("Takeoff", TAKEOFF, ml.MAV_STANDARD_MODE_TAKEOFF),
                                 ("Mission", MISSION, ml.MAV_STANDARD_MODE_MISSION),
                                 ("Return", RTL, ml.MAV_STANDARD_MODE_SAFE_RECOVERY),
                                 ("Land", LAND, ml.MAV_STANDARD_MODE_LAND)):
        assert by_name[name].custom_mode == ml.px4_custom_mode(*mode)
        assert by_name[name].standard_mode == standard
    _, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id, 0), 1.0)
    assert [m.mode_index for m in got if m.get_type() == "AVAILABLE_MODES"] == [1, 2, 3, 4, 5, 6]
    acks, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id, 7), 1.0)
    assert acks == [ml.MAV_RESULT_DENIED]
    assert any("no mode 7.0" in str(m.text) for m in got if m.get_type() == "STATUSTEXT")
    acks, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE, (msg_id, math.nan), 1.0)
    assert acks == [ml.MAV_RESULT_DENIED]


def test_current_mode_follows_a_mode_change_at_once_and_standard_mode_sets_it() -> None:
    v, fc, gcs = _vehicle()
    v.poll(1.0)
    gcs.recv(0.0)
    v.flight.mode = LAND  # as a failsafe or a command would
    v.poll(1.01)  # 10 ms later, not 2 s
    cur = [m for m, _ in gcs.recv(0.0) if m.get_type() == "CURRENT_MODE"]
    assert [(m.standard_mode, m.custom_mode) for m in cur] == [
        (ml.MAV_STANDARD_MODE_LAND, ml.px4_custom_mode(*LAND))]
    # DO_SET_STANDARD_MODE: a mode with no standard meaning is not one to ask for.
    acks, _ = _command(v, fc, gcs, ml.MAV_CMD_DO_SET_STANDARD_MODE,
                       (float(ml.MAV_STANDARD_MODE_NON_STANDARD),), 1.1)
    assert acks == [ml.MAV_RESULT_UNSUPPORTED]
    acks, _ = _command(v, fc, gcs, ml.MAV_CMD_DO_SET_STANDARD_MODE,
                       (float(ml.MAV_STANDARD_MODE_ORBIT),), 1.1)
    assert acks == [ml.MAV_RESULT_UNSUPPORTED]
    # Takeoff on the ground, disarmed: refused as DO_SET_MODE refuses it, with its reason.
    acks, got = _command(v, fc, gcs, ml.MAV_CMD_DO_SET_STANDARD_MODE,
                         (float(ml.MAV_STANDARD_MODE_TAKEOFF),), 1.2)
    plain, _ = _command(v, fc, gcs, ml.MAV_CMD_DO_SET_MODE, (
        float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(TAKEOFF[0]), float(TAKEOFF[1])), 1.3)
    assert acks == plain


def test_protocol_version_and_autopilot_version_say_what_the_vehicle_is() -> None:
    v, fc, gcs = _vehicle()
    _, got = _command(v, fc, gcs, ml.MAV_CMD_REQUEST_MESSAGE,
                      (ml.message_id("PROTOCOL_VERSION"),), 1.0)
    pv = next(m for m in got if m.get_type() == "PROTOCOL_VERSION")
    assert (pv.min_version, pv.max_version, pv.version) == (100, 200, 200)
    av = v.streams.build("AUTOPILOT_VERSION")
    for bit in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_C_CAST",
                "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
                "SET_ATTITUDE_TARGET", "MISSION_FENCE", "MISSION_RALLY"):
        assert av.capabilities & getattr(ml, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    # Not claimed: the deprecated float parameter bit, and bytewise encoding (every value
    # travels as REAL32, integers cast).
    assert not av.capabilities & ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert not av.capabilities & ml.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert av.flight_sw_version != 0 and av.uid != 0 and any(av.uid2)
    other, _, _ = _vehicle()
    other.sysid = 2
    assert other.streams.build("AUTOPILOT_VERSION").uid != av.uid  # vehicles differ
    assert v.streams.build("AUTOPILOT_VERSION").uid == av.uid  # and keep theirs


def test_protocol_version_is_packed_and_parsed_as_mavgen_defines_it() -> None:
    """PROTOCOL_VERSION is added to the dialect by hand (common.mavlink.dialect): its
    CRC_EXTRA is the one mavgen computes from the five fields of minimal.xml, and a packet
    round-trips through a MAVLink 2 parser."""
    from pymavlink.generator.mavcrc import x25crc  # mavgen's own CRC, in the test only

    fields = (("uint16_t", "version", 0), ("uint16_t", "min_version", 0),
              ("uint16_t", "max_version", 0), ("uint8_t", "spec_version_hash", 8),
              ("uint8_t", "library_version_hash", 8))
    crc = x25crc()
    crc.accumulate_str("PROTOCOL_VERSION ")
    for ftype, name, n in fields:
        crc.accumulate_str(f"{ftype} ")
        crc.accumulate_str(f"{name} ")
        if n:
            crc.accumulate([n])
    assert ml.crc_extra(300) == (crc.crc & 0xFF) ^ (crc.crc >> 8) == 217
    mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sent = ml.message("PROTOCOL_VERSION", version=200, min_version=100, max_version=200,
                      spec_version_hash=list(range(8)), library_version_hash=[9] * 8)
    buf = sent.pack(mav)
    assert buf[0] == 0xFD  # MAVLink 2 framing (id 300 does not fit MAVLink 1)
    (got,) = ml.mavlink.MAVLink(None).parse_buffer(buf)
    assert got.get_type() == "PROTOCOL_VERSION"
    assert (got.version, got.min_version, got.max_version) == (200, 100, 200)
    assert list(got.spec_version_hash) == list(range(8))
    assert list(got.library_version_hash) == [9] * 8


def test_vfr_hud_and_altitude_say_where_the_vehicle_is() -> None:
    """In flight, 5 m above home (AMSL 488 m), climbing at 1 m/s, 3 m/s east and 4 m/s north,
    heading north: VFR_HUD and ALTITUDE in MAVLink's units and frames."""
    import numpy as np

    from common.state_layout import X_DX, X_DY, X_DZ, X_PSI, X_Z

    v, _, _ = _vehicle()
    x = np.zeros(12)
    x[X_Z], x[X_DX], x[X_DY], x[X_DZ], x[X_PSI] = 5.0, 3.0, 4.0, 1.0, math.pi / 2  # ENU
    v.flight.set_state(x, 1.0)
    hud = v.streams.build("VFR_HUD")
    assert hud.alt == pytest.approx(v.home.alt_m + 5.0, abs=0.01)
    assert hud.groundspeed == pytest.approx(5.0) and hud.airspeed == pytest.approx(5.0)
    assert hud.climb == pytest.approx(1.0) and hud.heading == 0  # north (ENU yaw 90 deg)
    assert hud.throttle == 0  # disarmed: the rotors are stopped
    alt = v.streams.build("ALTITUDE")
    assert alt.altitude_relative == pytest.approx(5.0)
    assert alt.altitude_local == pytest.approx(5.0)
    assert alt.altitude_amsl == pytest.approx(v.home.alt_m + 5.0, abs=0.01)
    assert alt.time_usec == 1_000_000


def _heartbeats_after(v: Vehicle, fc: ml.MemoryLink, gcs: ml.MemoryLink, now_s: float,
                      sender: ml.MemoryLink) -> int:
    """A GCS heartbeat from ``sender`` handled at ``now_s``, then one poll: the FC's
    HEARTBEATs that reached ``gcs``."""
    sender.send(ml.gcs_heartbeat())
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, now_s)
    v.poll(now_s)
    return sum(m.get_type() == "HEARTBEAT" for m, _ in gcs.recv(0.0))


def test_a_ground_station_new_to_the_vehicle_gets_a_heartbeat_at_once() -> None:
    """Its connect waits on the vehicle's HEARTBEAT: one comes in answer to its first, not
    at the next 1 Hz one; its later heartbeats change nothing, nor (within GREET_MIN_S)
    does another newcomer's; after GREET_AFTER_S of silence it is greeted again."""
    from fc.vehicle.vehicle import GREET_AFTER_S, GREET_MIN_S

    v, fc, gcs = _vehicle()
    other = ml.MemoryLink(254, 190, name="other")
    fc.connect(other)
    _counts(v, gcs, 0.0, 0.5)  # the start's heartbeat gone by
    assert _heartbeats_after(v, fc, gcs, 0.6, gcs) == 1
    assert _heartbeats_after(v, fc, gcs, 0.61, gcs) == 0  # the same station again
    assert _heartbeats_after(v, fc, gcs, 0.6 + GREET_MIN_S / 2, other) == 0  # too soon
    assert _heartbeats_after(v, fc, gcs, 0.6 + 2 * GREET_MIN_S, other) == 0  # heard already
    later = 0.8 + GREET_AFTER_S + 0.5
    _counts(v, gcs, 0.81, later - 0.81)
    assert _heartbeats_after(v, fc, gcs, later, gcs) == 1
