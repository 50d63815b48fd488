"""The project's one exception hierarchy (drawn here so every caller can catch by meaning).

::

    QuadError
     +-- LinkTimeout (also a TimeoutError)
     |    +-- PlantTimeout      no HIL state from the plant in time
     |    +-- GcsTimeout        no answer from the vehicle / ground station in time
     +-- CommandRefused         a COMMAND_ACK other than MAV_RESULT_ACCEPTED
     +-- ParamRefused           a PARAM_SET not taken (echoed value differs, or unknown id)
     +-- MissionRefused         a MISSION_ACK other than MAV_MISSION_ACCEPTED
     +-- LinkError              a link that cannot be used as asked (e.g. a non-loopback target)
"""

from __future__ import annotations


class QuadError(Exception):
    """Base of every error this project raises on purpose."""


class LinkTimeout(QuadError, TimeoutError):
    """A wait on a link passed its deadline."""


class PlantTimeout(LinkTimeout):
    """The plant sent no state within the allowed time."""


class GcsTimeout(LinkTimeout):
    """The peer (vehicle or ground station) did not answer within the allowed time."""


class LinkError(QuadError):
    """A link was asked for something it refuses to do (bad address, closed socket)."""


class CommandRefused(QuadError):
    """A command was answered with a MAV_RESULT other than ACCEPTED.

    ``command`` is the MAV_CMD id, ``result`` the MAV_RESULT value received.
    """

    def __init__(self, command: int, result: int, message: str = "") -> None:
        self.command = command
        self.result = result
        super().__init__(message or f"command {command} refused: MAV_RESULT {result}")


class ParamRefused(QuadError):
    """A parameter was not set: ``name``, the value asked for and the value the vehicle holds."""

    def __init__(self, name: str, requested: float, actual: float | None,
                 message: str = "") -> None:
        self.name = name
        self.requested = requested
        self.actual = actual
        super().__init__(message
                         or f"parameter {name}: asked {requested!r}, vehicle has {actual!r}")


class MissionRefused(QuadError):
    """A mission transfer ended with a MAV_MISSION_RESULT other than ACCEPTED (``result``)."""

    def __init__(self, result: int, message: str = "") -> None:
        self.result = result
        super().__init__(message or f"mission refused: MAV_MISSION_RESULT {result}")
