"""Command protocol: every COMMAND_LONG/COMMAND_INT acked, to its sender; client helpers."""

import math

import numpy as np
import pytest

from common import mavlink as ml
from common.errors import CommandRefused, GcsTimeout
from common.frames import Home, LocalTangentPlane, enu_to_geodetic
from common.hil import state_messages
from common.mavlink.modes import HOLD, OFFBOARD
from common.state_layout import X_OMEGA0, X_PSI, X_X, X_Z
from fc.core.control import R_POS, R_VEL, R_YAW
from fc.core.guidance import T_T1, reference_at
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.vehicle import build_vehicle
from tests.protocol.test_fc_params import Vehicle


def _handlers(calls):
    def record(cmd, params, sender):
        calls.append((cmd, params, sender))
        return ml.MAV_RESULT_ACCEPTED

    def boom(cmd, params, sender):
        raise RuntimeError("handler bug")

    return {ml.MAV_CMD_COMPONENT_ARM_DISARM: record, ml.MAV_CMD_NAV_TAKEOFF: record,
            ml.MAV_CMD_DO_SET_MODE: record, ml.MAV_CMD_NAV_LAND: lambda c, p, s:
            ml.MAV_RESULT_TEMPORARILY_REJECTED, ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: boom,
            ml.MAV_CMD_MISSION_START: lambda c, p, s: "not a result"}


def test_client_commands_acked():
    calls = []
    with Vehicle(handlers=_handlers(calls)) as v:
        c = v.client()
        assert c.arm() == ml.MAV_RESULT_ACCEPTED
        assert c.takeoff(2.5) == ml.MAV_RESULT_ACCEPTED
        assert c.set_mode(ml.PX4_MAIN_AUTO, ml.PX4_AUTO_MISSION) == ml.MAV_RESULT_ACCEPTED
        arm, tko, mode = calls
        assert arm[1][0] == 1.0 and (arm[2].sysid, arm[2].compid) == (255, 190)
        assert tko[1][6] == 2.5 and math.isnan(tko[1][4])
        assert mode[1][:3] == (1.0, 4.0, 4.0)
        with pytest.raises(CommandRefused) as err:
            c.land()
        assert err.value.result == ml.MAV_RESULT_TEMPORARILY_REJECTED
        with pytest.raises(CommandRefused) as err:
            c.rtl()
        assert err.value.result == ml.MAV_RESULT_FAILED and v.svc.commands.handler_errors == 1
        with pytest.raises(CommandRefused) as err:
            c.mission_start()
        assert err.value.result == ml.MAV_RESULT_FAILED
        assert c.command_long(ml.MAV_CMD_DO_FLIGHTTERMINATION, require_accepted=False) == \
            ml.MAV_RESULT_UNSUPPORTED


def _direct(calls):
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    return FcMavlinkServices(fc, ParamRegistry(None), MissionStore(None),
                             handlers=_handlers(calls)), gcs


def test_ack_addressing_duplicates_and_command_int():
    calls = []
    svc, gcs = _direct(calls)
    from tests.protocol.test_mission_protocol import _from
    msg = _from(gcs, ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 0))
    svc.handle(msg, "gcs", 0.0)
    (ack, _), = gcs.recv(0.1)
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == \
        (ml.MAV_CMD_COMPONENT_ARM_DISARM, ml.MAV_RESULT_ACCEPTED, 255, 190)
    # A retransmission (confirmation 1) with the same params is acked again, not re-run.
    svc.handle(_from(gcs, ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 1)),
               "gcs", 0.5)
    assert len(calls) == 1 and len(gcs.recv(0.1)) == 1 and svc.commands.duplicates == 1
    # COMMAND_INT: lat/lon in degrees, frame passed on.
    svc.handle(_from(gcs, ml.command_int(1, 1, ml.MAV_CMD_NAV_TAKEOFF, 6, (0, 0, 0, math.nan),
                                         473977420, 85455940, 3.0)), "gcs", 1.0)
    cmd, params, sender = calls[-1]
    assert params[4] == pytest.approx(47.397742) and params[6] == 3.0 and sender.frame == 6
    assert gcs.recv(0.1)[0][0].result == ml.MAV_RESULT_ACCEPTED
    # Another system's command and another component's command are not answered.
    svc.handle(_from(gcs, ml.command_long(2, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,))), "g", 2)
    svc.handle(_from(gcs, ml.command_long(1, 100, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,))), "g", 2)
    assert gcs.recv(0.05) == [] and len(calls) == 2
    # Unknown command: UNSUPPORTED.
    svc.handle(_from(gcs, ml.command_long(0, 0, 31337)), "gcs", 3.0)
    assert gcs.recv(0.1)[0][0].result == ml.MAV_RESULT_UNSUPPORTED


