"""The FC's attitude failure detector (PX4's FD_FAIL_R / FD_FAIL_P), what it does in each
phase of a flight as PX4's commander does (within the take-off window, COM_SPOOLUP_TIME + 3 s
after the arm, it disarms; later it warns, or with CBRK_FLIGHTTERM set off its key it
terminates the flight), and the FC's answer to the
plant's crash report (issue 16), through the vehicle fed state messages with their sim
times (fc.vehicle.vehicle.build_vehicle over a MemoryLink, no sockets, as
tests/protocol/test_stale_state.py does). The plant's side is tests/unit/test_crash.py,
the processes tests/process/test_crash.py."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common.frames import Home, LocalTangentPlane
from common.hil import PLANT_COMPID, crash_report, state_messages
from fc.vehicle.failsafes import AttitudeFailure
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import PlantRecorder, Vehicle, build_vehicle

T0_US = 1_000_000
DT_US = 2000  # 500 Hz


def _vehicle(**params: float) -> tuple[Vehicle, ml.MemoryLink, PlantRecorder]:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    plant = PlantRecorder()
    reg = ParamRegistry(None)
    for name, value in params.items():
        assert reg.set(name, value)[0], name
    v = build_vehicle(reg, MissionStore(None), Home(), 1, fc, plant=plant)
    return v, gcs, plant


def _x(z_m: float = 2.0, roll_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
    """A core state (ENU/FLU) at ``z_m`` with the given NED roll and pitch."""
    x = np.zeros(12)
    x[5] = z_m
    x[0], x[1] = math.radians(roll_deg), -math.radians(pitch_deg)  # NED pitch = -theta
    return x


def _step(v: Vehicle, x: np.ndarray, t_us: int, report: str | None = None) -> None:
    """One plant state step (with the plant's crash report ahead of it), then the tick."""
    msgs: list[Any] = list(state_messages(x, t_us, LocalTangentPlane(v.home)))
    if report is not None:
        mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=PLANT_COMPID)
        msgs.insert(0, ml.mavlink.MAVLink(None).parse_char(crash_report(report).pack(mav)))
    due = [v.on_plant(m, t_us * 1e-6) for m in msgs]
    if due[-1]:
        v.control_tick(t_us * 1e-6)


def _texts(gcs: ml.MemoryLink) -> list[tuple[int, str]]:
    return [(int(m.severity), str(m.text)) for m, _ in gcs.recv(0.0)
            if m.get_type() == "STATUSTEXT"]


def _told(gcs: ml.MemoryLink) -> tuple[set[int], str]:
    """The severities and the text of the STATUSTEXT chunks since the last look, joined."""
    texts = _texts(gcs)
    return {sev for sev, _ in texts}, "".join(t for _, t in texts)


def _armed_at(v: Vehicle, gcs: ml.MemoryLink, t_us: int = T0_US) -> None:
    _step(v, _x(), t_us)
    assert v.flight.arm(v.plant_alive()) is None
    _texts(gcs)


def _last_actuator_armed(plant: PlantRecorder) -> bool:
    msg = ml.mavlink.MAVLink(None).parse_char(plant.sent[-1])
    return bool(msg.mode & 128) and any(c > 0 for c in msg.controls[:4])


def _status(v: Vehicle) -> int:
    return int(v.streams.build("HEARTBEAT").system_status)


