"""Telemetry as a new user meets it (issue 15): `quad-sitl up` with no telemetry options
hosts the Zenoh hub on tcp/127.0.0.1:7447, `quad-gcs watch --plain` with no options sees the
vehicle within 5 s (its lines parsed), a plain zenoh-python subscriber (no project code,
tests/process/plain_zenoh_subscriber.py) hears ``uav/1/telem/attitude`` and
``uav/1/telem/position`` and decodes them by the README's schema, three vehicles share the
one hub told apart by sysid, and a hub port already taken is refused with a clear error.

These need tcp/127.0.0.1:7447 free (the Zenoh convention's port, the default); a test finds
it taken says so rather than failing on something else."""

from __future__ import annotations

import json
import re
import socket
import time
from pathlib import Path

import pytest

from common import mavlink as ml
from groundstation.sitl import runner
from groundstation.telemetry.watch import parse_plain_line
from tests.process.test_mavsdk import free_port
from tests.sitl_helpers import quad_gcs

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm"),
              pytest.mark.fixed_ports(7447)]
HUB = ("127.0.0.1", 7447)
PLAIN = Path(__file__).with_name("plain_zenoh_subscriber.py")


def hub_port_free() -> None:
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind(HUB)
    except OSError as exc:
        pytest.fail(f"tcp/127.0.0.1:7447 is in use by another process ({exc}): these tests "
                    "need the default hub port free")
    finally:
        s.close()


def up(tmp: Path, *args: str) -> tuple[runner.Child, str]:
    """`quad-sitl up` with only its MAVLink ports moved off 14550/14540 (other tests may
    listen there) and a state dir; what it printed to its "SITL up" line."""
    hub_port_free()
    proc = runner.spawn("quad-sitl-up", [
        "groundstation.sitl.launcher", "up", "--gcs-target", f"127.0.0.1:{free_port()}",
        "--api-base", str(free_port()), "--state-dir", str(tmp), *args], merge_stderr=True)
    try:
        proc.wait_line("SITL up", 120)
    except BaseException:
        proc.stop(30.0)
        raise
    return proc, "".join(line + "\n" for line in proc.lines())


def listen_port(text: str, sysid: int) -> int:
    m = re.search(rf"vehicle {sysid}: sysid {sysid};.*listens on udpout:127\.0\.0\.1:(\d+)",
                  text)
    assert m is not None, text
    return int(m.group(1))


READY_S = 30.0  # `up` flies the EKF: an ARM before its alignment is refused (Preflight Fail)


def take_off(listen: int, sysid: int, alt_m: float = 2.0) -> None:
    """Arm as a user's script does (again after "Preflight Fail" until ready), take off."""
    conn = ("--connect", f"udpout:127.0.0.1:{listen}", "--sysid", str(sysid))
    deadline = time.monotonic() + READY_S
    while (r := quad_gcs(*conn, "arm")).returncode != 0 and time.monotonic() < deadline:
        assert r.returncode == 1, r.stdout + r.stderr  # refused (not yet ready), not lost
        time.sleep(0.5)
    assert r.returncode == 0, r.stdout + r.stderr
    r = quad_gcs(*conn, "takeoff", str(alt_m))
    assert r.returncode == 0, r.stdout + r.stderr


def plain_samples(child: runner.Child) -> list[dict]:
    return [json.loads(ln) for ln in child.lines() if ln.startswith("{")]


def watch_fields(child: runner.Child) -> list[dict]:
    return [parse_plain_line(ln) for ln in child.lines() if ln.startswith("status ")]


def test_up_with_no_options_reaches_watch_and_a_plain_zenoh_subscriber(tmp_path: Path) -> None:
    proc, text = up(tmp_path)
    watch = plain = None
    try:
        assert "telemetry hub: Zenoh router on tcp/127.0.0.1:7447" in text, text
        assert "zenoh via the hub tcp/127.0.0.1:7447" in text, text
        # quad-gcs watch --plain, no options: vehicle 1 within 5 s.
        t0 = time.monotonic()
        watch = runner.spawn("watch", ["groundstation.gcs.cli", "watch", "--plain"])
        watch.wait_line("vehicle 1 up", 20)
        line, t_seen = watch.wait_line("status vehicle=1 link=up", 20)
        assert t_seen - t0 < 5.0, t_seen - t0  # from the watch process's start
        f = parse_plain_line(line)
        assert f["vehicle"] == (1.0,) and len(f["pos_enu_m"]) == 3 and f["armed"] == "no"
        # A plain zenoh-python subscriber on the hub: attitude and position by the schema.
        # The two streams it reads (the 500 Hz tick stream too would print 500 lines a
        # second, which a loaded machine's reader falls behind).
        plain = runner.spawn("plain", ["tcp/127.0.0.1:7447",
                                       "uav/1/telem/attitude,uav/1/telem/position", "60"],
                             script=PLAIN)
        plain.wait_line("READY", 20)
        take_off(listen_port(text, 1), 1)
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            pos = [s for s in plain_samples(plain) if s["key"] == "uav/1/telem/position"]
            if pos and pos[-1]["z_m"] > 1.5:
                break
            time.sleep(0.2)
        got = plain_samples(plain)
        att = [s for s in got if s["key"] == "uav/1/telem/attitude"]
        pos = [s for s in got if s["key"] == "uav/1/telem/position"]
        assert att and pos, got[:5]
        assert {s["encoding"] for s in att} == {"application/msgpack;Attitude/1"}
        assert {s["encoding"] for s in pos} == {"application/msgpack;Position/1"}
        assert pos[-1]["z_m"] > 1.5, pos[-1]  # ENU up: the take-off, decoded by the schema
        ticks = [s["tick"] for s in att]
        assert ticks == sorted(ticks) and all(t % 10 == 0 for t in ticks), ticks[:20]
        # Sim time 2 ms a tick (500 Hz): the fields where the schema puts them.
        assert all(b["t_us"] - a["t_us"] == 2000 * (b["tick"] - a["tick"])
                   for a, b in zip(att, att[1:], strict=False)), att[:3]
        # watch agrees: the vehicle up there, armed, the z it shows parsed as a number.
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            last = [w for w in watch_fields(watch) if w["vehicle"] == (1.0,)][-1]
            if last["armed"] == "yes" and last["pos_enu_m"][2] > 1.5:
                break
            time.sleep(0.2)
        else:
            raise AssertionError(f"watch never showed vehicle 1 armed above 1.5 m: {last}")
    finally:
        for c in (plain, watch):
            if c is not None:
                c.stop(10.0)
        proc.stop(30.0)
    assert proc.returncode == 0, proc.tail(30)