def test_client_timeouts_are_typed():
    a, _b = ml.MemoryLink.pair(255, 190, 1, 1)
    from groundstation.gcs.client import MavClient
    c = MavClient(a)
    with pytest.raises(GcsTimeout):
        c.wait_heartbeat(0.1)
    with pytest.raises(GcsTimeout):
        c.command_long(ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=0.05, retries=1)
    hb = [m for m, _ in _b.recv(0.05) if m.get_type() == "HEARTBEAT"]
    assert hb and hb[0].type == ml.MAV_TYPE_GCS


# --- the real handlers, on the vehicle the process flies (fc.vehicle.vehicle) --------------

def _step(v, t_us, now_s):
    x = np.zeros(12)
    x[X_Z] = 2.0
    for m in state_messages(x, t_us, LocalTangentPlane(v.home)):
        if v.on_plant(m, now_s):
            v.control_tick(now_s)


def _acks_and_texts(gcs):
    got = [m for m, _ in gcs.recv(0.0)]
    return ([int(m.result) for m in got if m.get_type() == "COMMAND_ACK"],
            [str(m.text) for m in got if m.get_type() == "STATUSTEXT"])


def test_offboard_through_the_vehicle_needs_a_setpoint_and_holds_when_they_stop():
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc)

    def command(cmd, *params, now_s):
        gcs.send(ml.command_long(1, 1, cmd, params))
        for msg, addr in fc.recv(0.0):
            v.on_gcs(msg, addr, now_s)
        return _acks_and_texts(gcs)

    _step(v, 2000, 100.0)
    assert command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, now_s=100.0)[0] == \
        [ml.MAV_RESULT_ACCEPTED]
    base = float(ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    acks, texts = command(ml.MAV_CMD_DO_SET_MODE, base, float(OFFBOARD[0]), now_s=100.1)
    assert acks == [ml.MAV_RESULT_DENIED] and "Offboard denied: no recent setpoint" in texts
    gcs.send(ml.set_position_target_local_ned(0, 1, 1, (0.0, 0.0, -2.0), 0.0))
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, 100.2)
    acks, _ = command(ml.MAV_CMD_DO_SET_MODE, base, float(OFFBOARD[0]), now_s=100.3)
    assert acks == [ml.MAV_RESULT_ACCEPTED] and v.flight.mode == OFFBOARD
    _step(v, 4000, 101.1)  # 0.9 s after the setpoint: within COM_OF_LOSS_T (1 s)
    assert v.flight.mode == OFFBOARD
    _step(v, 6000, 101.3)
    assert v.flight.mode == HOLD
    assert "Offboard setpoints lost: holding" in _acks_and_texts(gcs)[1]


# --- goto, orbit, speed, loiter: the handlers MAVSDK's Action plugin reaches (issue 16) ----

HOME16 = Home(47.397742, 8.545594, 488.0)


def _flying(x_enu=(0.0, 0.0, 5.0), yaw=0.0):
    """A vehicle in the air at ``x_enu`` (m), armed, and a function to send it commands."""
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    v = build_vehicle(ParamRegistry(None), MissionStore(None), HOME16, 1, fc)
    x = np.zeros(12)
    x[X_PSI], x[X_X:X_Z + 1] = yaw, x_enu
    for m in state_messages(x, 2000, LocalTangentPlane(v.home)):
        if v.on_plant(m, 100.0):
            v.control_tick(100.0)

    def send(msg, now_s=100.0):
        gcs.send(msg)
        for m, addr in fc.recv(0.0):
            v.on_gcs(m, addr, now_s)
        acks, texts = _acks_and_texts(gcs)
        return acks, "".join(texts)

    return v, send


