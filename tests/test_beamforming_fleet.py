"""The ``exact`` slot at fleet scale (issue 17, 6): certified, with the drop decision the exact
test certifies, cheap on warm slots, and cut short by a slot budget only on a certified point.

In process, on the soak's geometry (20 UAS on a ring 3.3 km from the base station, 6
antennas, the command frame's rate): only a few of the 20 streams fit, so every slot takes the
drop path. The feasibility certificates are recomputed here with :func:`min_power` from zero
(cold), independently of the optimiser's warm starts. Budgets are simulated (a number of
solves), never wall time.
"""

from __future__ import annotations

import math

import numpy as np

from gcs_bs.beamforming import SlotOptimiser
from gcs_bs.beamforming.budget import SlotBudget
from gcs_bs.beamforming.decision import BeamformingDecision, SlotRequest
from gcs_bs.beamforming.feasibility import min_power
from gcs_bs.slot_decision import SlotDecider
from protocol.link import required_rate
from protocol.mavlink import command_frame_bits
from protocol.scenario_load import load_scenario

SC = load_scenario(None)
BS, LINK = SC.base_station, SC.link
K = 20
RATE = required_rate(0.0, command_frame_bits(False), LINK.blocklength, LINK.se_threshold_bps_hz)


def _ring(slot: int) -> np.ndarray:
    """The soak's start ring (``scripts/soak.py``), every UAS 10 m closer per slot (1 s at 10 m/s)."""
    phi = (0.05 + 0.4 * np.arange(K) / (K - 1)) * math.pi
    radius = 3300.0 - 10.0 * slot
    return np.column_stack([1.0 + radius * np.cos(phi), 1.0 + radius * np.sin(phi)])


def _request(slot: int) -> SlotRequest:
    return SlotRequest.build(_ring(slot), 20.0, RATE, 1.0, 0.8)


def _check_certified(opt: SlotOptimiser, req: SlotRequest, d: BeamformingDecision) -> None:
    """Every fixed-alpha solve certified; every served UAS meets g_min; the dropped streams are
    proved unservable together and the kept set is servable, by a cold test; and no dropped
    stream fits beside the kept ones (the greedy's add-back)."""
    prob = opt.problem(req)[0]
    assert d.certificate is not None and d.certificate.fallbacks == 0 and d.certificate.gap_rel is not None
    assert d.certificate.gap_rel <= 1e-6
    assert np.all(d.sinr[d.served] >= d.g_min[d.served] * (1 - 1e-7))
    assert d.total_power_w <= BS.pmax_w * (1 + 1e-9)
    c = d.feasibility
    assert c is not None and c.method == "greedy"  # 20 > ENUMERATE_MAX reachable streams
    c_red, g, b = prob.red.c, prob.g_min, 1.0 + prob.n_p
    whole = min_power(c_red, g, b, prob.served)
    assert whole.lower > 1.0 and c.full_lower_w > BS.pmax_w  # certified: not all of them
    kept = min_power(c_red, g, b, d.served)
    assert 0 < int(np.sum(d.served)) < K and kept.servable
    for i in np.flatnonzero(prob.served & ~d.served):
        more = d.served.copy()
        more[i] = True
        assert not min_power(c_red, g, b, more).servable, i
        assert "jointly infeasible at Pmax" in d.reason[i] and "certified" in d.reason[i]


def test_a_twenty_uas_slot_is_certified_and_its_drop_matches_the_exact_test() -> None:
    opt = SlotOptimiser(BS, LINK)
    prev = None
    decisions = []
    for slot in range(4):
        req = _request(slot)
        d = opt.solve(req, "exact", prev)
        _check_certified(opt, req, d)
        decisions.append(d)
        prev = d
    cold, warm = decisions[0], decisions[1:]
    # warm slots: the AO's starts on the unservable whole set skipped, the kept set's AO warm
    assert cold.certificate is not None and cold.feasibility is not None
    for d in warm:
        assert d.certificate is not None and d.feasibility is not None
        assert d.certificate.solves < cold.certificate.solves
        assert d.feasibility.tests <= cold.feasibility.tests
        assert not d.cut_short


def test_a_budget_cuts_the_slot_on_a_certified_point() -> None:
    """With a budget of one solve a cold K = 3 slot stops after its first accepted AO point
    (counted and flagged); with none the refinement needs more. With a budget of zero solves
    on the 20-UAS drop path the slot still solves its kept set once: never uncertified."""
    req = SlotRequest.build(np.array([[100.0, 50.0], [250.0, 300.0], [400.0, 120.0]]), 20.0, RATE, 1.0, 0.8)
    free = SlotOptimiser(BS, LINK).solve(req, "exact")
    cut = SlotOptimiser(BS, LINK, budget=SlotBudget(solves=1)).solve(req, "exact")
    assert free.certificate is not None and free.certificate.solves > 1 and not free.cut_short
    assert cut.certificate is not None and cut.certificate.solves == 1 and cut.certificate.fallbacks == 0
    assert cut.cut_short and np.all(cut.feasible)
    assert cut.sum_harvested_w <= free.sum_harvested_w * (1 + 1e-9)

    opt = SlotOptimiser(BS, LINK, budget=SlotBudget(solves=0))
    req20 = _request(0)
    d = opt.solve(req20, "exact")
    assert d.cut_short
    _check_certified(opt, req20, d)


def test_the_decider_counts_certified_and_cut_short_slots() -> None:
    """``SlotDecider`` (the station's and ``verify``'s decision) counts each slot's outcome for the
    summary record; with a one-solve budget the cold first slot is cut short."""
    from gcs_bs.planner import plan_references

    refs = plan_references(SC)
    decider = SlotDecider(SC, 7, "exact", "pid", command_frame_bits(False), refs, beam_budget=SlotBudget(solves=1))
    try:
        for n in range(3):
            decider.decide(n, {u.id: refs[u.id].state_at(n) for u in SC.uas})
    finally:
        decider.close()
    counts = decider.beamforming_slots
    assert counts["certified"] == 3 and counts["fallback"] == 0 and counts["uncertified"] == 0
    assert counts["cut_short"] >= 1 and counts["dropped"] == 0
