"""Fuzz target "mavlink": bytes -> MAVLink byte stream -> the FC's parameter, mission and
command services: the vehicle the FC process flies (fc.vehicle.vehicle.build_vehicle, the
same wiring) over a common.mavlink.MemoryLink to two ground stations.

Input: byte 0 chooses the mode and the vehicle's starting state, the rest is the body.

* mode 0/3, structured: an atheris.FuzzedDataProvider builds well-formed but hostile
  messages (NaN/inf floats, huge counts, out-of-range seq, unknown command and parameter
  ids, whole mission and geofence uploads with one field spoilt), packed by a ground-station link so
  they pass the CRC, interleaved with clock jumps that drive upload retries and timeouts;
* mode 1, raw: the body is injected as one datagram and parsed by pymavlink;
* mode 2, raw with repaired checksums: as 1, after every frame's CRC is recomputed, so
  mutated payloads reach the decoder and the handlers.

Invariants, checked after every message (an AssertionError is a crash for atheris):
no exception escapes a handler (the dispatcher's and the command service's error counters
stay 0, so does the registry's listener counter); a parameter changes only through an
accepted PARAM_SET of that id, REAL32, to the value asked (or the bound float32 rounds it
to), and every PARAM_SET of a known id is echoed with the value now held; every parameter
stays finite and within its declaration (common.parameters); the stored mission changes
only when a MISSION_ACK ACCEPTED of its mission_type goes back to the sender of the
message, an upload's last item, a MISSION_COUNT 0 or a MISSION_CLEAR_ALL, and what is
stored validates; the same holds for the stored geofence (mission_type FENCE); every command
addressed to the FC gets exactly one COMMAND_ACK, to its sender, others none.
"""

from __future__ import annotations

import logging
import math
import sys
from typing import Any

import atheris

from fuzz._support import fix_crcs, hostile_float, hostile_int, instrumented, nan_key

with instrumented(__name__ == "__main__"):
    import numpy as np

    from common import mavlink as ml
    from common.frames import Home
    from common.parameters import PARAMS, SPEC_BY_NAME
    from fc.vehicle.params import ParamRegistry
    from fc.vehicle.services import MissionStore, item_from_wire, item_to_wire
    from fc.vehicle.services.params import f32, param_id_str
    from fc.vehicle.vehicle import build_vehicle
    from missions.fence import fence_item_error, fence_to_items, validate_fence
    from missions.model import (
        Fence,
        FenceCircle,
        FencePolygon,
        MissionError,
        MissionItem,
    )
    from missions.validate import validate_mission

HOME = Home(47.397742, 8.545594, 488.0)
FC_SYS, FC_COMP = 1, 1
CLIENTS = ((255, 190), (254, 190))
MAX_MESSAGES = 64
LAT, LON = HOME.lat_deg, HOME.lon_deg
GOOD_MISSION = (
    MissionItem(22, alt_m=2.0),
    MissionItem(16, lat_deg=LAT + 1e-5, lon_deg=LON, alt_m=2.0),
    MissionItem(178, frame=2, param1=1.0, param2=2.0, param3=-1.0),
    MissionItem(18, param1=1.0, param3=1.0, lat_deg=LAT, lon_deg=LON, alt_m=2.0),
    MissionItem(115, frame=2, param1=5.0, param2=0.0, param3=0.0, param4=0.0),
    MissionItem(20),
    MissionItem(21, alt_m=0.0),
)
GOOD_FENCE = Fence(
    (FencePolygon(True, ((LAT - 1e-3, LON - 1e-3), (LAT - 1e-3, LON + 1e-3),
                         (LAT + 1e-3, LON + 1e-3), (LAT + 1e-3, LON - 1e-3))),),
    (FenceCircle(False, (LAT + 2e-4, LON), 5.0),), (LAT, LON, 10.0))
MISSION, FENCE, ALL_TYPES = 0, 1, 255  # MAV_MISSION_TYPE
PARAM_NAMES = [s.name for s in PARAMS]
COMMAND_IDS = (400, 22, 21, 20, 176, 300, 512, 511, 510, 410, 520, 0, 183, 185, 246, 65535)
MSG_IDS = (0.0, 1.0, 24.0, 30.0, 31.0, 32.0, 33.0, 147.0, 148.0, 242.0, 245.0, 16777215.0,
           16777216.0, -1.0)