def test_roll_past_fd_fail_r_for_fd_fail_r_ttri_on_take_off_disarms_at_that_tick() -> None:
    # Armed 2 ms before the excursion: well inside the take-off window (lockdown).
    v, gcs, plant = _vehicle()
    _armed_at(v, gcs)
    start = T0_US + DT_US
    for k in range(150):  # 0.298 s past 60 deg: armed
        _step(v, _x(roll_deg=70.0), start + k * DT_US)
        assert v.flight.armed, k
    assert _last_actuator_armed(plant) and _status(v) == ml.MAV_STATE_ACTIVE
    _step(v, _x(roll_deg=70.0), start + 150 * DT_US)  # 0.300 s
    assert not v.flight.armed and not _last_actuator_armed(plant)  # this tick's answer
    texts = _texts(gcs)
    assert {sev for sev, _ in texts} == {0}  # MAV_SEVERITY_EMERGENCY
    assert "".join(t for _, t in texts) == \
        "Attitude failure: roll 70 deg past FD_FAIL_R 60 deg for 0.30 s: disarmed"
    assert _status(v) == ml.MAV_STATE_EMERGENCY
    # Armed again, the crash is over.
    _step(v, _x(z_m=0.0), start + 151 * DT_US)
    assert v.flight.arm(v.plant_alive()) is None
    _step(v, _x(z_m=0.0), start + 152 * DT_US)
    assert v.flight.armed and _status(v) == ml.MAV_STATE_ACTIVE


def test_a_break_in_the_spell_starts_the_trigger_time_again() -> None:
    # On take-off (0.58 s after the arm), so the failure, when due, disarms.
    v, gcs, _ = _vehicle()
    _armed_at(v, gcs)
    t = T0_US
    for roll in [70.0] * 140 + [55.0] + [70.0] * 140:  # 0.28 s, a break, 0.28 s
        t += DT_US
        _step(v, _x(roll_deg=roll), t)
    assert v.flight.armed and _texts(gcs) == []
    for k in range(11):  # 0.300 s after the break: the 151st sample past the limit
        assert v.flight.armed, k
        t += DT_US
        _step(v, _x(roll_deg=70.0), t)
    assert not v.flight.armed


def test_pitch_has_its_own_limit_and_trigger_time() -> None:
    # On take-off: the failure disarms.
    v, gcs, _ = _vehicle(FD_FAIL_P=45, FD_FAIL_P_TTRI=0.1, FD_FAIL_R=0)
    _armed_at(v, gcs)
    for k in range(1, 51):
        _step(v, _x(roll_deg=80.0, pitch_deg=-50.0), T0_US + k * DT_US)  # roll check off
        assert v.flight.armed, k
    _step(v, _x(roll_deg=80.0, pitch_deg=-50.0), T0_US + 51 * DT_US)
    assert not v.flight.armed
    texts = "".join(t for _, t in _texts(gcs))
    assert texts == "Attitude failure: pitch -50 deg past FD_FAIL_P 45 deg for 0.10 s: disarmed"


def _excursion(v: Vehicle, start_us: int, samples: int, roll_deg: float = 66.0) -> int:
    """``samples`` state steps at ``roll_deg`` from ``start_us``; the time of the next step."""
    for k in range(samples):
        _step(v, _x(roll_deg=roll_deg), start_us + k * DT_US)
    return start_us + samples * DT_US


def test_a_failure_at_arm_plus_2_s_is_still_on_take_off_and_disarms() -> None:
    v, gcs, plant = _vehicle()
    _armed_at(v, gcs)
    _step(v, _x(), T0_US + 2_000_000)
    _excursion(v, T0_US + 2_000_000 + DT_US, 151)  # 0.300 s past 60 deg: due
    assert not v.flight.armed and not _last_actuator_armed(plant)
    assert _told(gcs) == ({ml.MAV_SEVERITY_EMERGENCY},
                          "Attitude failure: roll 66 deg past FD_FAIL_R 60 deg for 0.30 s: "
                          "disarmed")
    assert _status(v) == ml.MAV_STATE_EMERGENCY


IN_FLIGHT_US = T0_US + 10_000_000  # 10 s after the arm: past the take-off window (4 s)
FLYING_ON = ("Attitude failure: roll 66 deg past FD_FAIL_R 60 deg for 0.30 s "
             "(flight termination off: flying on)")


