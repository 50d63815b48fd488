"""Parameter registry (persistence, validation) and the parameter protocol through MavClient."""

import json
import math
import threading
import time

import pytest

from common import mavlink as ml
from common.errors import GcsTimeout, ParamRefused
from common.frames import Home
from common.parameters import PARAMS
from fc.vehicle.params import ParamRegistry
from fc.vehicle.services import FcMavlinkServices, MissionStore
from fc.vehicle.vehicle import NoLog, build_vehicle
from groundstation.gcs.client import MavClient


class Vehicle:
    """FcMavlinkServices pumped by a thread over a MemoryLink (the FC process in miniature)."""

    def __init__(self, registry=None, store=None, handlers=None, item_timeout_s=0.2):
        self.registry = registry or ParamRegistry(None)
        self.store = store or MissionStore(None)
        self.link = ml.MemoryLink(1, 1, name="fc")
        self.svc = FcMavlinkServices(self.link, self.registry, self.store, 1, 1, handlers,
                                     item_timeout_s=item_timeout_s)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def client(self, sysid=255, compid=190):
        link = ml.MemoryLink(sysid, compid, name=f"gcs{sysid}.{compid}")
        self.link.connect(link)
        return MavClient(link, 1, 1)

    def _run(self):
        while not self._stop.is_set():
            for m, addr in self.link.recv(0.02):
                self.svc.handle(m, addr, time.monotonic())
            self.svc.tick(time.monotonic())

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(2.0)


def test_registry_defaults_index_and_validation():
    reg = ParamRegistry(None)
    assert reg.count == len(PARAMS)
    assert reg.by_index(reg.index_of("SMC_K_Z")) == ("SMC_K_Z", reg.get("SMC_K_Z"))
    assert reg.by_index(reg.count) is None and reg.index_of("NOPE") is None
    seen = []
    reg.add_listener(lambda n, v: seen.append((n, v)))
    reg.add_listener(lambda n, v: 1 / 0)  # a broken listener is counted, not fatal
    assert reg.set("SMC_K_Z", 0.5)[0] and seen == [("SMC_K_Z", 0.5)]
    assert reg.listener_errors == 1
    for bad in (math.nan, math.inf, -1.0, 1e9):
        ok, why = reg.set("SMC_K_Z", bad)
        assert not ok and "SMC_K_Z" in why
    assert reg.get("SMC_K_Z") == 0.5
    assert not reg.set("SMC_SW_MODE", 1.5)[0]


def test_registry_persists_atomically_and_keeps_corrupt_file(tmp_path):
    path = tmp_path / "params.json"
    reg = ParamRegistry(path)
    reg.set("NAV_ACC_RAD", 0.75)
    assert json.loads(path.read_text())["params"]["NAV_ACC_RAD"] == 0.75
    assert ParamRegistry(path).get("NAV_ACC_RAD") == 0.75
    path.write_text("{not json")
    reg3 = ParamRegistry(path)
    assert reg3.get("NAV_ACC_RAD") == 10.0 and reg3.warnings
    assert (tmp_path / "params.json.bad").read_text() == "{not json"
    path.write_text(json.dumps({"params": {"NAV_ACC_RAD": 99999.0, "BOGUS": 1}}))
    reg4 = ParamRegistry(path)
    assert reg4.get("NAV_ACC_RAD") == 10.0 and len(reg4.warnings) == 2


def test_param_list_read_set_through_client():
    with Vehicle() as v:
        c = v.client()
        values = c.param_list(timeout_s=5)
        assert list(values) == [s.name for s in PARAMS]
        assert c.param_get("SMC_LAM_ROLL") == pytest.approx(67.50988, rel=1e-6)
        assert c.param_set("SMC_K_X", 0.25) == 0.25 and v.registry.get("SMC_K_X") == 0.25
        # Refused: the echo carries the old value and a STATUSTEXT says why.
        with pytest.raises(ParamRefused) as err:
            c.param_set("SMC_K_X", -3.0)
        assert err.value.actual == 0.25 and "range" in str(err.value)
        with pytest.raises(ParamRefused):
            c.param_set("SMC_K_X", math.nan)
        assert v.registry.get("SMC_K_X") == 0.25
        with pytest.raises(GcsTimeout):
            c.param_get("NO_SUCH_PARAM", timeout_s=0.1, retries=0)
        with pytest.raises(GcsTimeout):
            c.param_set("NO_SUCH_PARAM", 1.0, timeout_s=0.1, retries=0)
        assert v.svc.params.unknown_reads == 1 and v.svc.params.unknown_sets == 1