ITEM_FIELDS = (("seq", "u16"), ("frame", "u8"), ("command", "u16"), ("current", "u8"),
               ("autocontinue", "u8"), ("param1", "f"), ("param2", "f"), ("param3", "f"),
               ("param4", "f"), ("x", "i32"), ("y", "i32"), ("z", "f"), ("mission_type", "u8"))
_RANGES = {"u8": (0, 255), "u16": (0, 65535), "i16": (-32768, 32767),
           "i32": (-(2**31), 2**31 - 1)}
_LATLON_INTS = (0, 473977420, 85455940, 2**31 - 1, -(2**31), 900000000, 900000001, 1800000001)


class _LogTrap(logging.Handler):
    """Keeps what the services log at ERROR (a swallowed exception) for the crash report."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(self.format(record))


_TRAP = _LogTrap()
_TRAP.setFormatter(logging.Formatter("%(name)s: %(message)s"))


def _same_value(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


class _Where:
    """Names a message in a failed assertion (formatted only when one fails)."""

    def __init__(self, msg: Any) -> None:
        self.msg = msg

    def __str__(self) -> str:
        return f"{self.msg.get_type()} {self.msg.to_dict()}"


class FakeFc:
    """The FC's vehicle (fc.vehicle.vehicle.build_vehicle, as the process builds it) on a
    MemoryLink to two ground stations, with the harness's clock and plant switch."""

    def __init__(self, flags: int) -> None:
        self.alive = bool(flags & 32)
        self.registry = ParamRegistry(None)
        self.store = MissionStore(None)
        if flags & 16:
            self.store.set(GOOD_MISSION)
        if flags & 64:
            self.store.fence.set(GOOD_FENCE)
        self.link = ml.MemoryLink(FC_SYS, FC_COMP, name="fc")
        self.sent: list[Any] = []
        self.link.send_filter = self._record
        self.clients = [ml.MemoryLink(s, c, name=f"gcs{s}") for s, c in CLIENTS]
        for c in self.clients:
            self.link.connect(c)
        self.vehicle = build_vehicle(self.registry, self.store, HOME, FC_SYS, self.link,
                                     link_errors=lambda: self.link.stats.bad_packets)
        self.services = self.vehicle.services
        self.flight = self.vehicle.flight
        self.now = 0.0
        self._clock()
        if flags & 4:
            self.flight.set_state(np.zeros(12), 0.0)
            if flags & 8:
                self.flight.arm(True)
        self.last_requested_seq = 0

    def _record(self, msg: Any) -> bool:
        self.sent.append(msg)
        if msg.get_type() == "MISSION_REQUEST_INT":
            self.last_requested_seq = int(msg.seq)
        return True

    def _clock(self) -> None:
        """The vehicle's wall time, and the plant alive (state just now) or silent."""
        v = self.vehicle
        v.wall_s = self.now
        v.failsafes.plant.last_state_wall_s = self.now if self.alive else -math.inf

    # --- delivery and the invariants --------------------------------------------------------
    def deliver(self) -> None:
        """Parse what reached the FC's link and hand every message to the services."""
        for msg, addr in self.link.recv(0.0):
            self.now += 0.01
            self.dispatch(msg, addr)
        for c in self.clients:  # the replies were packed; the ground stations drop them
            c.recv(0.0)

    def counters(self) -> tuple[int, int, int]:
        s = self.services
        return s.errors, s.commands.handler_errors, self.registry.listener_errors

    def dispatch(self, msg: Any, addr: Any) -> None:
        svc = self.services
        params0, mission0 = self.registry.values(), self.store.get()
        fence0 = self.store.fence.items()
        errors0, ignored0 = self.counters(), svc.ignored_other_target
        self.sent.clear()
        _TRAP.records.clear()
        self._clock()
        routed = svc.handle(msg, addr, self.now)
        kind = msg.get_type()
        where = _Where(msg)
        assert self.counters() == errors0, f"exception in a handler on {where}: {_TRAP.records}"
        if not routed:
            assert self.registry.values() == params0 and self.store.get() is mission0 \
                and self.store.fence.items() is fence0, where
            return
        for_us = svc.ignored_other_target == ignored0
        self.check_params(msg, params0, for_us, where)
        self.check_mission(msg, mission0, where)
        self.check_fence(msg, fence0, where)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            acks = [m for m in self.sent if m.get_type() == "COMMAND_ACK"]
            if not for_us:
                assert not acks, f"command for another vehicle acked: {where}"
            else:
                assert len(acks) == 1, f"{len(acks)} COMMAND_ACKs for {where}"
                ack = acks[0]
                assert ack.command == msg.command and 0 <= ack.result <= 9, (ack, where)
                assert (ack.target_system, ack.target_component) == \
                    (msg.get_srcSystem(), msg.get_srcComponent()), f"ACK misaddressed: {where}"

    def check_params(self, msg: Any, before: dict[str, float], for_us: bool, where: _Where) -> None:
        after = self.registry.values()
        is_set = msg.get_type() == "PARAM_SET"
        if after == before and not is_set:
            return
        for spec in PARAMS:
            value = after[spec.name]
            assert math.isfinite(value) and spec.check(value) is None, \
                f"{spec.name} = {value!r} outside its declaration after {where}"
        changed = [k for k in before if not _same_value(before[k], after[k])]
        name = param_id_str(msg.param_id) if is_set else ""
        if changed:
            assert is_set and for_us and changed == [name], f"params {changed} changed by {where}"
            assert int(msg.param_type) == ml.MAV_PARAM_TYPE_REAL32, where
            spec, held, asked = SPEC_BY_NAME[name], after[name], float(msg.param_value)
            assert held == asked or (held in (spec.min, spec.max) and f32(held) == f32(asked)), \
                f"{name} holds {held!r}, asked {asked!r}: {where}"
        if is_set and for_us and name in SPEC_BY_NAME:
            echoes = [m for m in self.sent if m.get_type() == "PARAM_VALUE"]
            assert len(echoes) == 1, f"{len(echoes)} PARAM_VALUE echoes of {where}"
            assert param_id_str(echoes[0].param_id) == name, where
            assert _same_value(f32(echoes[0].param_value), f32(after[name])), \
                f"echo {echoes[0].param_value!r}, held {after[name]!r}: {where}"

    def check_mission(self, msg: Any, before: tuple[MissionItem, ...], where: _Where) -> None:
        after = self.store.get()
        if after is before or [nan_key(i) for i in after] == [nan_key(i) for i in before]:
            return
        kind = self.check_accepted(msg, MISSION, "mission", where)
        if not after:
            assert kind == "MISSION_CLEAR_ALL" or (kind == "MISSION_COUNT" and msg.count == 0), \
                f"mission emptied by {where}"
            return
        assert len(after) <= self.services.mission.max_items, where
        try:
            validate_mission(after)
        except MissionError as exc:
            raise AssertionError(f"stored mission does not validate ({exc}) after {where}"
                                 ) from None
        assert kind.startswith("MISSION_ITEM"), where
        item = nan_key(item_from_wire(msg, HOME.alt_m))
        assert item in [nan_key(i) for i in after], f"the last item is not stored: {where}"

    def check_accepted(self, msg: Any, mission_type: int, what: str, where: _Where) -> str:
        """A change of the stored mission (or fence): by a message that may make it, acked
        ACCEPTED, with its mission_type, to the message's sender. Returns the message type."""
        kind = msg.get_type()
        assert kind in ("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_COUNT",
                        "MISSION_CLEAR_ALL"), f"{what} changed by {where}"
        # MISSION_CLEAR_ALL of MAV_MISSION_TYPE_ALL clears every type, with one ACK of ALL
        everything = kind == "MISSION_CLEAR_ALL" and int(msg.mission_type) == ALL_TYPES
        assert int(msg.mission_type) == mission_type or everything, f"{what} changed by {where}"
        acks = [m for m in self.sent if m.get_type() == "MISSION_ACK"]
        assert len(acks) == 1 and acks[0].type == ml.MAV_MISSION_ACCEPTED \
            and acks[0].mission_type == int(msg.mission_type), \
            f"{what} changed without an ACCEPTED ack ({acks}): {where}"
        assert (acks[0].target_system, acks[0].target_component) == \
            (msg.get_srcSystem(), msg.get_srcComponent()), f"{what} ACK misaddressed: {where}"
        return str(kind)

    def check_fence(self, msg: Any, before: tuple[MissionItem, ...], where: _Where) -> None:
        after = self.store.fence.items()
        if after is before or [nan_key(i) for i in after] == [nan_key(i) for i in before]:
            return
        kind = self.check_accepted(msg, FENCE, "fence", where)
        if not after:
            assert kind == "MISSION_CLEAR_ALL" or (kind == "MISSION_COUNT" and msg.count == 0), \
                f"fence emptied by {where}"
            return
        try:
            validate_fence(self.store.fence.get())
        except MissionError as exc:
            raise AssertionError(f"stored fence does not validate ({exc}) after {where}"
                                 ) from None
        assert kind.startswith("MISSION_ITEM"), where
        assert fence_item_error(item_from_wire(msg)) is None, f"bad fence item stored: {where}"

    def tick(self, dt_s: float) -> None:
        params0, mission0, errors0 = self.registry.values(), self.store.get(), self.counters()
        fence0 = self.store.fence.items()
        self.now += dt_s
        self._clock()
        self.services.tick(self.now)
        assert self.counters() == errors0, f"exception in mission tick: {_TRAP.records}"
        assert self.registry.values() == params0, "parameters changed by a tick"
        assert self.store.get() is mission0, "mission changed by a tick"
        assert self.store.fence.items() is fence0, "fence changed by a tick"
        for c in self.clients:
            c.recv(0.0)