def test_in_flight_a_failure_warns_once_an_excursion_and_the_vehicle_flies_on() -> None:
    v, gcs, plant = _vehicle()  # CBRK_FLIGHTTERM at its default, 121212: termination off
    _armed_at(v, gcs)
    _step(v, _x(), IN_FLIGHT_US - DT_US)
    assert v.flight.takeoff(20.0) is None
    mode = v.flight.mode
    t = _excursion(v, IN_FLIGHT_US, 151)  # due at the 151st sample
    assert _told(gcs) == ({ml.MAV_SEVERITY_CRITICAL}, FLYING_ON)
    t = _excursion(v, t, 500)  # the same excursion, 1 s more: not told again
    assert _texts(gcs) == []
    assert v.flight.armed and v.flight.mode == mode and _last_actuator_armed(plant)
    assert _status(v) == ml.MAV_STATE_ACTIVE and not v.crashed()
    t = _excursion(v, t, 1, roll_deg=10.0)  # the excursion ends ...
    t = _excursion(v, t, 150)  # ... a new one, not yet due
    assert _texts(gcs) == []
    _excursion(v, t, 1)  # due: told again
    assert _told(gcs) == ({ml.MAV_SEVERITY_CRITICAL}, FLYING_ON)
    assert v.flight.armed and v.flight.mode == mode and _last_actuator_armed(plant)


def test_with_cbrk_flightterm_off_its_key_a_failure_in_flight_terminates() -> None:
    v, gcs, plant = _vehicle(CBRK_FLIGHTTERM=0)
    _armed_at(v, gcs)
    _step(v, _x(), IN_FLIGHT_US - DT_US)
    t = _excursion(v, IN_FLIGHT_US, 150)
    assert v.flight.armed and _texts(gcs) == []
    _excursion(v, t, 1)
    assert not v.flight.armed and not _last_actuator_armed(plant)  # motors off at that tick
    assert _told(gcs) == ({ml.MAV_SEVERITY_EMERGENCY},
                          "Attitude failure: roll 66 deg past FD_FAIL_R 60 deg for 0.30 s: "
                          "flight terminated, motors off")
    assert _status(v) == ml.MAV_STATE_EMERGENCY


def test_zero_switches_the_detector_off_and_a_disarmed_vehicle_is_never_judged() -> None:
    v, gcs, _ = _vehicle(FD_FAIL_R=0, FD_FAIL_P=0)
    _armed_at(v, gcs)
    for k in range(1, 600):
        _step(v, _x(roll_deg=120.0, pitch_deg=80.0), T0_US + k * DT_US)
    assert v.flight.armed and _texts(gcs) == []
    v2, gcs2, _ = _vehicle()
    for k in range(600):
        _step(v2, _x(z_m=0.0, roll_deg=120.0), T0_US + k * DT_US)
    assert _texts(gcs2) == [] and _status(v2) == ml.MAV_STATE_STANDBY


def test_upside_down_the_angle_is_pxs_euler_roll() -> None:
    # Core phi 190 deg: PX4's Euler roll -170 deg (pitch 0).
    d = AttitudeFailure(roll_ttri_s=0.02)
    assert d.update(0.0, math.radians(190.0), 0.0) is None
    assert d.update(0.02, math.radians(190.0), 0.0) == \
        "roll -170 deg past FD_FAIL_R 60 deg for 0.02 s"


def test_the_paper_scenarios_never_trip_the_detector_at_its_defaults() -> None:
    from common.parameters import defaults
    from fc.core.config import configs_from_params
    from groundstation.tuning.rollout import TR_T, TR_X
    from groundstation.tuning.scenarios import scenario_named
    from groundstation.tuning.sim import simulate
    from missions import read_gains
    from tests.sitl_helpers import PSO

    values = defaults()
    values.update(read_gains(PSO).to_params())
    vc = configs_from_params(values)
    for name in ("hover", "circle_land"):
        for dist in ("off", "paper"):
            trace = simulate(scenario_named(name, dist), vc.gains, vc.ctrl, vc.plant).trace
            d = AttitudeFailure()
            assert len(trace) > 5000
            assert all(d.update(row[TR_T], row[TR_X], row[TR_X + 1]) is None for row in trace)


# --- the plant's crash report ------------------------------------------------------------------

