"""A lockstep slot that keeps the GCS busy for longer than the vehicles' failsafe is no lost link.

Real processes (``SitlRun``, the paper scenario's 3 UAS, lockstep, signed): the GCS computes
(holds the CPU in Python, as the solver does; ``--inject-slot-stall``) for 1.5 s of wall clock
inside one slot's decision, past the vehicles' 1 s failsafe. No simulated time passes meanwhile,
so nothing may change: its keepalive thread (``gcs_bs.keepalive``) sends the HEARTBEATs, no vehicle
enters failsafe or flies a slot on its own clock, the station never resynchronises, and every
slot is commanded and flown once, on a fresh estimate. (A stopped GCS, SIGSTOP, still sends them
into hold: ``test_failsafe_actions``.) The assertions are counts and simulated times only.
"""

from __future__ import annotations

from pathlib import Path

from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run
from logs.records import CountersRecord, DecisionRecord, FailsafeRecord, ResumeRecord, SummaryRecord, TruthRecord
from protocol.scenario_load import load_scenario

STALL_SLOT = 5
#: longer than the vehicles' failsafe (1 s) and than two keepalive intervals (0.5 s)
STALL_S = 1.5
DURATION_S = 1.5


def test_a_gcs_busy_past_the_failsafe_keeps_every_vehicle_under_command(tmp_path: Path) -> None:
    s = load_scenario()
    dt = s.control.dt_s
    slots = int(round(DURATION_S / dt))
    out = tmp_path / "run"
    options = RunOptions(seed=7, duration_s=DURATION_S, inject_slot_stall=(STALL_SLOT, STALL_S))
    with SitlRun(s, out, options) as run:
        assert run.wait(timeout_s=120.0) == 0
    log = open_run(out)
    summary = log.records(SummaryRecord, "gcs")[-1]
    assert summary.slots == slots and summary.end_reason == "duration reached"
    assert not log.records(ResumeRecord, "gcs")  # never resynchronised
    decisions = log.records(DecisionRecord, "gcs")
    assert [d.slot for d in decisions] == list(range(slots))
    assert not any(u.stale_estimate for d in decisions for u in d.uas)
    for u in s.uas:
        name = f"uas{u.id}"
        assert not log.records(FailsafeRecord, name)
        counters = log.records(CountersRecord, name)[-1]
        assert counters.failsafe_events == 0 and counters.hold_slots == 0
        assert counters.stale_commands == 0 and counters.skipped_slots == 0
        flown = [r.slot for r in log.records(TruthRecord, name) if not r.final]
        assert flown == list(range(slots))  # every slot once, all under command
