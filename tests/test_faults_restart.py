"""Fault tolerance in a real signed SITL run (lockstep, real processes, real UDP, real MCAP).

One run of the paper scenario, in which

1. UAS 2's process is SIGKILLed at slot 60 and restarted (``SitlRun.restart_vehicle``): the
   GCS marks it lost, reacquires the new process, and UAS 2 still arrives;
2. the GCS is SIGKILLed at slot 200 (or later, once the new UAS 2 flies) and restarted (``SitlRun.restart_gcs``): after the
   failsafe time every vehicle shows HOLD in HEARTBEAT at once (watched on an unsigned
   --mavlink-out port with plain pymavlink, as a ground tool would), flies the hold law
   around its hold point, and the new GCS resumes them at a slot none has flown; every
   UAS arrives;
3. both SIGKILLed processes leave logs that miss at most one flush interval, and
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
from flight_records import first_seen_ns, lost_to_a_kill_s
from pymavlink.dialects.v20 import common as mavcommon
from waits import scaled_s, wait_until

from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run, read_mcap_file
from logs.summary import summarise_run
from protocol.scenario_load import load_scenario
from uas_sim.telemetry import CUSTOM_MODE_HOLD
from uas_sim.vehicle import HoldSettings, hold_input

pytestmark = pytest.mark.slow

KILL_VEHICLE_AT = 60
KILL_GCS_AT = 200
FAILSAFE_S = 1.0  # the vehicles' default


#: the vehicles fly this much simulated time in hold before the GCS is restarted
HOLD_BEFORE_RESTART_S = 2.5
_POSITIONS = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")


class _Listener:
    """An unsigned MAVLink listener (plain pymavlink common.xml): (wall time, message) per
    HEARTBEAT and position frame, in arrival order (one sender's datagrams keep their order on
    loopback)."""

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
                if m.get_type() in ("HEARTBEAT", *_POSITIONS):
                    self.got.append((now, m))

    def __enter__(self) -> _Listener:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


def _is_hold(m: Any) -> bool:
    return (
        m.get_type() == "HEARTBEAT"
        and m.custom_mode == CUSTOM_MODE_HOLD
        and m.system_status == mavcommon.MAV_STATE_CRITICAL
    )


def _hold_flown_s(got: list[tuple[float, Any]], k: int, after: float) -> float:
    """Simulated time UAS ``k`` has flown since its first HOLD heartbeat after wall time ``after``."""
    mine = [m for t, m in list(got) if t > after and m.get_srcSystem() == k]
    first = next((i for i, m in enumerate(mine) if _is_hold(m)), None)
    if first is None:
        return -1.0
    boot_ms = [m.time_boot_ms for m in mine[first:] if m.get_type() in _POSITIONS]
    return (boot_ms[-1] - boot_ms[0]) * 1e-3 if boot_ms else 0.0


def _flown_since(got: list[tuple[float, Any]], k: int, after: float) -> bool:
    """Whether UAS ``k`` sent, after wall time ``after``, a position of a flown slot (time > 0)."""
    return any(t > after and m.get_srcSystem() == k and getattr(m, "time_boot_ms", 0) > 0 for t, m in list(got))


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
                    info["vehicle_kill_slot"] = n
                    run.kill_vehicle(2, signal.SIGKILL)
                    run.restart_vehicle(2)
                    info["vehicle_restart_mono"] = time.monotonic()
                # the GCS dies once the new UAS 2 process flies (its telemetry shows a flown slot):
                # on a loaded machine its imports take seconds, while the others fly on
                if (
                    n >= KILL_GCS_AT
                    and "gcs" not in done
                    and _flown_since(listener.got, 2, info["vehicle_restart_mono"])
                ):
                    done.add("gcs")
                    info["gcs_kill_slot"] = n
                    info["gcs_kill_mono"] = time.monotonic()
                    assert run.gcs is not None
                    run.gcs.send_signal(signal.SIGKILL)  # wait() sees the stream end

            status = run.wait(progress, timeout_s=scaled_s(120))
            info["first_gcs_status"] = status
            # the vehicles are on their own now: let each fly HOLD_BEFORE_RESTART_S of hold (its
            # slots on its own clock), seen on its telemetry; the bound only stops a hung run
            wait_until(
                lambda: all(
                    _hold_flown_s(listener.got, k, info["gcs_kill_mono"]) >= HOLD_BEFORE_RESTART_S for k in info["ids"]
                ),
                60.0,
                "every vehicle to fly its hold",
            )
            info["restart_mono"] = time.monotonic()
            run.restart_gcs(signal.SIGKILL)
            info["status"] = run.wait(timeout_s=scaled_s(150))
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
    assert truth[0]["slot"] < run_info["gcs_kill_slot"]
    first_gcs_records = read_mcap_file(next((run_dir / "restarts").glob("gcs-1.mcap*")))[1]
    first_gcs = [r.value for r in first_gcs_records if r.topic == "/gcs/decision"]
    served_after = [d for d in first_gcs if d["slot"] >= truth[0]["slot"]]
    assert served_after and all(2 in [u["id"] for u in d["uas"]] for d in served_after)
    # its first process's log (kept under restarts/) misses at most the last flush interval
    # (0.5 s of wall time) as the GCS saw it answer (lost_to_a_kill_s: orderings, not speed)
    summary_1, records = read_mcap_file(next((run_dir / "restarts").glob("uas2-1.mcap*")))
    assert not summary_1.finished and records
    flown = [r.value["slot"] for r in records if r.topic == "/uas2/link"]
    assert flown == list(range(len(flown)))
    rx = [r for r in first_gcs_records if r.topic == "/gcs/mavlink/rx/uas2"]
    seen = {n: t for n, t in first_seen_ns(rx, "LAWN_LINK_REPORT").items() if n < truth[0]["slot"]}
    assert lost_to_a_kill_s(flown[-1], seen) <= 0.0, (flown[-1], max(seen))


def _resume_slot(log: Any) -> int:
    resume = [r.value for r in log.messages(["/gcs/resume"])]
    assert len(resume) == 1
    return int(resume[0]["start_slot"])


def _kill_hold(log: Any, k: int, start: int) -> dict[str, Any]:
    """UAS ``k``'s failsafe event of the GCS kill: its last one before the new GCS's first slot.

    (Not simply its last: a vehicle the GCS no longer commands, arrived or after the run, enters
    hold too once the GCS's heartbeats are more than failsafe_s apart, as on a loaded machine.)
    """
    events = [r.value for r in log.messages([f"/uas{k}/failsafe"]) if r.value["slot"] < start]
    assert events, k
    return events[-1]


def test_killed_gcs_sends_every_vehicle_into_hold_after_the_failsafe_time(run_info: dict[str, Any]) -> None:
    kill = run_info["gcs_kill_mono"]
    beats = run_info["heartbeats"]
    log = open_run(run_info["run_dir"])
    start = _resume_slot(log)
    for k in run_info["ids"]:
        event = _kill_hold(log, k, start)
        # it waited the whole failsafe time on its own clock, and held from the slot after its
        # last command: it flew no slot of its own before
        assert event["silence_s"] > FAILSAFE_S, event
        commanded = [r.value["slot"] for r in log.messages([f"/uas{k}/link"]) if r.value["slot"] < event["slot"]]
        assert event["slot"] == max(commanded) + 1, (k, event["slot"], max(commanded))
        # HEARTBEAT shows the hold at once: it arrives before the position that ends the first
        # slot flown in hold (time_boot_ms is simulated time, slot n's start at n * 100 ms)
        mine = [m for t, m in beats if m.get_srcSystem() == k and t > kill]
        hold = next(i for i, m in enumerate(mine) if _is_hold(m))
        first_flown = next(
            i for i, m in enumerate(mine) if m.get_type() in _POSITIONS and m.time_boot_ms >= (event["slot"] + 1) * 100
        )
        assert hold < first_flown, k
        # and it left hold once the restarted GCS commanded it again
        hold_t = next(t for t, m in beats if m.get_srcSystem() == k and t > kill and _is_hold(m))
        back = [
            t
            for t, m in beats
            if m.get_srcSystem() == k
            and m.get_type() == "HEARTBEAT"
            and t > hold_t
            and m.custom_mode != CUSTOM_MODE_HOLD
        ]
        assert back and back[0] > run_info["restart_mono"], k


def test_vehicles_circle_their_hold_point_and_the_new_gcs_resumes_them(run_info: dict[str, Any]) -> None:
    run_dir = run_info["run_dir"]
    log = open_run(run_dir)
    start = _resume_slot(log)
    assert start > run_info["gcs_kill_slot"]
    scenario = load_scenario(None)
    hold = HoldSettings.for_scenario(scenario)
    for k in run_info["ids"]:
        counters = [r.value for r in log.messages([f"/uas{k}/counters"])][-1]
        assert counters["failsafe_events"] >= 1 and counters["failsafe_resumes"] >= 1, counters
        event = _kill_hold(log, k, start)
        # It flew HOLD_BEFORE_RESTART_S of hold before the restart, and the new GCS starts
        # resume_margin_s (1 s) past the freshest slot its vehicles report: 25 + 10 slots at least.
        assert start - event["slot"] >= 35, (k, event["slot"], start)
        assert counters["hold_slots"] >= start - event["slot"]
        centre = tuple(event["centre_m"])
        truth = {r.value["slot"]: r.value for r in log.messages([f"/uas{k}/truth"])}
        hold_slots = range(event["slot"], start)
        assert all(n in truth for n in hold_slots), k
        for n in hold_slots:  # every slot until the new GCS's first flown by the hold law
            r = truth[n]
            state = np.array([r["x_m"], r["y_m"], r["theta_rad"], r["v_mps"]])
            assert r["u_applied_mps2"] == hold_input(state, centre, hold).tolist(), (k, n)
        held = [truth[n] for n in range(event["slot"] + 20, start)]  # after 2 s of braking
        dist = np.array([math.hypot(r["x_m"] - centre[0], r["y_m"] - centre[1]) for r in held])
        # a loiter: stays within a few radii of the point (wind 1.8 m/s drifts the circle)
        assert dist.max() < 60.0, (k, dist.max())
        # Braked: from at most max_speed 16 m/s at the disc's 4 m/s^2 until within 4 m/s of the
        # hold speed (4.6 m/s; 1.85 s), then at gain 1/s: v(2 s) <= 4.6 + 4 exp(-0.15) = 8.0 m/s.
        # The input is held over a slot while the heading turns (<= 4 / 4.6 rad/s), leaking
        # <= 4 sin(0.087) = 0.35 m/s^2 of the turn into speed: < 0.7 m/s over 2 s.
        speeds = np.array([r["v_mps"] for r in held])
        assert speeds.max() < 8.7 < scenario.stream.cruise_speed_mps, (k, speeds.max())
        # every UAS was commanded again by the new GCS
        decisions = [r.value for r in log.messages(["/gcs/decision"]) if r.value["slot"] >= start]
        assert any(k in [u["id"] for u in d["uas"]] for d in decisions), k


def test_sigkilled_gcs_log_is_readable_to_a_second_before_the_kill_and_summarises(run_info: dict[str, Any]) -> None:
    restarts = run_info["run_dir"] / "restarts"
    path = next(restarts.glob("gcs-1.mcap*"))
    assert path.name.endswith(".partial")
    summary, records = read_mcap_file(path)
    assert not summary.finished and records
    decisions = [r.value["slot"] for r in records if r.topic == "/gcs/decision"]
    assert decisions == list(range(len(decisions)))
    # it misses at most the last flush interval (0.5 s of wall time) as each vehicle saw it
    # command (lost_to_a_kill_s: orderings of logged instants, not speed)
    log = open_run(run_info["run_dir"])
    start = _resume_slot(log)
    for k in run_info["ids"]:
        rx = log.messages([f"/uas{k}/mavlink/rx/gcs"])
        seen = {n: t for n, t in first_seen_ns(rx, "LAWN_SLOT_COMMAND", target_system=k).items() if n < start}
        assert lost_to_a_kill_s(decisions[-1], seen) <= 0.0, (k, decisions[-1], max(seen))
    cut = summarise_run(restarts)  # the cut files alone: a run cut short, and it says so
    assert not cut.finished and cut.end_reason == "cut short (no GCS summary)"