def _end_ref(v):
    ref = np.zeros(12)
    t_end = float(v.flight.table[-1, T_T1])
    reference_at(v.flight.table, t_end + 1.0, ref)
    return ref, t_end - v.flight.t_s


def _latlon_e7(e_m, n_m):
    lat, lon, _ = enu_to_geodetic(e_m, n_m, 0.0, HOME16)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def _run(v, seconds, dt_s=0.02):
    """Tick the vehicle ``seconds`` of sim time on a state that does not move (the
    reference is what is tested); the largest horizontal reference speed seen, m/s."""
    x = np.zeros(12)
    x[:X_OMEGA0] = v.flight.x[:X_OMEGA0]
    t_us = int(v.flight.t_s * 1e6)
    top = 0.0
    for _ in range(int(seconds / dt_s)):
        t_us += int(dt_s * 1e6)
        for m in state_messages(x, t_us, LocalTangentPlane(v.home)):
            if v.on_plant(m, 100.0):
                v.control_tick(100.0)
        top = max(top, math.hypot(v.flight.ref[R_VEL], v.flight.ref[R_VEL + 1]))
    return top


def test_reposition_flies_to_the_point_in_hold_with_speed_and_yaw():
    v, send = _flying()
    assert send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))[0] == [0]
    # MAVSDK's goto_location: COMMAND_INT, GLOBAL_INT (altitude AMSL), param1 -1, param2 1;
    # param4 yaw in radians, as PX4 reads it and MAVSDK sends it: east.
    x, y = _latlon_e7(0.0, 20.0)
    acks, texts = send(ml.command_int(1, 1, ml.MAV_CMD_DO_REPOSITION, 5,
                                      (-1.0, 1.0, 0.0, math.pi / 2), x, y, HOME16.alt_m + 8.0))
    assert acks == [ml.MAV_RESULT_ACCEPTED], texts
    assert v.flight.mode == HOLD
    top = _run(v, 40.0)
    ref = v.flight.ref
    assert ref[R_POS:R_POS + 3] == pytest.approx((0.0, 20.0, 8.0), abs=0.02)
    assert math.remainder(ref[R_YAW], 2 * math.pi) == pytest.approx(0.0, abs=1e-3)  # east
    assert top == pytest.approx(1.0, abs=0.02)  # NAV_CRUISE_SPD, the default ground speed
    # The same in GLOBAL_RELATIVE_ALT_INT at 3 m/s back to 20 m north of 0 (from where it
    # is): relative altitude, the speed as asked.
    x, y = _latlon_e7(0.0, -20.0)
    acks, _ = send(ml.command_int(1, 1, ml.MAV_CMD_DO_REPOSITION, 6,
                                  (3.0, 1.0, 0.0, math.nan), x, y, 5.0))
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    top = _run(v, 30.0)
    assert v.flight.ref[R_POS:R_POS + 3] == pytest.approx((0.0, -20.0, 5.0), abs=0.02)
    assert top == pytest.approx(3.0, abs=0.05)
    yaw = v.flight.ref[R_YAW]
    assert math.remainder(yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-3)  # kept
    # COMMAND_LONG: degrees and AMSL, as PX4 reads it; NaN lat/lon: here, at a new height.
    acks, _ = send(ml.command_long(1, 1, ml.MAV_CMD_DO_REPOSITION,
                                   (-1.0, 1.0, 0.0, math.nan, math.nan, math.nan,
                                    HOME16.alt_m + 3.0)))
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    _run(v, 30.0)
    # where the state is
    assert v.flight.ref[R_POS:R_POS + 3] == pytest.approx((0.0, 0.0, 3.0), abs=0.02)


def test_reposition_from_the_ground_takes_off_first():
    v, send = _flying((0.0, 0.0, 0.0))
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    x, y = _latlon_e7(0.0, 10.0)
    acks, _ = send(ml.command_int(1, 1, ml.MAV_CMD_DO_REPOSITION, 6, (-1.0, 1.0, 0.0, math.nan),
                                  x, y, 4.0))
    assert acks == [ml.MAV_RESULT_ACCEPTED] and v.flight.mode == HOLD
    ref, _ = _end_ref(v)
    assert ref[R_POS:R_POS + 3] == pytest.approx((0.0, 10.0, 4.0), abs=0.02)
    up = np.zeros(12)
    reference_at(v.flight.table, float(v.flight.plan.item_done_s[0][1]), up)
    assert up[:3] == pytest.approx((0.0, 0.0, 4.0), abs=0.02)  # straight up first


