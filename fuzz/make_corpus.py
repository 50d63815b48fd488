"""Write the seed corpora of the harnesses into fuzz/corpus/<target>/ (deterministic).

    python -m fuzz.make_corpus

Seeds are small real inputs: the shipped and some broken mission and gain files, a short
telemetry log, the plant's state messages and a ground station's upload as MAVLink bytes
(prefixed with the harness's mode byte), the FC's saved state files, and a few
structured-mode byte strings.
"""

from __future__ import annotations

import hashlib
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

from common import mavlink as ml
from common.airframe import QuadParams
from common.frames import Home, LocalTangentPlane
from common.hil import actuator_message, state_messages
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import item_to_wire
from fc.vehicle.stores import FenceStore, MissionStore
from fuzz.fuzz_mavlink import GOOD_FENCE, GOOD_MISSION
from missions.fence import fence_to_items
from sim_plant.params import Disturbance
from sim_plant.plant import Plant

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "fuzz" / "corpus"
BROKEN = ROOT / "tests" / "data" / "broken"
BROKEN_SEEDS = {
    "plan": ("truncated.plan", "duplicate-key.plan", "items-not-array.plan",
             "missing-mission.plan", "nan-token.plan", "complex-item.plan"),
    "wpl": ("malformed-line.waypoints", "seq-gap.waypoints", "inf-yaw.waypoints",
            "empty-mission.waypoints", "not-a-number.waypoints"),
    "parm": ("duplicate-name.parm", "inf-value.parm", "missing-gain.parm",
             "non-integer-mode.parm", "not-utf8.parm", "too-many-fields.parm"),
}
# fuzz_mavlink's byte 0: mode in bits 0-1, then state, armed, stored mission, plant alive,
# stored fence
RAW, RAW_CRC, STATE, ARMED, STORED, ALIVE, FENCED = 1, 2, 4, 8, 16, 32, 64


def _pack(link: ml.UdpLink, msgs: list[object]) -> bytes:
    return b"".join(link.pack(m) for m in msgs)


def _mavlink_seeds() -> dict[str, bytes]:
    gcs = ml.UdpLink(sysid=255, compid=190)
    try:
        upload = [ml.mission_count(1, 1, len(GOOD_MISSION))] + [
            item_to_wire(item, seq, 1, 1) for seq, item in enumerate(GOOD_MISSION)]
        fence = fence_to_items(GOOD_FENCE)
        fence_upload = [ml.mission_count(1, 1, len(fence), 1)] + [
            item_to_wire(item, seq, 1, 1, mission_type=1) for seq, item in enumerate(fence)]
        fence_download = [ml.mission_request_list(1, 1, 1), ml.mission_request_int(1, 1, 0, 1),
                          ml.mission_clear_all(1, 1, 1)]
        params = [ml.param_request_list(1, 1), ml.param_set(1, 1, "SMC_K_Z", 0.5),
                  ml.param_set(1, 1, "NAV_DLL_ACT", 2.5), ml.param_set(1, 1, "NOPE", 1.0),
                  ml.param_request_read(1, 1, "MOT_OMEGA_MAX"), ml.param_request_read(1, 1, "", 3)]
        commands = [ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                    ml.command_long(1, 1, ml.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan,
                                                                    math.nan, 3.0)),
                    ml.command_long(1, 1, ml.MAV_CMD_DO_SET_MODE, (1, 4, 4)),
                    ml.command_int(1, 1, ml.MAV_CMD_NAV_TAKEOFF, 6, (0, 0, 0, math.nan),
                                   473977420, 85455940, 3.0),
                    ml.set_message_interval(1, 1, 30, 50000), ml.request_message(1, 1, 148),
                    ml.command_long(1, 1, ml.MAV_CMD_GET_MESSAGE_INTERVAL, (33,)),
                    ml.command_long(1, 1, ml.MAV_CMD_MISSION_START),
                    ml.command_long(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196))]
        download = [ml.mission_request_list(1, 1), ml.mission_request_int(1, 1, 0),
                    ml.mission_request(1, 1, 2), ml.mission_set_current(1, 1, 3),
                    ml.mission_request_partial_list(1, 1, 1, 3),
                    ml.mission_write_partial_list(1, 1, 1, 1), item_to_wire(GOOD_MISSION[1], 1,
                                                                            1, 1),
                    ml.mission_ack(1, 1, 0), ml.mission_clear_all(1, 1)]
        seeds = {
            "raw-upload": bytes([RAW | STATE | ALIVE]) + _pack(gcs, upload),
            "raw-params": bytes([RAW]) + _pack(gcs, params),
            "raw-commands": bytes([RAW | STATE | ALIVE | STORED]) + _pack(gcs, commands),
            "raw-download": bytes([RAW | STORED]) + _pack(gcs, download),
            "crc-upload": bytes([RAW_CRC | STATE | ALIVE]) + _pack(gcs, upload),
            "raw-fence": bytes([RAW | FENCED]) + _pack(gcs, fence_download + fence_upload),
            "crc-fence": bytes([RAW_CRC]) + _pack(gcs, fence_upload),
            "crc-commands": bytes([RAW_CRC | STATE | ARMED | ALIVE | STORED])
            + _pack(gcs, commands),
        }
    finally:
        gcs.close()
    for i, flags in enumerate((0, STATE | ALIVE, STATE | ARMED | ALIVE | STORED, 3 | FENCED)):
        seeds[f"structured-{i}"] = bytes([flags]) + bytes(range(i * 7, 256, 3))
    return seeds