# --- hostile messages ----------------------------------------------------------------------

def _target(fdp: atheris.FuzzedDataProvider) -> dict[str, int]:
    return {"target_system": hostile_int(fdp, 0, 255, (1, 1, 1, 0)),
            "target_component": hostile_int(fdp, 0, 255, (1, 1, 0, 190))}


def _param_id(fdp: atheris.FuzzedDataProvider) -> bytes:
    how = fdp.ConsumeIntInRange(0, 5)
    name = fdp.PickValueInList(PARAM_NAMES)
    if how <= 2:
        return name.encode()
    if how == 3:
        return name.lower().encode()
    if how == 4:
        return (name + fdp.ConsumeUnicodeNoSurrogates(4)).encode("utf-8", "replace")[:16]
    return fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 16))


def _param_value(fdp: atheris.FuzzedDataProvider, pid: bytes) -> float:
    spec = SPEC_BY_NAME.get(pid.decode("ascii", "replace"))
    extra = () if spec is None else (spec.min, spec.max, spec.default, spec.max * 1.0000001,
                                     spec.min - 1e-3, spec.default + 0.5)
    return hostile_float(fdp, extra)


def _field(fdp: atheris.FuzzedDataProvider, kind: str, likely: tuple[int, ...] = ()) -> Any:
    if kind == "f":
        return hostile_float(fdp)
    lo, hi = _RANGES[kind]
    return hostile_int(fdp, lo, hi, likely)


