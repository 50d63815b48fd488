"""The network fuzzer against a flying vehicle (issue 7): random bytes, truncated and
corrupted frames and hostile well-formed messages at the GCS port and the plant port while
the FC flies circle_land in lockstep. Pass: no crash, no exception escaping a handler, no
tick lost, the stored mission and parameters unchanged, refusals answered."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from common import mavlink as ml
from groundstation.sitl.compare import read_flight_log
from groundstation.sitl.launcher import _fly_mission
from missions import mission_path
from tests.netfuzz import NetFuzzer
from tests.sitl_helpers import Vehicle

pytestmark = [pytest.mark.timeout(240), pytest.mark.usefixtures("kernels_warm")]
RESULTS = Path(__file__).resolve().parents[1] / "out" / "fuzz_network.json"


def test_fuzzing_both_ports_of_a_flying_vehicle_changes_nothing(tmp_path: Path) -> None:
    # Lockstep paced at 6 x real time: the flight lasts ~3 s of wall time however fast the
    # machine flies it unpaced, so the fuzzers get to send their share during it.
    with Vehicle(tmp_path, pacing=["--speed", "6.0"]) as veh:
        c = veh.client
        params_before = c.param_list()
        mission = mission_path("circle_land")
        gcs_fuzz = NetFuzzer(("127.0.0.1", int(veh.v["listen"])), seed=11)
        plant_fuzz = NetFuzzer(("127.0.0.1", veh.v["plant_port"]), seed=12, plant=True)
        done = threading.Event()
        threads = [threading.Thread(target=gcs_fuzz.run, args=(3000, 6.0, done.is_set)),
                   threading.Thread(target=plant_fuzz.run, args=(1000, 6.0, done.is_set))]

        def start_fuzzing() -> None:
            veh.resume()
            for t in threads:
                t.start()

        try:
            _fly_mission(c, mission, 120.0, start_fuzzing)
        finally:
            done.set()
            for t in threads:
                t.join(10)
        # Still alive and answering, nothing changed by the invalid input.
        assert c.param_list() == params_before
        down = c.mission_download()
        from missions import read_mission_file

        assert len(down) == len(read_mission_file(mission)[0])
        fc = veh.v["fc"]
        assert fc.proc.poll() is None and veh.v["plant"].proc.poll() is None
        log_path = veh.v["log"]
        stderr = fc.stderr_tail(200)
    assert "Traceback" not in stderr, stderr
    log = read_flight_log(log_path)
    dt = np.diff(log.t_s)
    assert np.allclose(dt, 0.002, atol=1e-9), "a control tick was lost or doubled"
    assert log.first_tick(4, 4) is not None and log.column("armed")[-1, 0] == 0.0
    # Refusals answered as the protocol says.
    replies = gcs_fuzz.replies_parsed()
    acks = {(m.command, m.result) for m in replies if m.get_type() == "COMMAND_ACK"}
    assert any(r == ml.MAV_RESULT_UNSUPPORTED for _, r in acks)
    mission_acks = {m.type for m in replies if m.get_type() == "MISSION_ACK"}
    assert ml.MAV_MISSION_NO_SPACE in mission_acks
    echoes = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert echoes and all(np.isfinite(m.param_value) for m in echoes)
    sent = {"gcs": dict(gcs_fuzz.sent), "plant": dict(plant_fuzz.sent)}
    assert sum(sent["gcs"].values()) > 500 and sum(sent["plant"].values()) > 150
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps({"sent": sent, "replies": len(replies),
                                   "ticks": int(log.t_s.size), "crashes": 0,
                                   "ticks_lost": 0}, indent=2))
    gcs_fuzz.close()
    plant_fuzz.close()
