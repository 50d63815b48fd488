"""Failsafe decisions (issue 7): GCS link loss and geofence, as small pure state machines.

The FC process feeds them times and positions and carries out the action they return; they
read no clock and do no I/O. Actions are PX4's numbering where PX4 has one:

- GCS link loss (``NAV_DLL_ACT``, after ``COM_DL_LOSS_T`` s without a GCS heartbeat, wall
  time since the GCS lives in wall time): 0 none, 1 hold, 2 land, 3 RTL, 4 disarm. The
  default is 0, as in PX4 and ArduPilot (FS_GCS_ENABLE 0): a failsafe is the operator's
  choice.
- Geofence (``GF_ACTION`` when the vehicle is farther than ``GF_MAX_HOR_DIST`` m from home
  horizontally or higher than ``GF_MAX_VER_DIST`` m; 0 = that limit off): 0 none, 1 warn,
  2 hold, 3 RTL, 5 land (PX4's GF_ACTION values; 4, terminate, is not offered).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

ACT_NONE, ACT_HOLD, ACT_LAND, ACT_RTL, ACT_DISARM, ACT_WARN = "none", "hold", "land", "rtl", \
    "disarm", "warn"
DLL_ACTIONS = {0: ACT_NONE, 1: ACT_HOLD, 2: ACT_LAND, 3: ACT_RTL, 4: ACT_DISARM}
GF_ACTIONS = {0: ACT_NONE, 1: ACT_WARN, 2: ACT_HOLD, 3: ACT_RTL, 5: ACT_LAND}


@dataclass
class GcsLinkMonitor:
    """Fires once when no GCS heartbeat came for ``timeout_s``; re-arms when one comes back."""

    timeout_s: float
    action: str = ACT_NONE
    last_heartbeat_s: float = -math.inf
    lost: bool = False

    def heartbeat(self, now_s: float) -> bool:
        """Record a GCS heartbeat; True if this one ends a loss (the link is back)."""
        back = self.lost
        self.last_heartbeat_s = now_s
        self.lost = False
        return back

    def check(self, now_s: float, armed: bool) -> str | None:
        """The action to take now (once per loss), or None. A link never seen is not lost:
        a vehicle nobody attached to flies its mission."""
        if self.lost or not math.isfinite(self.last_heartbeat_s):
            return None
        if now_s - self.last_heartbeat_s > self.timeout_s:
            self.lost = True
            return self.action if armed and self.action != ACT_NONE else None
        return None


@dataclass
class Geofence:
    """A cylinder about home: horizontal radius and ceiling (m, ENU); 0 disables a limit."""

    max_hor_m: float = 0.0
    max_ver_m: float = 0.0
    action: str = ACT_NONE
    breached: bool = False

    def breach(self, pos_enu_m: tuple[float, float, float],
               home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str | None:
        """Why the vehicle is outside the fence, or None. Fires once per excursion."""
        dx, dy = pos_enu_m[0] - home_enu_m[0], pos_enu_m[1] - home_enu_m[1]
        up = pos_enu_m[2] - home_enu_m[2]
        why = None
        if self.max_hor_m > 0 and math.hypot(dx, dy) > self.max_hor_m:
            why = f"{math.hypot(dx, dy):.1f} m out, radius {self.max_hor_m:g} m"
        elif self.max_ver_m > 0 and up > self.max_ver_m:
            why = f"{up:.1f} m up, ceiling {self.max_ver_m:g} m"
        if why is None:
            self.breached = False
            return None
        if self.breached:
            return None
        self.breached = True
        return why


class Failsafes:
    """The failsafes of one vehicle, configured from its parameters, acting on its flight.

    The process shell calls ``gcs_heartbeat`` for every GCS heartbeat, ``check_link`` from its
    GCS poll (wall time) and ``check_fence`` after each control tick; each returns the
    (MAV_SEVERITY, text) lines to report."""

    def __init__(self, registry: Any, flight: Any) -> None:
        self.registry = registry
        self.flight = flight
        self.link = GcsLinkMonitor(1.0)
        self.fence = Geofence()
        self.reload()

    def reload(self) -> None:
        r = self.registry
        self.link.timeout_s = r.get("COM_DL_LOSS_T")
        self.link.action = DLL_ACTIONS[int(r.get("NAV_DLL_ACT"))]
        self.fence.max_hor_m = r.get("GF_MAX_HOR_DIST")
        self.fence.max_ver_m = r.get("GF_MAX_VER_DIST")
        self.fence.action = GF_ACTIONS.get(int(r.get("GF_ACTION")), ACT_NONE)

    def _apply(self, action: str) -> str:
        f = self.flight
        outcome = {ACT_HOLD: f.hold, ACT_LAND: f.land, ACT_RTL: f.rtl,
                   ACT_DISARM: lambda: f.disarm(force=True)}.get(action)
        if outcome is None:
            return "no action"
        why = outcome()
        return action if why is None else f"{action} refused: {why}"

    def gcs_heartbeat(self, now_s: float) -> list[tuple[int, str]]:
        if self.link.heartbeat(now_s):
            return [(6, "GCS link regained")]
        return []

    def check_link(self, now_s: float) -> list[tuple[int, str]]:
        action = self.link.check(now_s, self.flight.armed)
        if action is None:
            return []
        done = self._apply(action)
        return [(2, f"GCS link lost {self.link.timeout_s:g} s: {done}")]

    def check_fence(self) -> list[tuple[int, str]]:
        if not self.flight.armed or self.fence.action == ACT_NONE:
            return []
        pos = self.flight.x
        why = self.fence.breach((float(pos[3]), float(pos[4]), float(pos[5])))
        if why is None:
            return []
        if self.fence.action == ACT_WARN:
            return [(4, f"Geofence: {why}")]
        return [(2, f"Geofence: {why}: {self._apply(self.fence.action)}")]