def _item(fdp: atheris.FuzzedDataProvider, fc: FakeFc, name: str) -> Any:
    fields: dict[str, Any] = _target(fdp)
    for fname, kind in ITEM_FIELDS:
        likely = {"seq": (fc.last_requested_seq, 0, 1), "frame": (3, 6, 2, 0, 5),
                  "command": (16, 18, 20, 21, 22, 115, 178, 5000, 5001, 5002, 5003, 5004),
                  "autocontinue": (0, 1),
                  "mission_type": (0, 0, 1), "x": _LATLON_INTS, "y": _LATLON_INTS}
        fields[fname] = _field(fdp, kind, likely.get(fname, ()))
    if name == "MISSION_ITEM":  # the float variant: x, y are degrees
        fields["x"] = hostile_float(fdp, (LAT, 0.0))
        fields["y"] = hostile_float(fdp, (LON, 0.0))
    return ml.message(name, **fields)


def _upload(fdp: atheris.FuzzedDataProvider, fc: FakeFc, client: ml.MemoryLink,
            mission_type: int) -> None:
    """A whole upload of a flyable mission (or a usable fence), now and then with one field
    of an item spoilt."""
    good = GOOD_MISSION if mission_type == MISSION else fence_to_items(GOOD_FENCE)
    n = fdp.ConsumeIntInRange(1, len(good))
    start = fdp.ConsumeIntInRange(0, len(good) - 1)
    items = [good[(start + i) % len(good)] for i in range(n)]
    client.send(ml.mission_count(FC_SYS, FC_COMP, n, mission_type))
    fc.deliver()
    for seq, item in enumerate(items):
        msg = item_to_wire(item, seq, FC_SYS, FC_COMP, mission_type=mission_type)
        if fdp.ConsumeIntInRange(0, 7) == 0:
            fname, kind = fdp.PickValueInList(list(ITEM_FIELDS))
            setattr(msg, fname, _field(fdp, kind))
        client.send(msg)
        fc.deliver()


