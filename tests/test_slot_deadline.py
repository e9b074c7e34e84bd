"""The bounded real-time slot (issue 17, 6): a slot's hard limit ends its work, on the best
certified point when it has one, else on the safe decision (the previous slot's beams at this
slot's channels), and the next slot starts warm from it.

In process, on the soak's geometry (``tests/test_beamforming_fleet.py``: 20 UAS, 6 antennas,
only a few streams fit). Every limit here is simulated (a number of fixed-alpha solves) or
already passed when the slot starts; the one test of the preempting timer waits for its
signal with a bound that is never the assertion.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from test_beamforming_fleet import BS, LINK, SC, _check_certified, _request
from waits import scaled_s

from gcs_bs.beamforming import SlotOptimiser
from gcs_bs.beamforming.budget import SlotBudget, SlotClock, SlotDeadline, preempting
from gcs_bs.slot_decision import SlotDecider
from gcs_bs.solver_guard import SolverFailure, solver_call
from protocol.mavlink import command_frame_bits


def test_a_deadline_before_a_certified_point_flies_the_previous_beams_and_the_next_slot_is_warm() -> None:
    opt = SlotOptimiser(BS, LINK)
    first = opt.solve(_request(0), "exact")
    _check_certified(opt, _request(0), first)
    assert first.feasibility is not None and first.certificate is not None

    opt.budget = SlotBudget(deadline_solves=0)  # the deadline has passed before the first solve
    safe = opt.solve(_request(1), "exact", first)
    assert safe.deadline and safe.cut_short
    assert safe.solver_status == ("deadline", "fallback:previous")
    assert safe.certificate is None  # no solve ran this slot
    # the previous slot's kept set and its certificate carry over; the beams still serve it
    assert np.array_equal(safe.served, first.served) and safe.feasibility is first.feasibility
    assert np.all(safe.feasible[safe.served])
    assert safe.total_power_w <= BS.pmax_w * (1 + 1e-9)
    for i in np.flatnonzero(~safe.served):
        assert safe.reason[i]

    opt.budget = None
    after = opt.solve(_request(2), "exact", safe)
    assert not after.deadline and not after.cut_short
    _check_certified(opt, _request(2), after)
    assert after.certificate is not None and after.certificate.solves < first.certificate.solves  # warm


def test_a_deadline_after_a_certified_point_ends_the_slot_on_it() -> None:
    """With the hard limit at one solve a warm 20-UAS slot (the AO skipped on the unservable
    whole set) solves the previous slot's kept set first and stops on that certified point
    before its own drop decision, not on the safe one; the previous certificate carries over."""
    opt = SlotOptimiser(BS, LINK)
    first = opt.solve(_request(0), "exact")
    opt.budget = SlotBudget(deadline_solves=1)
    d = opt.solve(_request(1), "exact", first)
    assert d.cut_short and not d.deadline
    assert d.certificate is not None and d.certificate.solves == 1
    assert np.array_equal(d.served, first.served) and d.feasibility is first.feasibility
    _check_certified(opt, _request(1), d)


def test_the_decider_counts_deadline_slots_and_records_them() -> None:
    """The default flight: a certified first slot, then two slots past their deadline from the
    start, which fly the previous slot's beams; counted apart from the certified slots."""
    from gcs_bs.planner import plan_references

    refs = plan_references(SC)
    decider = SlotDecider(SC, 7, "exact", "pid", command_frame_bits(False), refs)
    try:
        outs = []
        for n in range(3):
            decider.optimiser.budget = None if n == 0 else SlotBudget(deadline_solves=0)
            outs.append(decider.decide(n, {u.id: refs[u.id].state_at(n) for u in SC.uas}))
    finally:
        decider.close()
    counts = decider.beamforming_slots
    assert counts["deadline"] == 2 and counts["certified"] == 1 and counts["uncertified"] == 0
    assert counts["cut_short"] == 2
    assert [o.decision.solver_status[:2] for o in outs[1:]] == [("deadline", "fallback:previous")] * 2
    assert all(np.all(o.decision.feasible) for o in outs)
    record = decider.record(outs[1])
    assert record.beamforming.deadline and record.beamforming.cut_short
    assert record.to_record()["beamforming"]["deadline"] is True


def test_the_deadline_is_no_solver_failure() -> None:
    """A preempted solve is not taken for the solver's failure: the guard lets the deadline
    through, also when a compiled call surfaced it as a SystemError (numba's dispatcher)."""
    with pytest.raises(SlotDeadline), solver_call("dual"):
        raise SlotDeadline
    with pytest.raises(SlotDeadline), solver_call("dual"):
        try:
            raise SlotDeadline
        except SlotDeadline:
            raise SystemError("CPUDispatcher(<function follow>) returned a result with an exception set") from None
    with pytest.raises(SolverFailure), solver_call("dual"):
        raise SystemError("a solver's own error")