def test_three_vehicles_on_one_hub_are_told_apart(tmp_path: Path) -> None:
    proc, text = up(tmp_path, "--vehicles", "3")
    watch = plain = None
    try:
        assert text.count("zenoh via the hub tcp/127.0.0.1:7447") == 3, text
        watch = runner.spawn("watch", ["groundstation.gcs.cli", "watch", "--plain"])
        plain = runner.spawn("plain", ["tcp/127.0.0.1:7447",
                                       "uav/*/telem/position", "60"], script=PLAIN)
        plain.wait_line("READY", 20)
        for i in (1, 2, 3):
            watch.wait_line(f"vehicle {i} up", 20)
        take_off(listen_port(text, 2), 2, 2.5)  # only vehicle 2 flies
        deadline = time.monotonic() + 40
        high: dict[int, float] = {}
        while time.monotonic() < deadline:
            for s in plain_samples(plain):
                sysid = int(s["key"].split("/")[1])
                high[sysid] = max(high.get(sysid, -1.0), s["z_m"])
            if high.get(2, 0.0) > 2.0 and {1, 3} <= high.keys():
                break
            time.sleep(0.2)
        assert set(high) == {1, 2, 3}, high
        assert high[2] > 2.0 and high[1] < 0.05 and high[3] < 0.05, high
        seen = {w["vehicle"][0]: w for w in watch_fields(watch)}
        assert set(seen) == {1.0, 2.0, 3.0}, seen.keys()
        assert seen[2.0]["armed"] == "yes" and seen[1.0]["armed"] == "no"
    finally:
        for c in (plain, watch):
            if c is not None:
                c.stop(10.0)
        proc.stop(30.0)
    assert proc.returncode == 0, proc.tail(30)


def test_a_taken_hub_port_is_refused_with_a_clear_error(tmp_path: Path) -> None:
    hub_port_free()
    holder = socket.socket()
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # past a TIME_WAIT
    holder.bind(HUB)
    holder.listen()
    try:
        r = runner.run(["groundstation.sitl.launcher", "up", "--state-dir", str(tmp_path),
                        "--gcs-target", f"127.0.0.1:{free_port()}"], 60)
    finally:
        holder.close()
    out = r.stdout + r.stderr
    assert r.returncode == 2, out
    assert "telemetry hub tcp/127.0.0.1:7447 is taken" in out and "--telemetry off" in out, out
    assert "vehicle 1:" not in out  # nothing was started
    assert not list(tmp_path.glob("vehicle*/fc1.stderr"))


def test_zenoh_listen_beside_the_hub_is_where_a_plain_subscriber_hears(tmp_path: Path) -> None:
    """Issue 24: `up --zenoh-listen EP` with the hub on used to start, say nothing about EP
    and leave nothing listening there (a plain subscriber on it heard 0 samples). Now the
    hub listens there too, the vehicle line says so, and a plain subscriber on EP hears the
    vehicle. (Hub and EP on free ports, so 7447 need not be free.)"""
    hub, extra = f"tcp/127.0.0.1:{ml.free_tcp_port()}", f"tcp/127.0.0.1:{ml.free_tcp_port()}"
    proc = runner.spawn("quad-sitl-up", [
        "groundstation.sitl.launcher", "up", "--gcs-target", f"127.0.0.1:{free_port()}",
        "--api-base", str(free_port()), "--state-dir", str(tmp_path), "--zenoh-hub", hub,
        "--zenoh-listen", extra], merge_stderr=True)
    plain = None
    try:
        proc.wait_line("SITL up", 120)
        text = "".join(line + "\n" for line in proc.lines())
        assert f"telemetry hub: Zenoh router on {hub},{extra}" in text, text
        assert f"which also listens on {extra}" in text, text
        plain = runner.spawn("plain", [extra, "uav/1/telem/attitude,uav/1/telem/position", "5"],
                             script=PLAIN)
        plain.wait_line("READY", 20)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and plain.proc.poll() is None:
            time.sleep(0.2)
        got = plain_samples(plain)
        print(f"\nplain subscriber on {extra} (beside the hub {hub}): {len(got)} samples in 5 s")
        assert any(s["key"] == "uav/1/telem/position" for s in got), got[:5]
        assert len(got) > 100
    finally:
        if plain is not None:
            plain.stop(10.0)
        proc.stop(30.0)
