"""Fault tolerance in a real signed SITL run (lockstep, real processes, real UDP, real MCAP).

One run of the paper scenario, in which

1. UAS 2's process is SIGKILLed at slot 60 and restarted (``SitlRun.restart_vehicle``): the
   GCS marks it lost, reacquires the new process, and UAS 2 still arrives;
2. the GCS is SIGKILLed at slot 200 and restarted (``SitlRun.restart_gcs``): every vehicle
   shows HOLD in HEARTBEAT within the failsafe time (watched on an unsigned --mavlink-out
   port with plain pymavlink, as a ground tool would), circles its hold point, and the new
   GCS resumes them at a slot none has flown; every UAS arrives;
3. both SIGKILLed processes leave logs readable up to about one second before the kill, and
   ``summarise_run`` works on such a cut recording and says so.
"""

from __future__ import annotations

import math
import signal
import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavcommon

from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run, read_mcap_file
from logs.summary import summarise_run
from protocol.scenario_load import load_scenario
from uas_sim.telemetry import CUSTOM_MODE_HOLD

pytestmark = pytest.mark.slow

KILL_VEHICLE_AT = 60
KILL_GCS_AT = 200
FAILSAFE_S = 1.0  # the vehicles' default


class _Listener:
    """An unsigned MAVLink listener (plain pymavlink common.xml): (wall time, message) per frame."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[float, Any]] = []
        self.stop = threading.Event()
        self.parser = mavcommon.MAVLink(None)
        self.parser.robust_parsing = True
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            now = time.monotonic()
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    self.got.append((now, m))

    def __enter__(self) -> _Listener:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


def _fly(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    scenario = load_scenario(None)
    run_dir = tmp_path_factory.mktemp("faults") / "run"
    info: dict[str, Any] = {"run_dir": run_dir, "ids": [u.id for u in scenario.uas]}
    with _Listener() as listener:
        options = RunOptions(mavlink_out=(f"udpout:127.0.0.1:{listener.port}",))
        with SitlRun(scenario, run_dir, options) as run:
            done = set()

            def progress(n: int, total: int) -> None:
                if n >= KILL_VEHICLE_AT and "vehicle" not in done:
                    done.add("vehicle")
                    info["vehicle_kill_wall_ns"] = time.time_ns()
                    info["vehicle_kill_slot"] = n
                    run.kill_vehicle(2, signal.SIGKILL)
                    run.restart_vehicle(2)
                if n >= KILL_GCS_AT and "gcs" not in done:
                    done.add("gcs")
                    info["gcs_kill_slot"] = n
                    info["gcs_kill_wall_ns"] = time.time_ns()
                    info["gcs_kill_mono"] = time.monotonic()
                    assert run.gcs is not None
                    run.gcs.send_signal(signal.SIGKILL)  # wait() sees the stream end

            status = run.wait(progress, timeout_s=120)
            info["first_gcs_status"] = status
            time.sleep(FAILSAFE_S + 1.0)  # the vehicles are on their own now
            info["restart_mono"] = time.monotonic()
            run.restart_gcs(signal.SIGKILL)
            info["status"] = run.wait(timeout_s=150)
        info["heartbeats"] = list(listener.got)
    return info


@pytest.fixture(scope="module")
def run_info(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _fly(tmp_path_factory)


def test_killed_and_restarted_vehicle_is_reacquired_and_every_uas_arrives(run_info: dict[str, Any]) -> None:
    run_dir = run_info["run_dir"]
    assert run_info["first_gcs_status"] == -signal.SIGKILL and run_info["status"] == 0
    summary = summarise_run(run_dir)
    assert summary.end_reason == "all arrived", summary.end_reason
    for u in summary.uas:
        # (no clearance claim: a vehicle circling its hold point does not dodge a mobile NFZ)
        assert u.arrived, u
    # the restarted UAS 2 flew from the slot of its first command, not from slot 0
    log = open_run(run_dir)
    truth = [r.value for r in log.messages(["/uas2/truth"])]
    assert truth[0]["slot"] > run_info["vehicle_kill_slot"]
    # the first GCS kept serving UAS 2 at its new address (lost, or skipped for the report
    # timeout, while the new process imported): the new process flew slots it commanded
    assert truth[0]["slot"] < run_info["gcs_kill_slot"] - 20
    first_gcs = [
        r.value
        for r in read_mcap_file(next((run_dir / "restarts").glob("gcs-1.mcap*")))[1]
        if r.topic == "/gcs/decision"
    ]
    served_after = [d for d in first_gcs if d["slot"] >= truth[0]["slot"]]
    assert served_after and all(2 in [u["id"] for u in d["uas"]] for d in served_after)
    # its first process's log (kept under restarts/) is readable up to ~1 s before the SIGKILL:
    # the recorder flushes at least every 0.5 s of wall time and the vehicle polls every 50 ms
    summary_1, records = read_mcap_file(next((run_dir / "restarts").glob("uas2-1.mcap*")))
    assert not summary_1.finished and records
    assert run_info["vehicle_kill_wall_ns"] - max(r.publish_time_ns for r in records) < 1.0e9


def test_killed_gcs_sends_every_vehicle_into_hold_within_the_failsafe_time(run_info: dict[str, Any]) -> None:
    kill = run_info["gcs_kill_mono"]
    beats = run_info["heartbeats"]
    for k in run_info["ids"]:
        hold = [
            t
            for t, m in beats
            if m.get_srcSystem() == k
            and t > kill
            and m.custom_mode == CUSTOM_MODE_HOLD
            and m.system_status == mavcommon.MAV_STATE_CRITICAL
        ]
        assert hold, k
        # the failsafe timer runs from the last valid command (at most one slot before the
        # kill) and the vehicle sends HEARTBEAT at once on entering hold; 0.5 s covers its 50 ms
        # poll and scheduling on a loaded 2-core machine
        assert hold[0] - kill <= FAILSAFE_S + 0.5, (k, hold[0] - kill)
        # and it left hold once the restarted GCS commanded it again
        back = [t for t, m in beats if m.get_srcSystem() == k and t > hold[0] and m.custom_mode != CUSTOM_MODE_HOLD]
        assert back and back[0] > run_info["restart_mono"], k


def test_vehicles_circle_their_hold_point_and_the_new_gcs_resumes_them(run_info: dict[str, Any]) -> None:
    run_dir = run_info["run_dir"]
    log = open_run(run_dir)
    resume = [r.value for r in log.messages(["/gcs/resume"])]
    assert len(resume) == 1
    start = resume[0]["start_slot"]
    assert start > run_info["gcs_kill_slot"]
    scenario = load_scenario(None)
    for k in run_info["ids"]:
        counters = [r.value for r in log.messages([f"/uas{k}/counters"])][-1]
        assert counters["failsafe_events"] >= 1 and counters["failsafe_resumes"] >= 1, counters
        assert counters["hold_slots"] >= 10  # >= 1 s of hold at 10 slots/s while the GCS restarted
        events = [r.value for r in log.messages([f"/uas{k}/failsafe"])]
        centre = np.array(events[-1]["centre_m"])
        truth = {r.value["slot"]: r.value for r in log.messages([f"/uas{k}/truth"])}
        held = [truth[s] for s in range(events[-1]["slot"] + 20, start) if s in truth]  # after 2 s of braking
        assert len(held) >= 5
        dist = np.array([math.hypot(r["x_m"] - centre[0], r["y_m"] - centre[1]) for r in held])
        # a loiter: stays within a few radii of the point (wind 1.8 m/s drifts the circle)
        assert dist.max() < 60.0, (k, dist.max())
        speeds = np.array([r["v_mps"] for r in held])
        assert speeds.max() < scenario.stream.cruise_speed_mps  # braked from cruise
        # every UAS was commanded again by the new GCS
        decisions = [r.value for r in log.messages(["/gcs/decision"]) if r.value["slot"] >= start]
        assert any(k in [u["id"] for u in d["uas"]] for d in decisions), k


def test_sigkilled_gcs_log_is_readable_to_a_second_before_the_kill_and_summarises(run_info: dict[str, Any]) -> None:
    restarts = run_info["run_dir"] / "restarts"
    path = next(restarts.glob("gcs-1.mcap*"))
    assert path.name.endswith(".partial")
    summary, records = read_mcap_file(path)
    assert not summary.finished and records
    assert run_info["gcs_kill_wall_ns"] - max(r.publish_time_ns for r in records) < 1.0e9
    decisions = [r.value["slot"] for r in records if r.topic == "/gcs/decision"]
    assert decisions == list(range(len(decisions))) and decisions[-1] >= run_info["gcs_kill_slot"] - 15
    cut = summarise_run(restarts)  # the cut files alone: a run cut short, and it says so
    assert not cut.finished and cut.end_reason == "cut short (no GCS summary)"
