"""Telemetry pieces without the SITL processes (issue 6): schemas and their versioned
encodings, keys, settings that are refused, the FC observer's queue (a stuck publisher
thread never slows ``on_tick``, drops are counted), decimation and the queryables over a
real Zenoh session pair on 127.0.0.1 in this process."""

from __future__ import annotations

import argparse
import threading
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from common import telemetry as tm
from common.telemetry import fc_options
from fc import telemetry as fct
from fc.core.control import C_B, C_D, N_CONFIG, N_OUT, N_REF
from tests.telemetry_helpers import free_endpoint

pytestmark = pytest.mark.timeout(60)
MATCH_WAIT_S = 10.0  # a deadline: a new subscription reaches the publisher in well under 1 s
# The FC's ticks come at its control rate, not in one burst: 100 ticks put at once (621
# samples in the streams layout) once met a full zenoh transmit queue on a loaded CI host,
# which drops (CongestionControl.DROP, counted nowhere) and lost 6 of 100 attitude samples.
TICK_PERIOD_S = 1 / 500


def wait_matched(obs: fct.ZenohTelemetry) -> None:
    """Until every publisher of the FC's telemetry has the test's subscriber (zenoh's
    matching status): a fixed 0.3 s once lost the first 16 of 100 ticks under load."""
    deadline = time.monotonic() + MATCH_WAIT_S
    while not obs.pub.all_matched():
        assert time.monotonic() < deadline, "the subscription never reached the publisher"
        time.sleep(0.01)


def tick_at_the_control_rate(proc: FakeProc, obs: fct.ZenohTelemetry, n: int) -> None:
    start = time.monotonic()
    for i in range(n):
        proc.tick()
        obs.on_tick(proc)
        time.sleep(max(0.0, start + (i + 1) * TICK_PERIOD_S - time.monotonic()))


def test_every_schema_round_trips_positionally_with_its_version_in_the_encoding() -> None:
    for name, stream in tm.STREAMS.items():
        if stream.schema is None:
            assert stream.encoding == tm.MAVLINK_ENCODING
            continue
        assert stream.encoding == f"application/msgpack;{stream.schema.__name__}/1"
        types = tm.schema_types(name)
        values = [{int: 7, float: 0.5, bool: True, str: "hi"}[t] for _, t in types]
        decoded = tm.decode(name, tm.encode(values))
        assert [getattr(decoded, f) for f, _ in types] == values
    assert tm.key(3, "telem/attitude") == "uav/3/telem/attitude"
    assert tm.parse_key("uav/12/ctrl/smc/error") == (12, "ctrl/smc/error")
    assert tm.parse_key("other/1/x") is None


def test_decimation_option_is_parsed_and_checked() -> None:
    d = tm.parse_decimation("all=2,rotor_cmd=5,mode=0")
    assert d["attitude"] == 2 and d["rotor_cmd"] == 5 and d["mode"] == 0
    for bad in ("attitude", "attitude=x", "nosuch=1", "mavlink_out=2"):
        with pytest.raises(tm.TelemetryConfigError):
            tm.parse_decimation(bad)


def test_settings_refuse_wildcard_listen_and_keep_multicast_off() -> None:
    with pytest.raises(tm.TelemetryConfigError, match="unspecified address"):
        tm.ZenohSettings(listen=("tcp/0.0.0.0:7447",))
    with pytest.raises(tm.TelemetryConfigError, match="unspecified address"):
        tm.ZenohSettings(listen=("tcp/[::]:7447",))
    with pytest.raises(tm.TelemetryConfigError, match="PROTO/HOST:PORT"):
        tm.ZenohSettings(connect=("127.0.0.1:7447",))
    with pytest.raises(tm.TelemetryConfigError, match="router"):
        tm.ZenohSettings(mode="client", connect=())
    cfg = tm.ZenohSettings(lease_ms=800).config_json()
    assert cfg["scouting"]["multicast"]["enabled"] is False
    assert cfg["transport"]["link"]["tx"]["lease"] == 800
    assert tm.ZenohSettings(mode="client").config_json()["listen"]["endpoints"] == []


ROUTER_LATE_S = 1.0


def test_a_client_opened_before_its_router_listens_waits_for_it() -> None:
    """`quad-sitl up` starts the hub and the FCs side by side: a client FC ready first opens
    its session once the router listens (zenoh's own default gives a client one try)."""
    hub = free_endpoint()
    router: list[Any] = []
    late = threading.Timer(ROUTER_LATE_S, lambda: router.append(tm.open_session(
        tm.ZenohSettings(mode="router", connect=(), listen=(hub,)))))
    late.start()
    t0 = time.monotonic()
    try:
        client = tm.open_session(tm.ZenohSettings(mode="client", connect=(hub,), listen=()))
        waited_s = time.monotonic() - t0
        assert list(client.info.routers_zid()), "the client has no router"
        tm.close_session(client)
    finally:
        late.join(10.0)
        for r in router:
            tm.close_session(r)
    assert ROUTER_LATE_S * 0.9 < waited_s < tm.CLIENT_CONNECT_TIMEOUT_MS / 1000


