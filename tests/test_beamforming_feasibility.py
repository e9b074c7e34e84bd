"""The exact stream test (``gcs_bs.beamforming.feasibility``) and the drop decision it drives.

The reference is an independent cvxpy SDP of the minimum-power problem at alpha = 1 (the split
that makes every SINR row easiest once the EH floors are set aside) on the same reduced
channels; Clarabel's relative gap tolerance is 1e-8, so the fixed point's bracket must hold
the SDP's value to 1e-6.
"""

from __future__ import annotations

import itertools

import cvxpy as cp
import numpy as np

from gcs_bs.beamforming import SlotOptimiser
from gcs_bs.beamforming.decision import SlotRequest
from gcs_bs.beamforming.feasibility import min_power, servable_subsets
from protocol.scenario_load import load_scenario

SC = load_scenario(None)
BS, LINK = SC.base_station, SC.link


def _sdp_min_power(c: np.ndarray, g: np.ndarray, n_p: float, served: np.ndarray) -> float | None:
    """min tr S subject to the SINR rows at alpha = 1, as a plain cvxpy SDP (normalised),
    within twice the budget (inf beyond: not servable either way). None when Clarabel's answer
    is not clean (not "optimal", or its point misses a row by more than 1e-6): the
    reference is then no reference, and the instance is not compared."""
    k, r = c.shape
    w = [cp.Variable((r, r), PSD=True) for _ in range(k)]
    total = sum(w)
    cons = [cp.trace(total) <= 2.0]
    for i in np.flatnonzero(served):
        cons.append((1 + 1 / g[i]) * (c[i] @ w[i] @ c[i]) - (c[i] @ total @ c[i]) >= 1 + n_p)
    prob = cp.Problem(cp.Minimize(cp.trace(total)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.SolverError:
        return None
    if prob.status == "infeasible":
        return np.inf
    if prob.status != "optimal":
        return None
    mats = [x.value for x in w]
    s = sum(mats)
    for i in np.flatnonzero(served):
        row = (1 + 1 / g[i]) * c[i] @ mats[i] @ c[i] - c[i] @ s @ c[i]
        if row < (1 + n_p) * (1 - 1e-6):
            return None
    return float(prob.value)


def _problem(opt: SlotOptimiser, pos: np.ndarray, rate: float):  # type: ignore[no-untyped-def]
    return opt.problem(SlotRequest.build(pos, 20.0, rate, 1.0, 0.8))[0]


def test_the_fixed_point_brackets_the_sdp_minimum_power() -> None:
    opt = SlotOptimiser(BS, LINK)
    rng = np.random.default_rng(8)
    decided = {True: 0, False: 0}
    for _ in range(30):
        k = int(rng.integers(2, 5))
        prob = _problem(opt, rng.uniform(0, 500, size=(k, 2)), float(rng.uniform(0.5, 3.0)))
        test = min_power(prob.red.c, prob.g_min, 1 + prob.n_p, prob.served)
        ref = _sdp_min_power(prob.red.c, prob.g_min, prob.n_p, prob.served)
        assert test.decided
        if ref is None:
            continue
        assert test.lower <= ref * (1 + 1e-6)  # certified lower bound
        if np.isfinite(test.upper):
            assert test.upper >= ref * (1 - 1e-6)  # a verified point
        assert test.servable == (ref <= 1.0) or abs(ref - 1.0) < 1e-6
        decided[test.servable] += 1
    assert decided[True] >= 5 and decided[False] >= 3


def test_a_servable_set_is_served_even_when_the_ao_starts_fail() -> None:
    """The slot of issue 17: the warm split and the MRT default are both infeasible for the
    fixed-alpha problem, yet every stream can be served (1.7 W <= min power <= 4.0 W of 10 W):
    the AO restarts from the minimum-power point and serves all three."""
    opt = SlotOptimiser(BS, LINK)
    pos = np.array([[239.84, 73.17], [349.21, 145.99], [435.57, 137.69]])
    d = opt.solve(SlotRequest.build(pos, 20.0, 1.9045, 1.0, 0.8), "exact")
    assert np.all(d.served)
    assert d.feasibility is not None and d.feasibility.method == "none"
    assert d.feasibility.full_lower_w <= d.feasibility.kept_power_w <= BS.pmax_w
    gap_ok = d.sinr >= d.g_min * (1 - 1e-7)
    assert np.all(gap_ok)


def test_the_drop_keeps_the_most_streams_then_the_most_harvest() -> None:
    """Whenever streams are dropped, the whole set's certified lower bound exceeds Pmax, no
    larger subset is servable by the reference SDP, and the kept set is servable."""
    opt = SlotOptimiser(BS, LINK)
    rng = np.random.default_rng(4)
    dropped = 0
    for _ in range(40):
        k = int(rng.integers(3, 5))
        pos, rate = rng.uniform(0, 500, size=(k, 2)), float(rng.uniform(1.5, 3.5))
        req = SlotRequest.build(pos, 20.0, rate, 1.0, 0.8)
        prob = opt.problem(req)[0]
        d = opt.solve(req, "exact")
        c = d.feasibility
        if c is None or c.method == "none":
            continue
        assert c.full_lower_w > BS.pmax_w and c.kept_power_w <= BS.pmax_w
        kept = int(np.sum(d.served))
        reach = np.flatnonzero(prob.served)
        for size in range(kept + 1, reach.size + 1):
            for subset in itertools.combinations(reach, size):
                mask = np.zeros(k, dtype=bool)
                mask[list(subset)] = True
                # the test's certificate, and the reference SDP where its answer is clean
                assert min_power(prob.red.c, prob.g_min, 1 + prob.n_p, mask).lower > 1.0
                ref = _sdp_min_power(prob.red.c, prob.g_min, prob.n_p, mask)
                assert ref is None or ref > 1.0 - 1e-6
        for i in np.flatnonzero(prob.served & ~d.served):
            assert "jointly infeasible at Pmax" in d.reason[i] and "certified" in d.reason[i]
        dropped += 1
        if dropped == 4:
            break
    assert dropped >= 2


def test_greedy_beyond_the_enumeration_limit_keeps_a_servable_set() -> None:
    opt = SlotOptimiser(BS, LINK)
    prob = _problem(opt, np.array([[400.0, 400.0], [400.5, 400.0], [401.0, 400.0], [100.0, 300.0]]), 1.5)
    exact, whole, method, _ = servable_subsets(prob.red.c, prob.g_min, 1 + prob.n_p, prob.served)
    assert method == "enumeration" and whole.lower > 1.0
    greedy, _, method, _ = servable_subsets(prob.red.c, prob.g_min, 1 + prob.n_p, prob.served, enumerate_max=1)
    assert method == "greedy" and len(greedy) == 1 and greedy[0].servable
    assert int(np.sum(greedy[0].served)) == int(np.sum(exact[0].served))  # here greedy finds the most
