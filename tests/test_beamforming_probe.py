"""The AO's probe policy, one test per transition (``gcs_bs.beamforming.probe``).

The policy decides, after each beam solve, whether the AO keeps the point and then goes on,
probes another split, goes back to its best split or stops; and across slots, whether a
warm-started slot may probe. It broke things twice (DEVELOPERS.md, "The lockstep slot and its
speed"), so each rule is pinned here on its own; the sweep tests and the slot tests check
what the rules do to the harvest. Every number below is exact arithmetic on the policy's
constants (probe_below 0.05, tolerance 1e-6, warm tolerance 1e-4), no solver involved.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_bs.beamforming import BeamformingError, SlotOptimiser
from gcs_bs.beamforming.decision import SlotRequest
from gcs_bs.beamforming.probe import AoState, Outcome, ProbePolicy, probe_split
from gcs_bs.beamforming.problem import FblFormulaError, alpha_max, fbl_formula_factor
from protocol.link import LOG2_E
from protocol.scenario_load import load_scenario

POLICY = ProbePolicy(tolerance=1e-6, warm_tolerance=1e-4, probe_interval=10, probe_below=0.05)


def _running(**kw: object) -> AoState:
    """A cold exact run after its first accepted iteration (objective 100)."""
    return replace(POLICY.start("cold", "exact"), reference=100.0, **kw)  # type: ignore[arg-type]


def _probing(pending: tuple[str, ...] = (), converged: bool = False) -> AoState:
    return _running(probing=True, pending=pending, probed=True, converged=converged)


# ---- across slots --------------------------------------------------------------------
def test_a_warm_slot_probes_after_a_gain_or_once_the_interval_is_up() -> None:
    assert POLICY.warm_probes(previous_gained=True, previous_age=0)
    assert not POLICY.warm_probes(previous_gained=False, previous_age=0)
    assert not POLICY.warm_probes(previous_gained=False, previous_age=8)  # 9 slots since: not yet
    assert POLICY.warm_probes(previous_gained=False, previous_age=9)  # the 10th slot probes
    assert replace(POLICY, probe_interval=1).warm_probes(False, 0)  # 1: every slot


def test_probe_age_counts_slots_since_the_last_probe() -> None:
    assert POLICY.probe_age(probed=True, previous_age=7) == 0
    assert POLICY.probe_age(probed=False, previous_age=None) == 0  # the first slot
    assert POLICY.probe_age(probed=False, previous_age=7) == 8


def test_starts_set_the_tolerance_and_who_may_probe() -> None:
    warm = POLICY.start("warm", "exact", warm_probes=False)
    assert warm.tolerance == 1e-4 and not warm.may_probe and not warm.allow_probes and not warm.fixed_split
    assert POLICY.start("warm", "exact", warm_probes=True).may_probe
    cold = POLICY.start("cold", "exact", warm_probes=False)  # a cold start always may probe
    assert cold.tolerance == 1e-6 and cold.may_probe and cold.allow_probes
    fixed = POLICY.start("fixed", "random-ps")
    assert fixed.fixed_split and fixed.tolerance == 1e-6
    assert POLICY.start("cold", "exact").kinds == ("halve", "double")
    assert POLICY.start("cold", "fairness").kinds == ("halve",) == POLICY.start("cold", "mrt").kinds


# ---- within a slot: plain AO ----------------------------------------------------------
def test_an_infeasible_solve_outside_a_probe_stops() -> None:
    d = POLICY.next(_running(), Outcome(False))
    assert d.action == "stop" and not d.accept


def test_the_first_iteration_measures_its_gain_from_the_start_split() -> None:
    start = POLICY.start("cold", "exact")
    d = POLICY.next(start, Outcome(True, value=110.0, start_value=100.0, can_probe=True))  # +9.1 %
    assert d.accept and d.action == "step" and d.state.reference == 110.0 and d.state.may_probe


def test_a_big_gain_goes_on() -> None:
    d = POLICY.next(_running(), Outcome(True, value=110.0, can_probe=True))
    assert d.accept and d.action == "step" and d.state.reference == 110.0 and not d.state.probing


def test_a_gain_within_tolerance_stops() -> None:
    d = POLICY.next(_running(), Outcome(True, value=100.00005, can_probe=False))  # 5e-7 < 1e-6
    assert d.accept and d.action == "stop"
    warm = replace(POLICY.start("warm", "exact", warm_probes=False), reference=100.0)
    d = POLICY.next(warm, Outcome(True, value=100.005, can_probe=True))  # 5e-5 < warm 1e-4
    assert d.accept and d.action == "stop"


def test_a_fixed_split_stops_after_one_solve() -> None:
    d = POLICY.next(POLICY.start("fixed", "random-ps"), Outcome(True, value=110.0, start_value=100.0, can_probe=True))
    assert d.accept and d.action == "stop" and not d.state.probed


def test_a_small_gain_starts_a_probe_round() -> None:
    d = POLICY.next(_running(), Outcome(True, value=102.0, can_probe=True))  # 2 % < 5 %
    assert d.accept and d.action == "probe" and d.probe == "halve"
    s = d.state
    assert s.probing and s.pending == ("double",) and s.probed and s.may_probe and not s.converged
    assert s.reference == 102.0
    d = POLICY.next(_running(), Outcome(True, value=100.00005, can_probe=True))  # converged, still probes
    assert d.action == "probe" and d.state.converged
    d = POLICY.next(replace(POLICY.start("cold", "mrt"), reference=100.0), Outcome(True, value=102.0, can_probe=True))
    assert d.action == "probe" and d.probe == "halve" and d.state.pending == ()


def test_no_probe_round_without_a_split_to_probe_or_when_not_allowed() -> None:
    d = POLICY.next(_running(), Outcome(True, value=102.0, can_probe=False))  # every split at 0
    assert d.accept and d.action == "step" and not d.state.probed and d.state.may_probe
    d = POLICY.next(_running(may_probe=False), Outcome(True, value=102.0, can_probe=True))
    assert d.accept and d.action == "step" and not d.state.probed
    assert not d.state.may_probe  # a small gain keeps probing off: it comes back after a big gain


def test_probing_comes_back_after_a_big_gain_only_if_the_slot_allows_it() -> None:
    d = POLICY.next(_running(may_probe=False), Outcome(True, value=110.0, can_probe=True))
    assert d.action == "step" and d.state.may_probe
    no = replace(POLICY.start("warm", "exact", warm_probes=False), reference=100.0)
    d = POLICY.next(no, Outcome(True, value=110.0, can_probe=True))
    assert d.action == "step" and not d.state.may_probe
    d = POLICY.next(d.state, Outcome(True, value=110.5, can_probe=True))  # 0.45 %: would probe if allowed
    assert d.action == "step" and not d.state.probed


# ---- within a slot: probes ------------------------------------------------------------
def test_an_infeasible_probe_tries_the_next_one() -> None:
    d = POLICY.next(_probing(pending=("double",)), Outcome(False))
    assert not d.accept and d.action == "probe" and d.probe == "double"
    assert d.state.probing and d.state.pending == () and d.state.may_probe


def test_a_probe_without_gain_tries_the_next_one() -> None:
    d = POLICY.next(_probing(pending=("double",)), Outcome(True, value=100.0, can_probe=True))
    assert not d.accept and d.action == "probe" and d.probe == "double" and d.state.reference == 100.0


def test_a_gain_within_the_cold_tolerance_is_no_gain() -> None:
    """Even on a warm run the probe must beat the best by the *cold* tolerance (1e-6): a
    higher bar stopped chains of small gains and lost 4 % in a slot of the default flight."""
    warm = replace(_probing(), tolerance=1e-4)
    assert not POLICY.next(warm, Outcome(True, value=100.0 * (1 + 1e-6), can_probe=True)).accept
    d = POLICY.next(warm, Outcome(True, value=100.0 * (1 + 2e-6), can_probe=True))
    assert d.accept and d.state.gained


def test_the_last_failed_probe_after_convergence_stops() -> None:
    for outcome in (Outcome(False), Outcome(True, value=99.0, can_probe=True)):
        d = POLICY.next(_probing(converged=True), outcome)
        assert not d.accept and d.action == "stop" and not d.state.probing


def test_the_last_failed_probe_before_convergence_goes_back_to_the_best_split() -> None:
    for outcome in (Outcome(False), Outcome(True, value=99.0, can_probe=True)):
        d = POLICY.next(_probing(converged=False), outcome)
        assert not d.accept and d.action == "best"
        assert not d.state.probing and not d.state.may_probe  # the plain AO, no probe round


def test_a_gaining_probe_is_kept_and_ends_its_round() -> None:
    d = POLICY.next(_probing(pending=("double",)), Outcome(True, value=110.0, can_probe=True))
    assert d.accept and d.action == "step" and d.state.gained and d.state.pending == ()
    assert not d.state.probing and d.state.reference == 110.0 and d.state.may_probe


def test_a_small_probe_gain_starts_a_new_round() -> None:
    """Chains of small gains go on (each probe from the new best split)."""
    d = POLICY.next(_probing(pending=("double",)), Outcome(True, value=101.0, can_probe=True))
    assert d.accept and d.action == "probe" and d.probe == "halve" and d.state.pending == ("double",)
    assert d.state.gained and d.state.probing


# ---- the probed splits ---------------------------------------------------------------
def test_probe_splits() -> None:
    alpha = np.array([0.2, 0.5, 0.9, 0.3])
    served = np.array([True, True, True, False])
    harvest = np.array([1.0, 1.0, 0.01, 9.0])  # the split of UAS 1 costs the most: 0.5 * 1 / 0.5
    halved = probe_split("halve", alpha, served, harvest)
    np.testing.assert_array_equal(halved, [0.2, 0.25, 0.9, 0.3])
    doubled = probe_split("double", alpha, served, harvest)
    np.testing.assert_allclose(doubled, [0.4, 0.75, 0.95, 0.3], rtol=1e-15)  # below 1, unserved kept
    assert alpha[1] == 0.5  # the best split is left alone


# ---- one definition of the split bound and the FBL factor ---------------------------
def test_alpha_max_keeps_the_eh_floor() -> None:
    eta, p_r = np.array([0.8, 0.5]), np.array([10.0, 4.0])
    a = alpha_max(eta, p_r, 2.0, np.array([True, False]))
    np.testing.assert_allclose(a, [0.75, 1.0], rtol=0, atol=1e-15)
    assert eta[0] * (1 - a[0]) * p_r[0] == pytest.approx(2.0, rel=1e-15)


def test_an_unknown_fbl_formula_is_an_error_naming_it() -> None:
    assert fbl_formula_factor("correct") == LOG2_E and fbl_formula_factor("paper") == 1.0
    with pytest.raises(FblFormulaError, match=r"'nats'.*correct, paper"):
        fbl_formula_factor("nats")
    sc = load_scenario()
    link = replace(sc.link, fbl_formula="nats")  # type: ignore[arg-type]
    with pytest.raises(FblFormulaError, match="nats"):
        SlotOptimiser(sc.base_station, link)
    assert issubclass(FblFormulaError, BeamformingError)


def test_paper_scheme_refuses_an_unknown_formula() -> None:
    from gcs_bs.beamforming.paper import paper_ao

    sc = load_scenario()
    opt = SlotOptimiser(sc.base_station, sc.link)
    problem, _ = opt.problem(SlotRequest.build([[260.0, 230.0], [140.0, 300.0]], 20.0, 0.5))
    link = replace(sc.link, fbl_formula="nats")  # type: ignore[arg-type]
    rec = np.zeros((2, 3))
    with pytest.raises(FblFormulaError, match="nats"):
        paper_ao(problem, link, np.full(2, 0.5), rec, 5, 1e-6)