def test_a_crash_report_disarms_once_and_the_vehicle_arms_again() -> None:
    v, gcs, plant = _vehicle()
    _armed_at(v, gcs)
    _step(v, _x(z_m=2.0), T0_US + DT_US)
    down = _x(z_m=0.0)  # the plant holds the crashed vehicle on the ground
    _step(v, down, T0_US + 2 * DT_US, report="tilt 95 deg past 90 deg")
    assert not v.flight.armed and not _last_actuator_armed(plant)  # that step's answer
    assert "".join(t for _, t in _texts(gcs)) == \
        "Vehicle crashed: tilt 95 deg past 90 deg: disarmed"
    assert _status(v) == ml.MAV_STATE_EMERGENCY
    ext = v.streams.build("EXTENDED_SYS_STATE")
    assert ext.landed_state == ml.MAV_LANDED_STATE_ON_GROUND
    # Until the plant has seen the disarm it repeats the report; resends of a step too.
    _step(v, down, T0_US + 2 * DT_US, report="tilt 95 deg past 90 deg")
    _step(v, down, T0_US + 3 * DT_US, report="tilt 95 deg past 90 deg")
    assert _texts(gcs) == [] and _status(v) == ml.MAV_STATE_EMERGENCY
    assert v.flight.arm(v.plant_alive()) is None  # allowed: the plant resets on this arm
    _step(v, down, T0_US + 4 * DT_US)
    assert v.flight.armed and _status(v) == ml.MAV_STATE_ACTIVE
    # A new crash after that is told again.
    _step(v, down, T0_US + 5 * DT_US, report="hit the ground at 4.4 m/s (> 3)")
    assert not v.flight.armed
    assert "".join(t for _, t in _texts(gcs)) == \
        "Vehicle crashed: hit the ground at 4.4 m/s (> 3): disarmed"


def test_a_crash_reported_in_the_air_disarms_only_on_the_ground() -> None:
    v, gcs, plant = _vehicle()
    _armed_at(v, gcs)
    _step(v, _x(z_m=20.0), T0_US + DT_US, report="body rate 2100 deg/s")
    assert v.flight.armed and _last_actuator_armed(plant)  # flying on: still recoverable
    assert "".join(t for _, t in _texts(gcs)) == \
        "Vehicle crashed: body rate 2100 deg/s: in the air, disarming on the ground"
    for k in range(2, 50):  # the report repeats while the plant waits for the disarm
        _step(v, _x(z_m=20.0 - 0.4 * k), T0_US + k * DT_US, report="body rate 2100 deg/s")
        assert v.flight.armed
    assert _texts(gcs) == []
    _step(v, _x(z_m=0.0), T0_US + 50 * DT_US)
    assert not v.flight.armed and not _last_actuator_armed(plant)
    assert "".join(t for _, t in _texts(gcs)) == "Vehicle crashed: on the ground: disarmed"
    assert _status(v) == ml.MAV_STATE_EMERGENCY


def test_a_report_disarmed_is_still_told_and_an_impostor_is_ignored() -> None:
    v, gcs, _ = _vehicle()
    _step(v, _x(z_m=0.0), T0_US, report="state not finite")
    assert _texts(gcs) == [(0, "Vehicle crashed: state not finite")]
    assert _status(v) == ml.MAV_STATE_EMERGENCY
    v2, gcs2, _ = _vehicle()
    _armed_at(v2, gcs2)
    fake = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=190)  # not the plant
    msg = ml.mavlink.MAVLink(None).parse_char(crash_report("x").pack(fake))
    assert not v2.on_plant(msg, 1.0)
    _step(v2, _x(), T0_US + DT_US)
    assert v2.flight.armed and _texts(gcs2) == []


@pytest.mark.parametrize("name, bad", [("FD_FAIL_R", -1.0), ("FD_FAIL_R", 181.0),
                                       ("FD_FAIL_P", 30.5), ("FD_FAIL_R_TTRI", 0.0)])
def test_bad_detector_parameters_are_refused_naming_the_value(name: str, bad: float) -> None:
    reg = ParamRegistry(None)
    before = reg.get(name)
    ok, why = reg.set(name, bad)
    assert not ok and name in why and f"{bad:g}" in why
    assert reg.get(name) == before