@pytest.mark.parametrize(("params", "words"), [
    ((-1.0, 1.0, 0.0, 0.0, 95.0, 8.5, 500.0), "(95.0, 8.5) is not a place"),
    ((40.0, 1.0, 0.0, 0.0, 47.3978, 8.5456, 500.0), "ground speed 40.0 m/s out of range"),
    ((-1.0, 1.0, 0.0, 0.0, 47.3978, 8.5456, 480.0), "altitude 480.0"),
    ((-1.0, 1.0, 0.0, math.inf, 47.3978, 8.5456, 500.0), "yaw inf rad"),
])
def test_reposition_refusals_name_the_value_and_change_nothing(params, words):
    v, send = _flying()
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    table = v.flight.table.copy()
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_REPOSITION, params))
    assert acks == [ml.MAV_RESULT_DENIED] and words in texts, texts
    assert np.array_equal(v.flight.table, table) and v.flight.goto is None


def test_reposition_disarmed_is_denied():
    v, send = _flying()
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_REPOSITION,
                                       (-1.0, 1.0, 0.0, 0.0, 47.3978, 8.5456, 500.0)))
    assert acks == [ml.MAV_RESULT_TEMPORARILY_REJECTED] and "not armed" in texts


def test_orbit_circles_the_centre_at_the_speed_facing_it():
    from fc.vehicle.navigation import ORBIT
    v, send = _flying((3.0, 0.0, 5.0))
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    # MAVSDK's do_orbit: radius 3 m (clockwise), 1.5 m/s, face the centre, centre = home,
    # its absolute altitude in GLOBAL_RELATIVE_ALT (3): AMSL, as PX4 flies it.
    x, y = _latlon_e7(0.0, 0.0)
    acks, texts = send(ml.command_int(1, 1, ml.MAV_CMD_DO_ORBIT, 3, (3.0, 1.5, 0.0, math.nan),
                                      x, y, HOME16.alt_m + 5.0))
    assert acks == [ml.MAV_RESULT_ACCEPTED], texts
    assert v.flight.mode == ORBIT
    hb = v.streams.build("HEARTBEAT")
    assert ml.px4_decode_custom_mode(hb.custom_mode) == (3, 1)  # PX4's POSCTL / ORBIT
    ref = np.zeros(12)
    t0 = v.flight.t_s
    angles = []
    for t in np.arange(t0 + 15.0, t0 + 600.0, 7.3):  # well after the rise; for minutes
        reference_at(v.flight.table, t, ref)
        assert math.hypot(ref[R_POS], ref[R_POS + 1]) == pytest.approx(3.0, abs=0.02)
        assert math.hypot(ref[R_VEL], ref[R_VEL + 1]) == pytest.approx(1.5, abs=1e-6)
        assert ref[R_POS + 2] == pytest.approx(5.0)
        to_centre = math.atan2(-ref[R_POS + 1], -ref[R_POS])
        off_centre = math.remainder(ref[R_YAW] - to_centre, 2 * math.pi)
        assert off_centre == pytest.approx(0.0, abs=0.02)
        # Clockwise seen from above: the velocity points clockwise (cross product < 0).
        assert ref[R_POS] * ref[R_VEL + 1] - ref[R_POS + 1] * ref[R_VEL] < 0
        angles.append(math.atan2(ref[R_POS + 1], ref[R_POS]))
    # Speed changes in flight: the orbit goes on at 2.5 m/s.
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (1.0, 2.5, -1.0, 0.0)))
    assert acks == [ml.MAV_RESULT_ACCEPTED], texts
    assert v.flight.mode == ORBIT
    reference_at(v.flight.table, t0 + 60.0, ref)
    assert math.hypot(ref[R_VEL], ref[R_VEL + 1]) == pytest.approx(2.5, abs=1e-6)
    # NAV_LOITER_UNLIM stops it: HOLD where the vehicle is.
    acks, _ = send(ml.command_long(1, 1, ml.MAV_CMD_NAV_LOITER_UNLIM, ()))
    assert acks == [ml.MAV_RESULT_ACCEPTED] and v.flight.mode == HOLD
    reference_at(v.flight.table, t0 + 60.0, ref)
    assert ref[R_POS:R_POS + 3] == pytest.approx((3.0, 0.0, 5.0))
    assert not ref[R_VEL:R_VEL + 3].any()