def test_the_preempting_timer_interrupts_a_long_computation_and_restores_the_handler() -> None:
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach the main thread only (the station's loop runs there)")
    before = signal.getsignal(signal.SIGALRM)
    clock = SlotClock(SlotBudget(deadline_s=0.01, preempt=True))
    bound = time.monotonic() + scaled_s(30.0)
    with pytest.raises(SlotDeadline), preempting(clock):
        while time.monotonic() < bound:  # a stand-in for a long solve: Python code the signal interrupts
            sum(range(1000))
    assert clock.deadline and clock.cut_short
    assert signal.getsignal(signal.SIGALRM) is before
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    # inside held() (a compiled solver calling back into Python) the signal only marks the
    # deadline, raised when the block ends
    held = SlotClock(SlotBudget(deadline_s=0.01, preempt=True))
    finished = False
    with pytest.raises(SlotDeadline), preempting(held), held.held():
        while not held.deadline and time.monotonic() < bound:
            sum(range(1000))
        finished = True
    assert finished and held.deadline
    # a passed deadline raises at once; without preempt the block runs as it is
    with pytest.raises(SlotDeadline), preempting(SlotClock(SlotBudget(deadline_s=0.0, preempt=True))):
        pass
    with preempting(SlotClock(SlotBudget(deadline_s=0.0))):
        pass


def test_cpu_time_is_charged_to_phases() -> None:
    """The solve reports its CPU time by phase (the timing record's ``beamforming_cpu_s``)."""
    d = SlotOptimiser(BS, LINK).solve(_request(0), "exact")
    assert {"test", "ao", "finish"} <= set(d.cpu_s) and all(v >= 0.0 for v in d.cpu_s.values())


def test_a_late_real_time_slot_gets_what_is_left_of_its_budget() -> None:
    """The station's budget for a slot: the configured fractions of dt on time, less the delay
    when the slot starts late, never below ``MIN_BEAM_FRACTION`` of dt; none in lockstep."""
    from gcs_bs.station_config import MIN_BEAM_FRACTION, StationConfig, beam_budget

    config, dt = StationConfig(SC, 7, lockstep=False), 0.1
    on_time = beam_budget(config, dt)
    assert on_time is not None and on_time.preempt
    assert on_time.wall_s == pytest.approx(0.5 * dt) and on_time.deadline_s == pytest.approx(0.7 * dt)
    late = beam_budget(config, dt, left_s=0.07)  # started 30 ms late
    assert late is not None and late.wall_s == pytest.approx(0.02) and late.deadline_s == pytest.approx(0.04)
    behind = beam_budget(config, dt, left_s=-0.5)
    assert behind is not None and behind.wall_s == behind.deadline_s == pytest.approx(MIN_BEAM_FRACTION * dt)
    assert beam_budget(StationConfig(SC, 7, beam_budget_fraction=None, beam_deadline_fraction=None), dt) is None


def test_without_a_safe_previous_decision_the_slot_runs_to_its_first_certified_point() -> None:
    """No previous decision, or a solver failure's fallback, is no safe decision to fall back
    on: the hard limit then waits for the first certified point. A previous safe decision is."""
    opt = SlotOptimiser(BS, LINK, budget=SlotBudget(deadline_solves=0))
    d = opt.solve(_request(0), "exact")
    assert not d.deadline and not d.cut_short
    _check_certified(opt, _request(0), d)
    failed = replace(d, solver_status=("solver_failure", "fallback:previous"))
    again = opt.solve(_request(1), "exact", failed)
    assert not again.deadline and again.certificate is not None and again.certificate.solves >= 1
    safe = opt.solve(_request(1), "exact", d)
    assert safe.deadline
    assert opt.solve(_request(2), "exact", safe).deadline  # its beams are d's, carried on


def test_a_clarabel_solve_stops_at_the_deadline_callback() -> None:
    """The Clarabel path asks the slot's deadline at every iteration (``BeamConic.stop``): a
    passed deadline ends the solve, not ok; without it the same solve completes."""
    from test_beamforming_fleet import RATE

    from gcs_bs.beamforming.decision import SlotRequest

    req = SlotRequest.build(np.array([[100.0, 50.0], [250.0, 300.0], [400.0, 120.0]]), 20.0, RATE, 1.0, 0.8)
    opt = SlotOptimiser(BS, LINK, beam_solver="clarabel")
    problem = opt.problem(req)[0]
    k, r = problem.red.c.shape
    conic = opt._conic("psd", k, r, False)
    alpha = np.full(k, 0.5)
    conic.stop = lambda: True
    stopped = conic.solve(problem, alpha)
    assert not stopped.ok and stopped.status == "CallbackTerminated"
    conic.stop = None
    assert conic.solve(problem, alpha).ok


def test_a_stalled_real_time_station_skips_to_the_current_slot() -> None:
    """After slot n the station goes on with n + 1, or after a stall of a whole slot or more
    with the slot whose period holds now (simulated instants: elapsed from slot 0's start)."""
    from gcs_bs.station import next_realtime_slot

    dt = 0.1
    assert next_realtime_slot(4, 0.5 + 1e-9, dt) == 5  # on time: slot 4 ended at its deadline
    assert next_realtime_slot(4, 0.53, dt) == 5  # late, but inside slot 5's period
    assert next_realtime_slot(4, 0.5 - 1e-12, dt) == 5  # round-off never goes back
    assert next_realtime_slot(4, 1.07, dt) == 10  # a 0.6 s stall: slots 5..9 skipped