def test_a_refused_set_gives_its_own_reason_while_another_client_is_refused_too():
    # The vehicle tells every link its refusals; the soak's fuzzer made "the newest text"
    # someone else's. The reason given is the newest text that names the parameter.
    with Vehicle() as v:
        c, other = v.client(), v.client(sysid=200)
        stop = threading.Event()

        def refused_elsewhere() -> None:
            while not stop.is_set():
                other.link.send(ml.param_set(1, 1, "SMC_K_Z", -1.0))
                time.sleep(0.01)

        t = threading.Thread(target=refused_elsewhere, daemon=True)
        t.start()
        try:
            with pytest.raises(ParamRefused) as err:
                c.param_set("SMC_K_X", -3.0)
        finally:
            stop.set()
            t.join(2.0)
        assert any("SMC_K_Z" in text for text in c.statustexts)  # the other's were heard
        assert "SMC_K_X" in str(err.value).split("(", 1)[1], str(err.value)


def test_param_index_consistency_and_float32_bounds():
    reg = ParamRegistry(None)
    a, b = ml.MemoryLink.pair(1, 1, 255, 190)
    svc = FcMavlinkServices(a, reg, MissionStore(None))
    svc.handle(ml.param_request_list(1, 1), "x", 0.0)
    got = [m for m, _ in b.recv(0.1)]
    assert [m.param_index for m in got] == list(range(reg.count))
    assert {m.param_count for m in got} == {reg.count}
    assert {m.param_type for m in got} == {ml.MAV_PARAM_TYPE_REAL32}
    # 1e-6 is not exact in float32: setting the minimum still works.
    svc.handle(ml.param_set(1, 1, "SMC_BL_PHI", 1e-6), "x", 0.0)
    assert reg.get("SMC_BL_PHI") == 1e-6
    # By index.
    b.recv(0.01)
    svc.handle(ml.param_request_read(1, 1, "", 0), "x", 0.0)
    (m, _), = b.recv(0.1)
    assert m.param_id == PARAMS[0].name and m.param_index == 0
    # Addressed to another system: ignored.
    svc.handle(ml.param_set(7, 1, "SMC_K_X", 0.5), "x", 0.0)
    assert reg.get("SMC_K_X") != 0.5 and svc.ignored_other_target == 1


# --- the vehicle's one STATUSTEXT sender (fc.vehicle.vehicle, the process's wiring) --------

class RecordingLog(NoLog):
    """The on-board log, keeping what the vehicle writes to it."""

    def __init__(self):
        self.msgs = []

    def write(self, msg, t_us=None):
        self.msgs.append(msg)


def _texts(msgs):
    return [(m.severity, m.id, m.chunk_seq, str(m.text).rstrip("\x00")) for m in msgs
            if m.get_type() == "STATUSTEXT"]


def test_parameter_mission_and_command_refusals_reach_every_link_and_the_onboard_log():
    fc, gcs = ml.MemoryLink.pair(1, 1, 255, 190)
    log = RecordingLog()
    v = build_vehicle(ParamRegistry(None), MissionStore(None), Home(), 1, fc, log=log)
    gcs.send(ml.param_set(1, 1, "SMC_K_Z", -5.0))  # out of range
    gcs.send(ml.param_set(1, 1, "NO_SUCH_PARAM", 1.0))
    gcs.send(ml.mission_count(1, 1, 5000))  # more items than the FC keeps
    gcs.send(ml.message("COMMAND_LONG", target_system=1, target_component=1, command=400,
                        confirmation=0, param1=1.0, param2=0.0, param3=0.0, param4=0.0,
                        param5=0.0, param6=0.0, param7=0.0))  # arm: no plant state
    for msg, addr in fc.recv(0.0):
        v.on_gcs(msg, addr, 1.0)
    sent = _texts(m for m, _ in gcs.recv(0.0))
    logged = _texts(log.msgs)
    assert logged == sent  # the same messages, chunk ids and all, to the links and the log
    said = " | ".join(t for *_, t in sent)
    for why in ("SMC_K_Z", "NO_SUCH_PARAM", "5000 items refused", "Preflight Fail"):
        assert why in said, (why, said)
    ids = sorted({s[1] for s in sent if s[1]})  # texts over 50 characters go in chunks
    assert ids and ids == list(range(1, len(ids) + 1))  # numbered by one counter
    assert v.services.errors == 0
