"""Talking to a vehicle the launcher started: its gain file checked and loaded over MAVLink,
its pre-arm wait, a paused plant's clock started, the wait for the landing."""

from __future__ import annotations

import struct
import time
from collections.abc import Mapping

from common import mavlink as ml
from common.errors import GcsTimeout, QuadError
from fc.core.config import configs_from_params
from groundstation.gcs.client import MavClient
from missions.gains import read_gains, read_parm


def gain_file(path: str) -> dict[str, float]:
    """Every parameter of a `.parm` gain file (all twelve gains required), checked as the FC
    and the offline run will read them."""
    read_gains(path)
    values = read_parm(path)
    configs_from_params(values)
    return values


def load_params(client: MavClient, values: Mapping[str, float]) -> None:
    """Load a parameter set into the vehicle as `quad-gcs params load` does: PARAM_SET each
    one (ParamRefused unless the echo is the value asked), then read every one back."""
    for name, value in values.items():
        client.param_set(name, value)
    for name, value in values.items():
        got = client.param_get(name)
        if struct.pack("<f", got) != struct.pack("<f", value):
            raise QuadError(f"parameter {name}: asked {value!r}, read back {got!r}")


ARMABLE_ASK_S = 0.1  # wall s between the SYS_STATUS requests of wait_armable


def wait_armable(client: MavClient, timeout_s: float = 30.0) -> None:
    """Wait until SYS_STATUS reports the pre-arm check healthy (plant state flowing), asking
    for one (MAV_CMD_REQUEST_MESSAGE) every ARMABLE_ASK_S as QGC asks for what it waits on:
    the stream's own 1 Hz would add half a second on average, and a lasting higher rate
    would change what the vehicle streams afterwards. The asks' ACKs are taken too, so
    none is left for the caller's next command to mistake for its own."""
    bit = int(ml.MAV_SYS_STATUS_PREARM_CHECK)
    ask = ml.command_long(client.ts, client.tc, ml.MAV_CMD_REQUEST_MESSAGE,
                          (float(ml.message_id("SYS_STATUS")),))
    count = {"asked": 0, "acked": 0}

    def ready(m: ml.MavMessage) -> bool:
        if m.get_type() == "COMMAND_ACK" and m.command == ml.MAV_CMD_REQUEST_MESSAGE:
            count["acked"] += 1
        return m.get_type() == "SYS_STATUS" and bool(m.onboard_control_sensors_health & bit)

    deadline = time.monotonic() + timeout_s
    while True:
        client.link.send(ask)
        count["asked"] += 1
        try:
            client.wait_for(ready, ARMABLE_ASK_S, "pre-arm")
            break
        except GcsTimeout:
            if time.monotonic() >= deadline:
                raise GcsTimeout(f"no SYS_STATUS with the pre-arm checks passed from system "
                                 f"{client.ts} within {timeout_s:g} s") from None
    def all_acked(m: ml.MavMessage) -> bool:
        ready(m)  # counts an ACK
        return count["acked"] >= count["asked"]

    if count["acked"] < count["asked"]:
        try:
            client.wait_for(all_acked, ARMABLE_ASK_S, "the asks' ACKs")
        except GcsTimeout:
            pass  # an ACK lost on the way: then none is left to mistake either
def wait_disarmed(client: MavClient, timeout_s: float) -> None:
    client.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not (m.base_mode & 128),
                    timeout_s, "the vehicle to land and disarm")


def resume_plant(link: ml.UdpLink, port: int, timeout_s: float = 5.0,
                 pause: bool = False) -> None:
    """Start the clock of a plant started paused (MAV_CMD_DO_PAUSE_CONTINUE, continue);
    ``pause``: stop a lockstep plant's clock instead (it holds its state until resumed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.send_to(ml.command_long(1, 0, ml.MAV_CMD_DO_PAUSE_CONTINUE, (0.0 if pause else 1.0,)),
                     ("127.0.0.1", port))
        for m, addr in link.recv(0.2):
            if addr == ("127.0.0.1", port) and m.get_type() == "COMMAND_ACK" and \
                    m.command == ml.MAV_CMD_DO_PAUSE_CONTINUE:
                return
    raise QuadError(f"the plant on port {port} did not {'pause' if pause else 'resume'} "
                    f"within {timeout_s:g} s")