@pytest.mark.parametrize(("params", "words"), [
    ((0.5, 1.0, 0.0, 0.0, math.nan, math.nan, math.nan), "radius 0.5"),
    ((math.nan, 1.0, 0.0, 0.0, math.nan, math.nan, math.nan), "radius NaN"),
    ((5.0, 99.0, 0.0, 0.0, math.nan, math.nan, math.nan), "velocity 99.0"),
    ((5.0, 1.0, 7.0, 0.0, math.nan, math.nan, math.nan), "yaw behaviour 7.0"),
])
def test_orbit_refusals_name_the_value(params, words):
    v, send = _flying()
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_ORBIT, params))
    assert acks == [ml.MAV_RESULT_DENIED] and words in texts, texts
    assert v.flight.mode == HOLD


def test_orbit_on_the_ground_is_denied():
    v, send = _flying((0.0, 0.0, 0.0))
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_ORBIT, (5.0, 1.0, 0.0, 0.0)))
    assert acks == [ml.MAV_RESULT_TEMPORARILY_REJECTED] and "not flying" in texts


def test_change_speed_in_flight_changes_the_goto_and_the_leg():
    v, send = _flying()
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    x, y = _latlon_e7(0.0, 30.0)
    send(ml.command_int(1, 1, ml.MAV_CMD_DO_REPOSITION, 6, (-1.0, 1.0, 0.0, math.nan),
                        x, y, 5.0))
    assert _run(v, 5.0) == pytest.approx(1.0, abs=0.02)
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (1.0, 2.5, -1.0, 0.0)))
    assert acks == [ml.MAV_RESULT_ACCEPTED], texts
    assert v.flight.mode == HOLD and v.flight.goto is not None and v.flight.goto[2] == 2.5
    assert _run(v, 30.0) == pytest.approx(2.5, abs=0.05)
    assert v.flight.ref[R_POS:R_POS + 3] == pytest.approx((0.0, 30.0, 5.0), abs=0.02)
    # A planned leg (a mission's, from the ground) is replanned at the new speed.
    v, send = _flying((0.0, 0.0, 0.0))
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    send(ml.command_int(1, 1, ml.MAV_CMD_DO_REPOSITION, 6, (-1.0, 1.0, 0.0, math.nan),
                        x, y, 5.0))
    _, before = _end_ref(v)
    acks, _ = send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (1.0, 3.0, -1.0, 0.0)))
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    ref, after = _end_ref(v)
    # NAV_TRAJ 1: the leg's peak speed was MPC_XY_CRUISE (5 m/s), now 3 m/s: a longer plan.
    assert ref[R_POS:R_POS + 3] == pytest.approx((0.0, 30.0, 5.0), abs=0.02) and after > before
    peak = 0.0
    for t in np.arange(v.flight.t_s, v.flight.t_s + after, 0.05):
        reference_at(v.flight.table, t, ref)
        peak = max(peak, math.hypot(ref[R_VEL], ref[R_VEL + 1]))
    assert peak == pytest.approx(3.0)
    # -1: no change; a speed type it does not know, or a speed out of range: denied.
    assert send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (1.0, -1.0)))[0] == [0]
    assert _end_ref(v)[1] == pytest.approx(after)
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (5.0, 2.0)))
    assert acks == [ml.MAV_RESULT_DENIED] and "speed type 5.0" in texts
    acks, texts = send(ml.command_long(1, 1, ml.MAV_CMD_DO_CHANGE_SPEED, (1.0, 100.0)))
    assert acks == [ml.MAV_RESULT_DENIED] and "ground speed 100.0 m/s" in texts