class FakeProc:
    """What the observer reads of fc.process.FcProcess."""

    def __init__(self) -> None:
        cfg = np.zeros(N_CONFIG)
        cfg[C_B], cfg[C_D] = 2.98e-6, 1.14e-7
        self.sysid = 7
        self.ticks = 0
        self.state_t_us = 0
        self.flight = SimpleNamespace(armed=True, mode=(4, 4), x=np.arange(12.0),
                                      ref=np.arange(N_REF) * 0.5, out=np.linspace(0, 1, N_OUT),
                                      cfg=cfg)
        self.services = SimpleNamespace(mission=SimpleNamespace(current_seq=0))
        self.store = SimpleNamespace(get=lambda: [1, 2, 3])
        self.registry = SimpleNamespace(values=lambda: {"SMC_K_Z": 1.5, "CTRL_RATE_HZ": 500.0})

    def tick(self) -> None:
        self.ticks += 1
        self.state_t_us += 2000


def fc_args(listen: str, *extra: str) -> argparse.Namespace:
    ap = argparse.ArgumentParser()
    fc_options.add_arguments(ap)
    return ap.parse_args(["--telemetry", "zenoh", "--zenoh-listen", listen,
                          "--zenoh-connect", "none", *extra])


def test_on_tick_stays_fast_and_counts_drops_when_the_publisher_is_stuck() -> None:
    proc = FakeProc()
    obs = fct.ZenohTelemetry(fc_args("none", "--telem-queue", "100"), proc)
    release = threading.Event()
    real_put = obs.pub.put

    def stuck_put(stream: str, payload: bytes) -> None:
        release.wait(10.0)
        real_put(stream, payload)

    obs.pub.put = stuck_put  # type: ignore[method-assign]
    try:
        took = []
        for _ in range(5000):
            proc.tick()
            t0 = time.perf_counter()
            obs.on_tick(proc)
            obs.on_mavlink_out(b"\xfd" * 20)
            took.append(time.perf_counter() - t0)
        # The queue holds 100 items; the thread holds one in hand: the rest were dropped.
        assert obs.drops["tick"] + obs.drops["frame"] >= 2 * 5000 - 102
        # Typically a few microseconds; a call that waited for the stuck put would take 10 s.
        # Allowed: the descheduling of a loaded 2-core VM (10 of 5000 calls over 1 ms and
        # one of 5.4 ms were seen), so the 99th percentile and the slowest, not the tail.
        took.sort()
        assert took[len(took) * 99 // 100] < 0.001 and took[-1] < 1.0, took[-10:]
    finally:
        release.set()
        obs.close()


@pytest.mark.parametrize("layout", ["tick", "streams"])
def test_decimated_streams_and_queryables_over_a_real_session(layout: str) -> None:
    """The same samples reach a subscriber in either layout (one tick sample split back
    into its streams, or one sample per stream on its own key)."""
    ep = free_endpoint()
    proc = FakeProc()
    obs = fct.ZenohTelemetry(fc_args(ep, "--telem-decimate", "all=1,rotor_cmd=5,mode=0",
                                     "--telem-layout", layout), proc)
    got: list[tm.Received] = []
    alive: list[tuple[int, bool]] = []
    try:
        with tm.TelemetrySubscriber(tm.ZenohSettings(connect=(ep,), listen=()), 7, got.append,
                                    lambda s, up: alive.append((s, up))) as sub:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not alive:
                time.sleep(0.02)
            assert alive == [(7, True)]
            wait_matched(obs)
            tick_at_the_control_rate(proc, obs, 100)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and sub.counters.per_stream.get("attitude", 0) < 100:
                time.sleep(0.02)
            counts = sub.counters.per_stream
            status = sub.query(7, "status")[7]
            gains = sub.query(7, "gains")[7]
    finally:
        obs.close()
    att = [r.value for r in got if r.stream == "attitude"]
    missing = sorted(set(range(1, 101)) - {a.tick for a in att})
    assert [a.tick for a in att] == list(range(1, 101)), f"attitude ticks lost: {missing}"
    assert counts["attitude"] == 100 and counts["rotor_cmd"] == 20 and "mode" not in counts
    assert (att[0].phi_rad, att[0].dphi_radps) == (0.0, 6.0)  # x[0], x[6]
    rotor = [r.value for r in got if r.stream == "rotor_cmd"]
    assert [r.tick for r in rotor] == list(range(5, 101, 5))
    prog = [r.value for r in got if r.stream == "mission_progress"]
    assert prog and (prog[-1].current_seq, prog[-1].count) == (0, 3)
    assert status["sysid"] == 7 and status["tick"] == 100 and status["decimation"]["mode"] == 0
    assert status["layout"] == layout
    assert status["tick_seq"] == (100 if layout == "tick" else 0)
    assert (status["published"]["tick"] > 0) == (layout == "tick")
    assert (status["published"]["attitude"] > 0) == (layout == "streams")
    assert gains == {"SMC_K_Z": 1.5, "CTRL_RATE_HZ": 500.0}


def test_a_late_joiner_gets_the_last_mission_progress() -> None:
    ep = free_endpoint()
    proc = FakeProc()
    obs = fct.ZenohTelemetry(fc_args(ep), proc)
    got: list[Any] = []
    try:
        proc.services.mission.current_seq = 2
        proc.tick()
        obs.on_tick(proc)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and obs.progress is None:
            time.sleep(0.01)
        with tm.TelemetrySubscriber(tm.ZenohSettings(connect=(ep,), listen=()), None,
                                    got.append, streams=["mission_progress"]):
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not got:
                time.sleep(0.02)
    finally:
        obs.close()
    assert got and got[0].sysid == 7 and got[0].value.current_seq == 2


def test_a_gap_in_the_tick_seq_is_counted_lost_and_the_report_sees_it() -> None:
    ep = free_endpoint()
    proc = FakeProc()
    obs = fct.ZenohTelemetry(fc_args(ep), proc)
    ticks: list[tm.Tick] = []
    try:
        with tm.TelemetrySubscriber(tm.ZenohSettings(connect=(ep,), listen=()), 7,
                                    lambda r: None,
                                    on_tick=lambda s, t, ns: ticks.append(t)) as sub:
            wait_matched(obs)
            for i in range(20):
                if i == 10:
                    deadline = time.monotonic() + 10
                    while time.monotonic() < deadline and len(ticks) < 10:
                        time.sleep(0.01)  # the first ten are out (the publisher's thread)
                    obs.seq += 3  # as if three tick samples had been dropped on the way
                proc.tick()
                obs.on_tick(proc)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and len(ticks) < 20:
                time.sleep(0.02)
            counters = sub.counters
    finally:
        obs.close()
    assert [t.tick for t in ticks] == list(range(1, 21)), [t.seq for t in ticks]
    assert [t.seq for t in ticks][9:11] == [10, 14], [t.seq for t in ticks]
    assert counters.lost == 3 and counters.lost_per_vehicle == {7: 3}
    parts = tm.split_tick(ticks[0])
    assert set(parts) == set(tm.TICK_STREAMS) and parts["attitude"].dphi_radps == 6.0
    # The report's count from a recording's seq column: two FC runs (the second restarted
    # at 1), rows of a tick repeated per stream and written stream by stream.
    import pandas as pd

    from groundstation.telemetry.report import seq_lost

    seq = [1, 2, 4, 5] * 2 + [1, 2, 3] * 2
    recv = [10, 20, 30, 40] * 2 + [50, 60, 70] * 2
    df = pd.DataFrame({"sysid": 1, "seq": seq, "recv_ns": recv})
    assert seq_lost(df, 1) == {"received": 7, "lost": 1}


def test_layout_both_by_default_per_stream_keys_decimated_and_not_handed_out_twice() -> None:
    """The FC's default layout (issue 15): the tick sample every tick, the docs/architecture.md
    section 10 per-stream keys one tick in --telem-stream-decimate for plain clients; our subscriber
    hands each stream out once (the per-stream copies skipped, counted)."""
    ep = free_endpoint()
    proc = FakeProc()
    a = fc_args(ep)
    assert a.telem_layout == "both" and a.telem_stream_decimate == 10
    obs = fct.ZenohTelemetry(a, proc)
    got: list[tm.Received] = []
    try:
        with tm.TelemetrySubscriber(tm.ZenohSettings(connect=(ep,), listen=()), 7,
                                    got.append) as sub:
            wait_matched(obs)
            tick_at_the_control_rate(proc, obs, 100)
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and (
                    sub.counters.per_stream.get("attitude", 0) < 100 or sub.counters.copies < 80):
                time.sleep(0.02)
            counts, copies = dict(sub.counters.per_stream), sub.counters.copies
            status = sub.query(7, "status")[7]
    finally:
        obs.close()
    assert counts["attitude"] == 100 and counts["rotor_cmd"] == 100, counts
    assert copies == 8 * 10  # eight per-tick streams on their own keys, ticks 10, 20, ...
    assert [r.value.tick for r in got if r.stream == "attitude"] == list(range(1, 101))
    assert status["published"]["tick"] == 100 and status["published"]["attitude"] == 10
    assert status["layout"] == "both" and status["stream_decimate"] == 10
