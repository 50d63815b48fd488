"""groundstation.sitl.setup.wait_armable asks for SYS_STATUS (MAV_CMD_REQUEST_MESSAGE) while
it waits, as QGC asks for what it waits on, instead of waiting for the 1 Hz stream; and it
still gives up at its deadline, naming what it waited for. The vehicle here answers only
what it is asked (over the in-memory link seam), so a wait on the stream would never end."""

from __future__ import annotations

import threading

import pytest

from common import mavlink as ml
from common.errors import GcsTimeout
from groundstation.gcs.client import MavClient
from groundstation.sitl.setup import wait_armable

PREARM = int(ml.MAV_SYS_STATUS_PREARM_CHECK)


class AskedOnly:
    """A vehicle that sends SYS_STATUS only when asked, ready after ``ready_after`` asks."""

    def __init__(self, ready_after: int) -> None:
        self.link = ml.MemoryLink(1, 1, name="fc")
        self.ready_after, self.asked = ready_after, 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def client(self) -> MavClient:
        gcs = ml.MemoryLink(255, 190, name="gcs")
        self.link.connect(gcs)
        return MavClient(gcs, 1, 1)

    def _run(self) -> None:
        while not self._stop.is_set():
            for m, _ in self.link.recv(0.01):
                if m.get_type() == "COMMAND_LONG" and \
                        m.command == ml.MAV_CMD_REQUEST_MESSAGE and \
                        int(m.param1) == ml.message_id("SYS_STATUS"):
                    self.asked += 1
                    health = PREARM if self.asked > self.ready_after else 0
                    self.link.send(ml.message("SYS_STATUS",
                                              onboard_control_sensors_health=health))
                    self.link.send(ml.command_ack(ml.MAV_CMD_REQUEST_MESSAGE,
                                                  ml.MAV_RESULT_ACCEPTED, 255, 190))

    def __enter__(self) -> AskedOnly:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join(2.0)


def test_it_asks_until_the_vehicle_says_ready_and_leaves_no_ack_behind() -> None:
    """The vehicle answers with the message, then the ACK (as the FC may): the last ACK
    is taken too, so the caller's next wait sees none."""
    with AskedOnly(ready_after=3) as fc:
        client = fc.client()
        wait_armable(client, timeout_s=5.0)
        assert fc.asked == 4
        with pytest.raises(GcsTimeout):
            client.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 0.3, "a stray ACK")


def test_it_gives_up_at_its_deadline_saying_what_it_waited_for() -> None:
    with AskedOnly(ready_after=10**6) as fc, pytest.raises(GcsTimeout, match="pre-arm"):
        wait_armable(fc.client(), timeout_s=0.5)
    assert fc.asked >= 3
