"""The FC's MAVLink microservices behind one dispatcher: parameters, missions, commands, logs.

``FcMavlinkServices.handle(msg, sender_addr, now_s)`` routes one received message; it
never raises (hostile input is counted in ``errors``) and ignores messages addressed to
another system. The FC shell owns the link, the clock and everything else it receives
(HEARTBEAT, SET_POSITION_TARGET_LOCAL_NED, HIL_*): ``handle`` returns False for those.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from common.mavlink import Addr, Link, MavMessage
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services.command import CommandService, Handler
from fc.vehicle.services.log import LogService
from fc.vehicle.services.mission import MissionService, item_from_wire, item_to_wire
from fc.vehicle.services.params import ParamService, Sender
from fc.vehicle.services.status import StatusSender
from fc.vehicle.stores import MissionStore

__all__ = ["CommandService", "FcMavlinkServices", "Handler", "MissionService", "MissionStore",
           "ParamService", "Sender", "StatusSender", "item_from_wire", "item_to_wire"]

log = logging.getLogger(__name__)

Route = Callable[[MavMessage, Sender, float], None]
_MISSION_PLANNER_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER: some GCSes address missions to it


class FcMavlinkServices:
    """Parameter, mission and command services of one vehicle (``sysid``, ``compid``)."""

    def __init__(self, link: Link, registry: ParamRegistry, store: MissionStore,
                 sysid: int = 1, compid: int = 1, handlers: dict[int, Handler] | None = None,
                 item_timeout_s: float = 1.5, max_retries: int = 5,
                 max_items: int = 1000, home_alt_m: float | None = None,
                 status: StatusSender | None = None, log_dir: Path | None = None,
                 log_current: Callable[[], Path | None] = lambda: None) -> None:
        self.link = link
        self.sysid = sysid
        self.compid = compid
        # The vehicle's one STATUSTEXT sender (to every link and the log), or one of our own.
        self.status = status if status is not None else StatusSender(link)
        self.params = ParamService(registry, link, self.status)
        self.mission = MissionService(store, link, self.status, item_timeout_s, max_retries,
                                      max_items, home_alt_m=home_alt_m)
        self.commands = CommandService(link, handlers)
        self.logs = LogService(log_dir, link, self.status, log_current)  # the .tlog files
        self.errors = 0
        self.ignored_other_target = 0
        m, p, c = self.mission, self.params, self.commands
        # message type -> (handler, accepted target components)
        own, any_ = (0, compid), (0, compid, _MISSION_PLANNER_COMPID)
        self._routes: dict[str, tuple[Route, tuple[int, ...]]] = {
            "PARAM_REQUEST_LIST": (lambda msg, s, t: p.handle_request_list(msg, s), own),
            "PARAM_REQUEST_READ": (lambda msg, s, t: p.handle_request_read(msg, s), own),
            "PARAM_SET": (lambda msg, s, t: p.handle_set(msg, s), own),
            "MISSION_COUNT": (m.handle_count, any_),
            "MISSION_ITEM_INT": (m.handle_item, any_),
            "MISSION_ITEM": (m.handle_item, any_),
            "MISSION_ACK": (m.handle_ack, any_),
            "MISSION_REQUEST_LIST": (m.handle_request_list, any_),
            "MISSION_REQUEST_INT": (m.handle_request, any_),
            "MISSION_REQUEST": (m.handle_request, any_),
            "MISSION_CLEAR_ALL": (m.handle_clear_all, any_),
            "MISSION_SET_CURRENT": (m.handle_set_current, any_),
            "MISSION_WRITE_PARTIAL_LIST": (m.handle_write_partial_list, any_),
            "MISSION_REQUEST_PARTIAL_LIST": (m.handle_request_partial_list, any_),
            "COMMAND_LONG": (c.handle_long, own),
            "COMMAND_INT": (c.handle_int, own),
            **{name: (fn, own) for name, fn in self.logs.routes().items()},
        }

    def handle(self, msg: MavMessage, sender_addr: Addr | None, now_s: float) -> bool:
        """Route one message; True if it was a service message (for us or not)."""
        try:
            route = self._routes.get(msg.get_type())
            if route is None:
                return False
            handler, components = route
            target_sys = getattr(msg, "target_system", 0)
            target_comp = getattr(msg, "target_component", 0)
            if target_sys not in (0, self.sysid) or target_comp not in components:
                self.ignored_other_target += 1
                return True
            sender = Sender(msg.get_srcSystem(), msg.get_srcComponent(), sender_addr)
            handler(msg, sender, now_s)
            return True
        except Exception:  # nothing a peer sends may take the FC down
            self.errors += 1
            log.exception("error handling %s", getattr(msg, "get_type", lambda: "?")())
            return True

    def tick(self, now_s: float) -> None:
        """Time-driven work (mission upload retries); never raises."""
        try:
            self.mission.tick(now_s)
            self.logs.tick(now_s)  # a bounded batch of LOG_DATA
        except Exception:
            self.errors += 1
            log.exception("error in mission tick")