def _hil_seeds() -> dict[str, bytes]:
    plant = ml.UdpLink(sysid=1, compid=51)
    plane = LocalTangentPlane()
    seeds: dict[str, bytes] = {}
    try:
        states = (np.zeros(12), np.array([0.1, -0.2, 1.0, 3.0, -4.0, 2.0,
                                           0.5, 0.1, -0.3, 1.0, 0.5, -0.2]))
        for i, x in enumerate(states):
            t_us = 1000 * (i + 1)
            for exact in (True, False):
                msgs = list(state_messages(x, t_us, plane, exact=exact))
                msgs.append(actuator_message(t_us, np.full(4, 300.0), 400.0, True, True))
                mode = 1 if exact else 2
                seeds[f"state-{i}-{'exact' if exact else 'float'}"] = \
                    bytes([mode]) + _pack(plant, msgs)
        # what the FC's and the plant's compiled decoders take (common.hil): a whole step
        # of our plant (HIL_SENSOR, STATE64, LOCAL_POSITION_NED, HIL_STATE_QUATERNION) and
        # one HIL_ACTUATOR_CONTROLS, each a datagram of its own
        sim = Plant(QuadParams(), Disturbance(), 1000.0, 500.0, Home())
        sim.advance()  # the first sample carries a fix: the second does not
        seeds["plant-step"] = bytes([1]) + sim.packets(plant)
        seeds["rotor-commands"] = bytes([1]) + plant.pack(
            actuator_message(2000, np.full(4, 300.0), 400.0, True, True))
    finally:
        plant.close()
    for i in range(3):
        seeds[f"structured-{i}"] = bytes([i * 4]) + bytes(range(i, 256, 2))
    return seeds


def _tlog_seeds() -> dict[str, bytes]:
    gcs = ml.UdpLink(sysid=1, compid=1)
    try:
        msgs = [ml.heartbeat(0, 0, 3), ml.param_value("SMC_K_Z", 0.5, 41, 11),
                item_to_wire(GOOD_MISSION[0], 0, 255, 190), ml.statustext(4, "hello"),
                ml.debug_float_array(5, "STATE64", 0, [1.0] * 24)]
        log = b"".join(int(1_700_000_000_000_000 + 1000 * i).to_bytes(8, "big") + gcs.pack(m)
                       for i, m in enumerate(msgs))
    finally:
        gcs.close()
    return {"log": log, "truncated": log[:-7], "garbage-tail": log + b"\x00" * 11}


def _state_seeds() -> dict[str, bytes]:
    """The FC's own state files as it saves them (fuzz_state's byte 0 names the file)."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        reg = ParamRegistry(d / "params.json")
        reg.set("SMC_K_Z", 0.5)
        reg.set("NAV_DLL_ACT", 2)
        MissionStore(d / "mission.json").set(GOOD_MISSION)
        FenceStore(d / "fence.json").set(GOOD_FENCE)
        files = [(d / n).read_bytes() for n in ("params.json", "mission.json", "fence.json")]
    seeds = {}
    for kind, (name, data) in enumerate(zip(("params", "mission", "fence"), files,
                                            strict=True)):
        seeds[name] = bytes([kind]) + data
        seeds[f"{name}-truncated"] = bytes([kind]) + data[:len(data) // 2]
    return seeds


def _files(target: str) -> dict[str, bytes]:
    shipped = {"plan": ["missions/hover.plan", "missions/circle_land.plan"],
               "wpl": ["missions/circle_land.waypoints"],
               "parm": ["missions/gains/paper-pso.parm", "missions/gains/tuned-cs.parm"]}
    out = {Path(p).name: (ROOT / p).read_bytes() for p in shipped[target]}
    out.update({f"broken-{n}": (BROKEN / n).read_bytes() for n in BROKEN_SEEDS[target]})
    return out


def main() -> None:
    corpora = {"mavlink": _mavlink_seeds(), "hil": _hil_seeds(), "tlog": _tlog_seeds(),
               "state": _state_seeds(), "plan": _files("plan"), "wpl": _files("wpl"),
               "parm": _files("parm"),
               "validate": {f"bytes-{i}": hashlib.sha256(bytes([i])).digest() * (i + 1)
                            for i in range(4)}}
    for target, seeds in corpora.items():
        d = CORPUS / target
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        for name, data in seeds.items():
            (d / name).write_bytes(data)
        print(f"{d.relative_to(ROOT)}: {len(seeds)} seeds, {sum(map(len, seeds.values()))} B")


if __name__ == "__main__":
    main()