def _message(fdp: atheris.FuzzedDataProvider, fc: FakeFc, op: int) -> Any:
    mtype = {"mission_type": hostile_int(fdp, 0, 255, (0, 0, 0, 1, 2))}
    if op == 0:
        pid = _param_id(fdp)
        return ml.message("PARAM_SET", **_target(fdp), param_id=pid,
                          param_value=_param_value(fdp, pid),
                          param_type=hostile_int(fdp, 0, 255, (9, 9, 9, 6, 10)))
    if op == 1:
        return ml.message("PARAM_REQUEST_READ", **_target(fdp), param_id=_param_id(fdp),
                          param_index=hostile_int(fdp, -32768, 32767, (-1, 0, 40, 41, 42)))
    if op == 2:
        return ml.message("PARAM_REQUEST_LIST", **_target(fdp))
    if op == 3:
        return ml.message("MISSION_COUNT", **_target(fdp), **mtype,
                          count=hostile_int(fdp, 0, 65535, (0, 1, 2, 3, 7, 1000, 1001)))
    if op in (4, 5):
        return _item(fdp, fc, "MISSION_ITEM_INT" if op == 4 else "MISSION_ITEM")
    if op == 6:
        return ml.message("MISSION_ACK", **_target(fdp), **mtype,
                          type=hostile_int(fdp, 0, 255, (0, 1, 13, 15)))
    if op == 7:
        return ml.message("MISSION_REQUEST_LIST", **_target(fdp), **mtype)
    if op in (8, 9, 10):
        name = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_SET_CURRENT")[op - 8]
        fields = {**_target(fdp), "seq": hostile_int(fdp, 0, 65535, (0, 1, 6, 7, 65535))}
        if op != 10:
            fields.update(mtype)
        return ml.message(name, **fields)
    if op == 11:
        return ml.message("MISSION_CLEAR_ALL", **_target(fdp), **mtype)
    if op in (12, 13):
        name = "MISSION_WRITE_PARTIAL_LIST" if op == 12 else "MISSION_REQUEST_PARTIAL_LIST"
        return ml.message(name, **_target(fdp), **mtype,
                          start_index=hostile_int(fdp, -32768, 32767, (-1, 0, 1, 6, 7)),
                          end_index=hostile_int(fdp, -32768, 32767, (-1, 0, 1, 6, 7)))
    params = [hostile_float(fdp, (*MSG_IDS, 21196.0, 4.0, 6.0, 29.0, 157.0, 3.0))
              for _ in range(7)]
    command = hostile_int(fdp, 0, 65535, COMMAND_IDS)
    if op == 14:
        return ml.message("COMMAND_LONG", **_target(fdp), command=command,
                          confirmation=hostile_int(fdp, 0, 255, (0, 1)),
                          **{f"param{i + 1}": v for i, v in enumerate(params)})
    return ml.message("COMMAND_INT", **_target(fdp), command=command,
                      frame=hostile_int(fdp, 0, 255, (0, 3, 5, 6, 1, 11)),
                      x=_field(fdp, "i32", _LATLON_INTS), y=_field(fdp, "i32", _LATLON_INTS),
                      z=params[6], **{f"param{i + 1}": v for i, v in enumerate(params[:4])})


def _structured(fc: FakeFc, body: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(body)
    for _ in range(MAX_MESSAGES):
        if fdp.remaining_bytes() == 0:
            break
        op = fdp.ConsumeIntInRange(0, 19)
        client = fc.clients[fdp.ConsumeIntInRange(0, 1)]
        if op == 16:
            fc.tick(fdp.PickValueInList([0.0, 0.5, 1.6, 5.0, 100.0]))
        elif op in (17, 18):
            _upload(fdp, fc, client, MISSION if op == 17 else FENCE)
        elif op == 19:
            fc.alive = not fc.alive
        else:
            client.send(_message(fdp, fc, op))
            fc.deliver()


def TestOneInput(data: bytes) -> None:  # noqa: N802 - the name atheris expects
    if not data:
        return
    flags, body = data[0], data[1:]
    fc = FakeFc(flags)
    mode = flags & 3
    if mode in (1, 2):
        fc.link.inject(fix_crcs(body, ml.crc_extra) if mode == 2 else body, "gcs255")
        fc.deliver()
        fc.tick(2.0)
    else:
        _structured(fc, body)
    mission = fc.store.get()
    if mission:
        validate_mission(mission)


def main() -> None:
    for name in ("fc", "common"):  # swallowed exceptions go to the crash report, not stderr
        logger = logging.getLogger(name)
        logger.addHandler(_TRAP)
        logger.propagate = False
    atheris.Setup(sys.argv, TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