def test_autopilot_version_has_the_package_version_and_the_git_commit():
    import importlib.metadata

    from fc.vehicle.streams import ROOT_DIR, encode_version, git_commit
    v, send = _flying()
    acks, _ = send(ml.command_long(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, (148.0,)))
    assert acks == [ml.MAV_RESULT_ACCEPTED]
    msg = v.streams.build("AUTOPILOT_VERSION")
    version = importlib.metadata.version("quad-smc-sitl")
    major, minor, patch = (int(p) for p in version.split(".")[:3])
    assert msg.flight_sw_version >> 8 == (major << 16 | minor << 8 | patch)
    commit = git_commit(ROOT_DIR)
    assert commit is not None and len(commit) == 40  # the tests run in a checkout
    # PX4's byte order: the first 16 hex digits as a little-endian uint64. The FC read the
    # commit when it started; one made since (the checkout is shared) is in HEAD's log.
    sent = bytes(msg.flight_custom_version)[::-1].hex()
    log = (ROOT_DIR / ".git" / "logs" / "HEAD").read_text().split()
    assert sent == commit[:16] or any(w.startswith(sent) for w in log), sent
    assert msg.capabilities & ml.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert encode_version("1.2.3") == 0x010203FF and encode_version("2.0.1rc1") == 0x020001C0
    assert encode_version("0.1.0.dev4") == 0x00010000 and encode_version("x") == 0


def test_git_commit_is_read_from_loose_and_packed_refs_and_worktrees(tmp_path):
    from fc.vehicle.streams import git_commit
    h1, h2 = "a" * 40, "0123456789abcdef" * 2 + "01234567"
    repo = tmp_path / "repo"
    (repo / ".git/refs/heads").mkdir(parents=True)
    (repo / ".git/HEAD").write_text("ref: refs/heads/main\n")
    assert git_commit(repo) is None  # no such ref yet
    (repo / ".git/packed-refs").write_text(f"# pack-refs\n{h2} refs/heads/main\n")
    assert git_commit(repo) == h2
    (repo / ".git/refs/heads/main").write_text(h1 + "\n")
    assert git_commit(repo) == h1  # a loose ref wins over the packed one
    (repo / ".git/HEAD").write_text(h2 + "\n")
    assert git_commit(repo) == h2  # detached
    wt = tmp_path / "wt"
    (repo / ".git/worktrees/wt").mkdir(parents=True)
    (repo / ".git/worktrees/wt/HEAD").write_text("ref: refs/heads/main\n")
    (repo / ".git/worktrees/wt/commondir").write_text("../..\n")
    wt.mkdir()
    (wt / ".git").write_text(f"gitdir: {repo / '.git/worktrees/wt'}\n")
    assert git_commit(wt) == h1
    assert git_commit(tmp_path / "nothing") is None


@pytest.mark.parametrize("command", [ml.MAV_CMD_DO_REPOSITION, ml.MAV_CMD_DO_ORBIT,
                                     ml.MAV_CMD_DO_CHANGE_SPEED, ml.MAV_CMD_NAV_LOITER_UNLIM])
def test_hostile_goto_orbit_speed_fields_never_fail_nor_fly_garbage(command):
    """Every combination of NaN, inf, huge, negative and zero fields is answered (never
    FAILED: no handler exception) and leaves a finite reference."""
    import itertools
    v, send = _flying()
    send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    values = (math.nan, math.inf, -math.inf, 1e30, -1.0, 0.0, 3.0)
    rng = np.random.default_rng(16)
    combos = list(itertools.product(values, repeat=2))
    for k, (u, w) in enumerate(combos):
        params = [float(rng.choice(values)) for _ in range(7)]
        params[0], params[6] = u, w
        acks, _ = send(ml.command_long(1, 1, command, params), now_s=100.0 + k)
        assert acks and acks[0] != ml.MAV_RESULT_FAILED, (params, acks)
        ref = np.zeros(12)
        reference_at(v.flight.table, v.flight.t_s + 5.0, ref)
        assert np.all(np.isfinite(ref)), (params, ref)
        assert np.all(np.isfinite(v.flight.table)), params
    assert v.services.commands.handler_errors == 0
