"""``--failsafe-action hold|land|rtl`` (issue 15, deliverable 5), entered by stopping the GCS.

Real processes (``launch_sitl``, one UAS, lockstep): the GCS is frozen (SIGSTOP) at a slot a few
simulated seconds into the flight; after ``failsafe_s`` the vehicle flies its failsafe action on
its own clock. The assertions read the vehicle's own log (truth, failsafe, landed, counters).
"""

from __future__ import annotations

import math
import signal
import socket

import numpy as np
import pytest
from waits import scaled_s, wait_until

from lawn_swipt.cli.common import FAILSAFE_ACTIONS as CLI_ACTIONS
from lawn_swipt.cli.common import FENCE_TYPES as CLI_FENCES
from lawn_swipt.kit import launch_sitl
from logs.reader import open_run
from logs.records import CountersRecord, DecisionRecord, FailsafeRecord, LandedRecord, ResumeRecord, TruthRecord
from protocol.mavlink import MavCodec
from protocol.scenario_load import load_scenario
from uas_sim.failsafe import FAILSAFE_ACTIONS
from uas_sim.geofence import FENCE_TYPES
from uas_sim.vehicle import HoldSettings

STOP_SLOT = {"hold": 30, "land": 30, "rtl": 100}  # 3 s into the flight; rtl 10 s, farther from home
HOLD_SLOTS = 40  # hold: 4 s of circling are enough to see it


def test_cli_choices_match_the_vehicle() -> None:
    assert set(CLI_ACTIONS) == set(FAILSAFE_ACTIONS) and set(CLI_FENCES) == set(FENCE_TYPES)


def _armed_watch() -> tuple[socket.socket, str]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    return sock, f"udpout:127.0.0.1:{sock.getsockname()[1]}"


@pytest.mark.parametrize("action", ["hold", "land", "rtl"])
def test_failsafe_action_after_the_gcs_stops(action: str, tmp_path) -> None:
    s = load_scenario()
    hold = HoldSettings.for_scenario(s)
    sock, endpoint = _armed_watch()
    codec = MavCodec(255, 192)
    disarmed = []
    try:
        with launch_sitl(
            s, run_dir=tmp_path / "run", vehicles=1, failsafe_action=action, mavlink_out=[endpoint], seed=7
        ) as sitl:
            sitl.wait_for_slot(STOP_SLOT[action], 1, timeout_s=scaled_s(120))
            gcs = sitl.processes["gcs"]
            gcs.send_signal(signal.SIGSTOP)
            stopped_at = sitl.vehicle(1).slot
            try:

                def done() -> bool:
                    try:
                        data = sock.recv(65535)
                    except (TimeoutError, OSError):
                        data = b""
                    for rx in codec.parse_datagram(data).received if data else []:
                        if rx.name == "HEARTBEAT" and not rx.message.base_mode & 128:  # MAV_MODE_FLAG_SAFETY_ARMED
                            disarmed.append(rx)
                    if action == "hold":  # + 1: a command the GCS sent just before its stop is flown, not held
                        return sitl.vehicle(1).slot >= stopped_at + HOLD_SLOTS + 1
                    return bool(disarmed)

                wait_until(done, 90.0, f"the failsafe {action}", poll_s=0.0)
            finally:
                gcs.send_signal(signal.SIGCONT)
    finally:
        sock.close()
    run = open_run(tmp_path / "run")
    failsafe = run.records(FailsafeRecord, "uas1")
    assert failsafe and failsafe[0].event == action
    begin = failsafe[0].slot
    truth = sorted(
        (r for r in run.records(TruthRecord, "uas1") if r.slot >= begin and not r.final), key=lambda r: r.slot
    )
    assert truth, "no slot flown in failsafe"
    xy = np.array([[r.x_m, r.y_m] for r in truth])
    t = np.array([r.t_s for r in truth])
    # never inside a zone (the physical radius, moving zones at their time), nor out of the airspace
    assert float(np.min(s.nfz_set.clearance_m(xy, t))) >= 0.0
    a = s.airspace
    assert np.all((xy[:, 0] >= a.x_min_m) & (xy[:, 0] <= a.x_max_m) & (xy[:, 1] >= a.y_min_m) & (xy[:, 1] <= a.y_max_m))
    counters = run.records(CountersRecord, "uas1")[-1]
    assert counters.fence_breaches == 0
    landed = [r for r in run.records(LandedRecord, "uas1") if r.reason.startswith("failsafe")]
    entry = xy[0]
    start = np.asarray(s.uas[0].start_m)
    if action == "hold":
        assert not landed and counters.hold_slots >= HOLD_SLOTS
        # braked to the hold speed and circling: the last second's speed, within the circle's reach
        assert max(r.v_mps for r in truth[-10:]) <= hold.speed_mps + 0.5
        centre = np.asarray(failsafe[0].centre_m)
        assert float(np.max(np.hypot(*(xy[-20:] - centre).T))) <= hold.radius_m + 10.0
        return
    assert len(landed) == 1 and landed[0].reason == f"failsafe {action}"
    where = np.asarray(landed[0].position_m)
    # no slot flown after the touchdown, which came braked and at a spot clear of every zone
    assert truth[-1].slot < landed[0].slot and truth[-1].v_mps <= hold.speed_mps + 1.0
    assert float(np.min(s.nfz_set.clearance_m(where, landed[0].slot * s.control.dt_s))) > 0.0
    if action == "land":  # in place: within braking and one loiter circle of where the failsafe began
        assert math.dist(where, entry) <= 2.0 * hold.radius_m + 30.0
    else:  # rtl: back at the start (its home circle, moved off the airspace edge) from farther out
        home_m = 2.0 * hold.radius_m + 2 * 10.0 + 3.0  # circle, two grid rings off the edge, tolerance
        assert math.dist(entry, start) > home_m + 20.0 and math.dist(where, start) <= home_m


