"""A network fuzzer for the FC's MAVLink ports (issue 7): seeded, bounded in packets and time.

Kinds of packet: random bytes; truncated frames; frames with a corrupted byte (bad CRC);
and well-formed hostile messages: NaN and infinite values, huge mission counts,
out-of-range sequence numbers, unknown commands, PARAM_SET on unknown ids or with NaN,
offboard targets with NaN, hostile actuator and state messages on the plant port.
"""

from __future__ import annotations

import collections
import math
import random
import socket
import time
from collections.abc import Callable
from typing import Any

from common import mavlink as ml

NAN, INF = math.nan, math.inf


def hostile_messages(rng: random.Random, target_sysid: int = 1) -> list[tuple[str, Any]]:
    """(kind, message) pairs, each a well-formed MAVLink message with hostile content."""
    ts, tc = target_sysid, 1
    bad = rng.choice([NAN, INF, -INF, 1e38, -1e38])
    msgs = [
        ("param_set_nan", ml.param_set(ts, tc, "SMC_K_Z", NAN)),
        ("param_set_inf", ml.param_set(ts, tc, "SMC_LAM_X", bad)),
        ("param_set_out_of_range", ml.param_set(ts, tc, "SMC_K_ROLL", -1.0)),
        ("param_set_unknown", ml.param_set(ts, tc, f"NOPE_{rng.randrange(999)}", 1.0)),
        ("param_read_bad_index", ml.param_request_read(ts, tc, "", rng.randrange(1000, 30000))),
        ("mission_count_huge", ml.mission_count(ts, tc, 65535)),
        ("mission_count_fence", ml.mission_count(ts, tc, 3, 1)),
        ("mission_item_out_of_seq", ml.mission_item_int(ts, tc, rng.randrange(5, 60000), 3,
                                                        16, (bad, 0, 0, bad), 2**31 - 1,
                                                        -(2**31), bad)),
        ("mission_request_bad_seq", ml.mission_request_int(ts, tc, rng.randrange(100, 65535))),
        ("mission_set_current_bad", ml.message("MISSION_SET_CURRENT", target_system=ts,
                                               target_component=tc, seq=60000)),
        ("command_unknown", ml.command_long(ts, tc, rng.randrange(30000, 60000),
                                            (bad, bad, 0, 0, 0, 0, 0))),
        ("command_arm_nan", ml.command_long(ts, tc, ml.MAV_CMD_COMPONENT_ARM_DISARM,
                                            (NAN, NAN, 0, 0, 0, 0, 0))),
        ("command_mode_garbage", ml.command_long(ts, tc, ml.MAV_CMD_DO_SET_MODE,
                                                 (bad, bad, bad, 0, 0, 0, 0))),
        ("command_interval_nan", ml.command_long(ts, tc, ml.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                 (bad, bad, 0, 0, 0, 0, 0))),
        ("request_message_unknown", ml.command_long(ts, tc, ml.MAV_CMD_REQUEST_MESSAGE,
                                                    (rng.randrange(60000, 65535),))),
        ("command_int_nan", ml.command_int(ts, tc, ml.MAV_CMD_NAV_TAKEOFF, 3,
                                           (NAN, NAN, NAN, NAN), 2**31 - 1, -(2**31), bad)),
        ("offboard_nan", ml.set_position_target_local_ned(0, ts, tc, (NAN, bad, NAN), bad)),
        ("heartbeat_odd", ml.heartbeat(255, 2**32 - 1, 255)),
    ]
    return msgs


def plant_messages(rng: random.Random) -> list[tuple[str, Any]]:
    """Hostile messages for the plant port: stray actuator commands and states."""
    return [
        ("actuator_nan", ml.hil_actuator_controls(rng.randrange(2**40), [NAN] * 16, 128, 1)),
        ("actuator_huge", ml.hil_actuator_controls(rng.randrange(2**40), [1e9] * 16, 128, 1)),
        ("state_nan", ml.hil_state_quaternion(rng.randrange(2**40), [NAN] * 4, (NAN,) * 3,
                                              0.0, 0.0, 0.0, (0.0,) * 3)),
    ]


def _frames(codec: ml.UdpLink, msgs: list[tuple[str, Any]]) -> list[tuple[str, bytes]]:
    return [(k, codec.pack(m)) for k, m in msgs]


class NetFuzzer:
    """Sends fuzzed datagrams to ``target`` from its own socket; counts what it sent per kind
    and collects what came back (for the "every refusal answered" checks)."""

    def __init__(self, target: tuple[str, int], seed: int, plant: bool = False) -> None:
        if not target[0].startswith("127."):
            raise ValueError("fuzz loopback targets only")
        self.target = target
        self.rng = random.Random(seed)
        self.plant = plant
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.codec = ml.UdpLink(bind=("127.0.0.1", 0), sysid=rng_sysid(self.rng), compid=190)
        self.sent: collections.Counter[str] = collections.Counter()
        self.replies: list[bytes] = []

    def _one(self) -> tuple[str, bytes]:
        r = self.rng.random()
        if r < 0.2:
            return "random_bytes", bytes(self.rng.randrange(256)
                                         for _ in range(self.rng.randrange(1, 300)))
        pool = plant_messages(self.rng) if self.plant else hostile_messages(self.rng)
        kind, frame = self.rng.choice(_frames(self.codec, pool))
        if r < 0.35:
            return "truncated_" + kind, frame[:self.rng.randrange(1, len(frame))]
        if r < 0.5:
            b = bytearray(frame)
            i = self.rng.randrange(len(b))
            b[i] ^= 1 << self.rng.randrange(8)
            return "corrupted_" + kind, bytes(b)
        return kind, frame

    def run(self, packets: int, seconds: float, stop: Callable[[], bool] = lambda: False) -> None:
        """Send up to ``packets`` datagrams, evenly over at most ``seconds``."""
        deadline = time.monotonic() + seconds
        gap = seconds / max(packets, 1)
        for _ in range(packets):
            if time.monotonic() > deadline or stop():
                break
            kind, data = self._one()
            try:
                self.sock.sendto(data, self.target)
                self.sent[kind] += 1
            except OSError:
                self.sent["send_error"] += 1
            self._drain()
            time.sleep(gap)
        self._drain()

    def _drain(self) -> None:
        for _ in range(1000):
            try:
                data, _ = self.sock.recvfrom(65536)
            except BlockingIOError:
                return
            self.replies.append(data)

    def replies_parsed(self) -> list[Any]:
        out = []
        parser = ml.UdpLink(bind=("127.0.0.1", 0))
        try:
            for d in self.replies:
                out.extend(parser._codec.parse_datagram(d))
        finally:
            parser.close()
        return out

    def close(self) -> None:
        self.sock.close()
        self.codec.close()


def rng_sysid(rng: random.Random) -> int:
    return rng.choice([254, 255, 200])
