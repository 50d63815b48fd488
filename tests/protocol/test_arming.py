"""The arming checks (fc.vehicle.arming, issue 26): one evaluation answers the ARM command
(DENIED, ``Preflight Fail: <reason>``) and SYS_STATUS's pre-arm bit alike; the crash flag
until a reboot or a force arm; the reboot command. The vehicle over a MemoryLink, fed state
messages with their sim times (as tests/protocol/test_flip_detector.py)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from common import mavlink as ml
from common import measurements as ms
from common.frames import Home, LocalTangentPlane
from common.hil import PLANT_COMPID, crash_report, state_messages
from common.hil_sensors import sensor_fields
from fc.vehicle import arming
from fc.vehicle.params import ParamRegistry
from fc.vehicle.stores import MissionStore
from fc.vehicle.vehicle import Vehicle, build_vehicle

T0_US = 1_000_000
DT_US = 2000
PREARM = int(ml.MAV_SYS_STATUS_PREARM_CHECK)
AHRS = int(ml.MAV_SYS_STATUS_AHRS)
FORCE = 21196.0


def _vehicle(**params: float) -> tuple[Vehicle, ml.MemoryLink]:
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    reg = ParamRegistry(None)
    for name, value in params.items():
        assert reg.set(name, value)[0], name
    return build_vehicle(reg, MissionStore(None), Home(), 1, fc), gcs


def _imu_sample(gyro_radps: float = 0.0) -> np.ndarray:
    """An IMU and magnetometer sample of a level vehicle at rest (``gyro_radps``: turning
    about z instead)."""
    meas = ms.new_measurement()
    meas[ms.M_GYRO + 2] = gyro_radps
    meas[ms.M_ACCEL + 2] = 9.80665
    meas[ms.M_MAG:ms.M_MAG + 3] = (0.21, 0.0, -0.42)
    meas[ms.M_UPDATED] = ms.UPD_IMU | ms.UPD_MAG
    return meas


def _step(v: Vehicle, t_us: int, report: str | None = None,
          sample: np.ndarray | None = None) -> None:
    plane = LocalTangentPlane(v.home)
    msgs: list[Any] = [] if sample is None else [
        ml.message_from_fields(name, flat) for name, flat in sensor_fields(sample, t_us, plane)]
    msgs += list(state_messages(np.zeros(12), t_us, plane))
    if report is not None:
        mav = ml.mavlink.MAVLink(None, srcSystem=1, srcComponent=PLANT_COMPID)
        msgs.insert(0, ml.mavlink.MAVLink(None).parse_char(crash_report(report).pack(mav)))
    if [v.on_plant(m, t_us * 1e-6) for m in msgs][-1]:
        v.control_tick(t_us * 1e-6)


def _arm(v: Vehicle, gcs: ml.MemoryLink, force: bool = False) -> tuple[int, list[str]]:
    """An ARM over the link: (the ACK's result, the STATUSTEXTs before it)."""
    gcs.send(ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM,
                             (1.0, FORCE if force else 0.0)))
    for msg, addr in v.gcs.recv(0.0):
        v.on_gcs(msg, addr, v.wall_s)
    got = [m for m, _ in gcs.recv(0.0)]
    ack = next(m for m in got if m.get_type() == "COMMAND_ACK")
    return int(ack.result), [str(m.text) for m in got if m.get_type() == "STATUSTEXT"]


def _prearm(v: Vehicle) -> bool:
    return bool(v.streams.build("SYS_STATUS").onboard_control_sensors_health & PREARM)


def test_every_check_is_declared_with_its_parameter() -> None:
    reg = ParamRegistry(None)
    names = [c.name for c in arming.CHECKS]
    assert len(set(names)) == len(names)
    for check in arming.CHECKS:
        if check.param is not None:
            reg.spec(check.param)  # declared in common/parameters.py
    assert {c.name for c in arming.CHECKS if not c.forceable} == {"plant state", "gains"}