@pytest.mark.parametrize("command", [["run"], ["fleet", "--gcs", "127.0.0.1:1", "--out", "x"], ["bench", "run"]])
def test_run_fleet_and_bench_take_the_vehicle_options(command: list[str]) -> None:
    from lawn_swipt.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(command)
    assert args.fence == "nfz"
    assert getattr(args, "failsafe_action", "hold") == "hold"
    extra = ["--fence", "off"] + ([] if command[0] == "bench" else ["--failsafe-action", "rtl"])
    args = parser.parse_args(command + extra)
    assert args.fence == "off" and getattr(args, "failsafe_action", "rtl") == "rtl"
    with pytest.raises(SystemExit):
        parser.parse_args(command + ["--fence", "edge"])


def test_lockstep_resynchronises_after_a_stall_longer_than_the_failsafe(tmp_path) -> None:
    """A lockstep GCS stalled (SIGSTOP) past the vehicles' failsafe: they fly hold slots on their
    own clocks, past the station's. On SIGCONT the station must not command the slots they left
    behind (each dropped as stale, each report waited out for 2 s): it resumes at the first slot
    none has flown plus its margin (a ResumeRecord) and the run goes on under command to its end."""
    s = load_scenario()
    dt = s.control.dt_s
    with launch_sitl(s, run_dir=tmp_path / "run", vehicles=1, duration_s=6.0, seed=7) as sitl:
        sitl.wait_for_slot(20, 1, timeout_s=scaled_s(120))
        gcs = sitl.processes["gcs"]
        gcs.send_signal(signal.SIGSTOP)
        stopped_at = sitl.vehicle(1).slot
        try:
            wait_until(lambda: sitl.vehicle(1).slot >= stopped_at + 15, 60.0, "hold slots flown", poll_s=0.05)
        finally:
            gcs.send_signal(signal.SIGCONT)
        assert sitl.wait_for_end(timeout_s=scaled_s(120)) == 0
    run = open_run(tmp_path / "run")
    resumes = [r.start_slot for r in run.records(ResumeRecord, "gcs")]
    assert len(resumes) == 1 and resumes[0] >= stopped_at + 15 + int(round(1.0 / dt))
    counters = run.records(CountersRecord, "uas1")[-1]
    assert counters.failsafe_events >= 1 and counters.failsafe_resumes >= 1
    # at most the one command the station had in hand when it was stopped arrives stale; then
    # commanded again after the resume, every slot of it: no report waited out
    assert counters.stale_commands <= 1
    decisions = [r for r in run.records(DecisionRecord, "gcs") if r.slot >= resumes[0]]
    assert decisions and not any(u.stale_estimate for d in decisions for u in d.uas)
    assert decisions[-1].slot == int(round(6.0 / dt)) - 1