def test_refused_arming_is_denied_with_the_reason_and_the_prearm_bit_agrees() -> None:
    v, gcs = _vehicle()
    assert not _prearm(v)  # no plant state yet
    result, texts = _arm(v, gcs)
    assert result == ml.MAV_RESULT_DENIED
    assert texts == ["Preflight Fail: no state from the plant"]
    _step(v, T0_US)
    assert _prearm(v)
    # A mission required (COM_ARM_MIS_REQ) and none uploaded: both say no, with one reason.
    v.registry.set("COM_ARM_MIS_REQ", 1.0)
    assert not _prearm(v)
    result, texts = _arm(v, gcs)
    assert (result, texts) == (ml.MAV_RESULT_DENIED,
                               ["Preflight Fail: no valid mission (none uploaded)"])
    v.registry.set("COM_ARM_MIS_REQ", 0.0)
    assert _prearm(v)
    assert _arm(v, gcs)[0] == ml.MAV_RESULT_ACCEPTED and v.flight.armed


def test_flying_the_ekf_without_sensors_refuses_and_clears_the_ahrs_bit() -> None:
    v, gcs = _vehicle(EKF2_EN=1.0)
    _step(v, T0_US)  # state without HIL_SENSOR: no sensor data at all
    status = v.streams.build("SYS_STATUS")
    assert not status.onboard_control_sensors_health & (PREARM | AHRS)
    result, texts = _arm(v, gcs)
    assert result == ml.MAV_RESULT_DENIED and texts == ["Preflight Fail: gyro missing"]
    # A force arm may skip the sensors (PX4's), never the plant state or the gains.
    v.registry.set("SMC_LAM_ROLL", 0.0)
    result, texts = _arm(v, gcs, force=True)
    assert result == ml.MAV_RESULT_DENIED and texts[0].startswith(
        "Preflight Fail: gains not valid: SMC_LAM_ROLL = 0")


def test_a_crash_refuses_arming_until_a_force_arm_clears_it() -> None:
    v, gcs = _vehicle()
    _step(v, T0_US)
    assert _arm(v, gcs)[0] == ml.MAV_RESULT_ACCEPTED
    _step(v, T0_US + DT_US, report="hit the ground at 4.4 m/s (> 3)")
    assert not v.flight.armed and not _prearm(v)
    gcs.recv(0.0)  # the crash report's texts
    result, texts = _arm(v, gcs)
    assert result == ml.MAV_RESULT_DENIED and texts == [
        "Preflight Fail: crashed since the last reboot"]
    assert _arm(v, gcs, force=True)[0] == ml.MAV_RESULT_ACCEPTED
    assert not v.failsafes.crashed_since_boot
    # COM_ARM_CRASH 0: a crash does not stop the next arm.
    v.registry.set("COM_ARM_CRASH", 0.0)
    _step(v, T0_US + 2 * DT_US)  # armed again: the crash is over
    _step(v, T0_US + 3 * DT_US, report="tilt 95 deg past 90 deg")
    assert not v.flight.armed and v.failsafes.crashed_since_boot and _prearm(v)


def test_reboot_is_refused_armed_and_asked_of_the_process_on_the_ground() -> None:
    v, gcs = _vehicle()
    _step(v, T0_US)

    def reboot() -> tuple[int, list[str]]:
        gcs.send(ml.command_long(1, 1, ml.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1.0,)))
        for msg, addr in v.gcs.recv(0.0):
            v.on_gcs(msg, addr, v.wall_s)
        got = [m for m, _ in gcs.recv(0.0)]
        ack = next(m for m in got if m.get_type() == "COMMAND_ACK")
        return int(ack.result), [str(m.text) for m in got if m.get_type() == "STATUSTEXT"]

    assert _arm(v, gcs)[0] == ml.MAV_RESULT_ACCEPTED
    assert reboot() == (ml.MAV_RESULT_DENIED, ["Reboot denied: armed"])
    assert not v.reboot_requested
    v.flight.disarm()
    assert reboot() == (ml.MAV_RESULT_ACCEPTED, ["Rebooting"]) and v.reboot_requested


def test_after_a_crash_the_estimator_restarts_once_at_rest() -> None:
    """Disarmed by a crash, the vehicle moving: no restart; at rest for CRASH_REST_S (sim s):
    the estimator starts again, once, and says so; the crash still refuses arming."""
    from fc.vehicle.failsafes import CRASH_REST_S

    v, gcs = _vehicle()
    _step(v, T0_US, sample=_imu_sample())
    assert _arm(v, gcs)[0] == ml.MAV_RESULT_ACCEPTED
    _step(v, T0_US + DT_US, report="hit the ground at 4.4 m/s (> 3)", sample=_imu_sample(1.0))
    assert not v.flight.armed and v.estimation.restarts == 0
    t_us = T0_US + 2 * DT_US
    for _ in range(int(2 * CRASH_REST_S * 1e6 / DT_US)):  # still turning: not at rest
        _step(v, t_us, sample=_imu_sample(1.0))
        t_us += DT_US
    assert v.estimation.restarts == 0
    gcs.recv(0.0)
    rest_from_us = t_us
    while v.estimation.restarts == 0 and t_us - rest_from_us < 2 * CRASH_REST_S * 1e6:
        _step(v, t_us, sample=_imu_sample())
        t_us += DT_US
    assert v.estimation.restarts == 1
    assert (t_us - DT_US - rest_from_us) * 1e-6 == pytest.approx(CRASH_REST_S, abs=0.01)
    texts = [str(m.text) for m, _ in gcs.recv(0.0) if m.get_type() == "STATUSTEXT"]
    assert "At rest after the crash: estimator restarted" in texts
    for _ in range(500):  # once a crash
        _step(v, t_us, sample=_imu_sample())
        t_us += DT_US
    assert v.estimation.restarts == 1
    assert _arm(v, gcs)[1] == ["Preflight Fail: crashed since the last reboot"]


def _get_home(v: Vehicle, gcs: ml.MemoryLink) -> tuple[int, list[Any]]:
    """A GET_HOME_POSITION over the link: (the ACK's result, what came with it)."""
    gcs.send(ml.command_long(1, 1, ml.MAV_CMD_GET_HOME_POSITION, ()))
    for msg, addr in v.gcs.recv(0.0):
        v.on_gcs(msg, addr, v.wall_s)
    got = [m for m, _ in gcs.recv(0.0)]
    return int(next(m for m in got if m.get_type() == "COMMAND_ACK").result), got


def test_home_is_set_once_the_estimate_is_valid_and_stays_set() -> None:
    """PX4's commander sets home at the estimate's first valid global position: MAVSDK's
    health (is_home_position_ok, from HOME_POSITION) then means ready to arm. On the EKF
    before that: no HOME_POSITION, streamed or asked for."""
    from fc.core import estimator as ekf
    from fc.vehicle.streams import HOME_NOT_SET

    v, gcs = _vehicle(EKF2_EN=1.0)
    _step(v, T0_US, sample=_imu_sample())
    result, got = _get_home(v, gcs)
    assert result == ml.MAV_RESULT_DENIED
    assert [str(m.text) for m in got if m.get_type() == "STATUSTEXT"] == [HOME_NOT_SET]
    assert not any(m.get_type() == "HOME_POSITION" for m in got)
    assert v.streams.build("HOME_POSITION") is None
    for flag in (ekf.ES_INIT, ekf.ES_GPS_AIDED, ekf.ES_CONVERGED):
        v.estimation.est[flag] = 1.0  # what the filter says once aligned on GPS
    assert v.streams.build("HOME_POSITION") is not None
    v.estimation.est[ekf.ES_GPS_AIDED] = 0.0  # GPS lost later: home stays where it was set
    result, got = _get_home(v, gcs)
    assert result == ml.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in got].count("HOME_POSITION") == 1


def test_on_the_truth_path_home_is_set_from_the_start() -> None:
    v, gcs = _vehicle()
    result, got = _get_home(v, gcs)
    assert result == ml.MAV_RESULT_ACCEPTED and any(m.get_type() == "HOME_POSITION" for m in got)
