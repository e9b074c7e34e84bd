"""The per-slot optimiser: feasibility by independent recomputation, optimality against the
paper's Algorithm 2 and the benchmarks, the closed-form split, the exact reductions and the
rank-one construction."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
from scipy.special import ndtri

from gcs_bs.beamforming import BeamformingError, SlotOptimiser, SlotRequest
from gcs_bs.beamforming.conic import BeamConic
from gcs_bs.beamforming.geometry import (
    closed_form_alpha,
    rank_one_construction,
    reduce_channels,
    unitary_real_transform,
)
from gcs_bs.beamforming.problem import SlotProblem
from protocol.scenario_load import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore:Solution may be inaccurate")

SC = load_scenario()
BS, LINK = SC.base_station, SC.link


def _paper_check(d, pos, alt, eta, rate_req):
    """Recompute every constraint of p1 from the paper's formulas, independently of protocol.link."""
    k = len(pos)
    h = []
    for q in pos:
        d2 = (q[0] - BS.position_m[0]) ** 2 + (q[1] - BS.position_m[1]) ** 2 + (alt - BS.height_m) ** 2
        phi = math.acos((alt - BS.height_m) / math.sqrt(d2))
        a = np.exp(1j * 2 * math.pi * BS.spacing_wavelengths * np.arange(BS.n_antennas) * math.cos(phi))
        h.append(math.sqrt(BS.beta0 / d2) * a)
    s2, sp2 = BS.noise_w, BS.processing_noise_w
    W = [np.outer(w, w.conj()) for w in d.w]
    V = d.cov_w
    assert np.min(np.linalg.eigvalsh(V)) >= -1e-12 * max(1.0, np.abs(V).max())
    total = sum(np.real(np.trace(x)) for x in W) + np.real(np.trace(V))
    assert total <= BS.pmax_w * (1 + 1e-9)  # p1e, after the solver's round-off is scaled away
    for j in range(k):
        H = np.outer(h[j], h[j].conj())
        tr = lambda m, H=H: float(np.real(np.trace(m @ H)))  # noqa: E731
        sig = tr(W[j])
        inter = sum(tr(W[i]) for i in range(k) if i != j) + tr(V)
        a = d.alpha[j]
        gamma = a * sig / (a * (inter + s2) + sp2)
        p_e = eta * (1 - a) * (sig + inter + tr(V) * 0 + s2)
        if not d.served[j]:
            continue
        assert 0 <= a <= 1
        # SINR >= g_min to 1e-6 relative (solver tolerance 1e-8, margins of 1e-7 in the rows).
        assert gamma >= d.g_min[j] * (1 - 1e-6)
        v = 1 - (1 + gamma) ** -2
        rate = math.log2(1 + gamma) - math.sqrt(v / LINK.blocklength) * float(ndtri(1 - LINK.target_eps)) / math.log(2)
        assert rate >= rate_req * (1 - 1e-6) - 1e-9
        assert p_e >= LINK.pe_min_w * (1 - 1e-6)
        assert p_e == pytest.approx(d.harvested_w[j], rel=1e-9)


def _random_slots(n, seed, k=3):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        r = rng.uniform(40, 220, size=k)
        th = rng.uniform(0, 2 * np.pi, size=k)
        pos = np.column_stack([200 + r * np.cos(th), 200 + r * np.sin(th)])
        out.append((pos, float(rng.uniform(0.05, 0.7))))
    return out


@pytest.fixture(scope="module")
def opt():
    return SlotOptimiser(BS, LINK)


@pytest.mark.parametrize("scheme", ["exact", "paper", "fairness", "mrt", "random-ps"])
def test_decision_is_feasible_by_recomputation(opt, scheme):
    pos = np.array([[260.0, 230.0], [140.0, 300.0], [330.0, 80.0]])
    rate = 0.5
    req = SlotRequest.build(pos, 20.0, rate, [1.0, 2.0, 0.5], 0.8)
    d = opt.solve(req, scheme, rng=np.random.default_rng(5))
    if scheme == "mrt":  # MRT beams cannot null interference: UAS 3 is dropped, and says so
        assert np.array_equal(d.feasible, d.served) and np.sum(d.served) >= 1
    else:
        assert d.all_feasible, d.reason
    _paper_check(d, pos, 20.0, 0.8, rate)
    assert d.w.shape == (3, 6) and d.cov_w.shape == (6, 6)


def test_exact_reaches_paper_and_benchmarks_on_random_slots(opt):
    compared = 0
    for pos, rate in _random_slots(40, seed=11):
        req = SlotRequest.build(pos, 20.0, rate, 1.0, 0.8)
        ex = opt.solve(req, "exact")
        if not ex.all_feasible:
            continue
        pa = opt.solve(req, "paper")
        if not np.all(pa.served):
            continue
        _paper_check(ex, pos, 20.0, 0.8, rate)
        _paper_check(pa, pos, 20.0, 0.8, rate)
        mrt = opt.solve(req, "mrt")
        rps = opt.solve(req, "random-ps", rng=np.random.default_rng(compared))
        for other in (pa, mrt, rps):
            if np.all(other.served):
                # 1e-4 relative: the paper's SCA is a restriction of the exact SDP at equal alpha.
                assert ex.sum_harvested_w >= other.sum_harvested_w * (1 - 1e-4), other.scheme
        for dec in (ex, pa, mrt):
            hist = np.array(dec.objective_history)
            # Non-decreasing AO up to the solvers' relative tolerance (1e-8) and SCA round-off.
            assert np.all(np.diff(hist) >= -1e-6 * np.abs(hist[1:])), (dec.scheme, hist)
        compared += 1
        if compared == 20:
            break
    assert compared == 20


def test_closed_form_alpha_equals_cvxpy_p6():
    rng = np.random.default_rng(2)
    g = 2.4
    for _ in range(10):
        s = rng.uniform(50, 5e4)
        i = rng.uniform(1, s / (3 * g))
        eta, pe, n_p = 0.8, rng.uniform(1, 10), 1.0
        a = cp.Variable()
        cons = [a >= 0, a <= 1, a * s >= g * (a * i + n_p), eta * (1 - a) * (s + i) >= pe]
        cp.Problem(cp.Maximize(eta * (1 - a) * (s + i)), cons).solve(solver=cp.CLARABEL)
        alpha, ok = closed_form_alpha(
            np.array([s]), np.array([i]), np.array([g]), n_p, np.array([1 - pe / (eta * (s + i))])
        )
        assert ok[0]
        # Clarabel's interior point stops within 1e-8 of the optimum; 1e-6 absolute is the brief.
        assert float(a.value) == pytest.approx(float(alpha[0]), abs=1e-6)


def test_rank_one_construction_keeps_every_power():
    rng = np.random.default_rng(4)
    k, nt = 3, 6
    h = rng.normal(size=(k, nt)) + 1j * rng.normal(size=(k, nt))
    mats = []
    for _ in range(k + 1):
        x = rng.normal(size=(nt, nt)) + 1j * rng.normal(size=(nt, nt))
        mats.append(x @ x.conj().T)
    w, v = rank_one_construction(np.array(mats[:k]), mats[k], h, np.ones(k, bool))
    for j in range(k):
        H = np.outer(h[j], h[j].conj())
        tr = lambda m, H=H: np.real(np.trace(m @ H))  # noqa: E731
        sig0, sig1 = tr(mats[j]), tr(np.outer(w[j], w[j].conj()))
        int0 = sum(tr(mats[i]) for i in range(k + 1) if i != j)
        int1 = sum(tr(np.outer(w[i], w[i].conj())) for i in range(k) if i != j) + tr(v)
        assert sig1 == pytest.approx(sig0, rel=1e-9)
        assert int1 == pytest.approx(int0, rel=1e-9)
        assert sig1 + int1 == pytest.approx(sig0 + int0, rel=1e-9)
    tot0 = sum(np.real(np.trace(m)) for m in mats)
    tot1 = np.sum(np.abs(w) ** 2) + np.real(np.trace(v))
    assert tot1 == pytest.approx(tot0, rel=1e-9)
    assert np.min(np.linalg.eigvalsh(v)) >= -1e-9 * np.max(np.linalg.eigvalsh(v))


def test_real_transform_and_reduction_are_exact():
    for n in (5, 6):
        q = unitary_real_transform(n)
        np.testing.assert_allclose(q.conj().T @ q, np.eye(n), atol=1e-14)
    pos = np.array([[260.0, 230.0], [140.0, 300.0], [330.0, 80.0]])
    from protocol.link import channel_matrix

    h = channel_matrix(BS, pos, 20.0)
    red = reduce_channels(h, BS.pmax_w, BS.noise_w)
    ht = h * math.sqrt(red.scale)
    # Reduced real c_k reproduce every |h~_j^H h~_k| (the Gram matrix), to round-off.
    np.testing.assert_allclose(np.abs(red.c @ red.c.T), np.abs(ht.conj() @ ht.T), rtol=1e-10)
    # The fixed-alpha SDP: reduced real Clarabel problem == full complex cvxpy problem. Cases:
    # loose and tighter SINR targets, and an EH floor that binds (the harvest-optimal beam alone
    # misses it).
    eta, n_p = np.full(3, 0.8), 1.0
    on = np.ones(3, bool)
    nrm = red.norms2  # cvxpy rows divided by |h~_k|^2, as ours are, so both solve accurately
    H = [np.outer(x, x.conj()) for x in ht]
    conic = BeamConic("psd", 3, 3, False)
    for alpha, g, pe in (
        (np.array([0.01, 0.02, 0.05]), np.full(3, 1.2), LINK.pe_min_w / BS.noise_w),
        (np.array([0.3, 0.5, 0.4]), np.array([3.0, 2.0, 4.0]), 0.0),
        (np.array([0.2, 0.2, 0.2]), np.full(3, 2.0), 0.5 * np.min(red.c @ red.c.T)),
    ):
        problem = SlotProblem(h, red, g, eta, np.ones(3), np.zeros(3), n_p, pe, BS.pmax_w, BS.noise_w, on, on)
        res = conic.solve(problem, alpha)
        assert res.ok and res.y.shape == (4, 3, 3)  # Y_1..Y_3, Y_V
        ours = float(np.sum(eta * (1 - alpha) * (res.received.sum(axis=1) + 1)))
        W = [cp.Variable((6, 6), hermitian=True) for _ in range(4)]  # W_1..W_3, V
        rec = [[cp.real(cp.trace(H[j] @ W[b])) / nrm[j] for b in range(4)] for j in range(3)]
        cons = [x >> 0 for x in W] + [sum(cp.real(cp.trace(x)) for x in W) <= 1]
        for j in range(3):
            others = sum(rec[j][b] for b in range(4) if b != j)
            cons.append(alpha[j] * rec[j][j] >= g[j] * (alpha[j] * (others + 1 / nrm[j]) + n_p / nrm[j]))
            if pe > 0:
                cons.append(sum(rec[j]) + 1 / nrm[j] >= pe / (eta[j] * (1 - alpha[j])) / nrm[j])
        weight = eta * (1 - alpha) * nrm
        prob = cp.Problem(
            cp.Maximize(sum(weight[j] * (sum(rec[j]) + 1 / nrm[j]) for j in range(3)) / weight.sum()), cons
        )
        prob.solve(solver=cp.CLARABEL)
        assert prob.status in ("optimal", "optimal_inaccurate")  # the reference solver's own status
        # Gaps stop at 1e-8 relative, and our SINR/EH rows carry a 1e-7 relative margin: 1e-6.
        assert ours == pytest.approx(prob.value * weight.sum(), rel=1e-6)


def test_infeasible_slot_returns_a_report(opt):
    # UAS 1 near the BS, UAS 2 far away at a rate it cannot reach even alone at Pmax.
    pos = np.array([[220.0, 210.0], [500.0, 500.0]])
    req = SlotRequest.build(pos, 20.0, [0.5, 14.0], 1.0, 0.8)
    for scheme in ("exact", "paper", "mrt"):
        d = opt.solve(req, scheme)
        assert d.feasible[0] and d.served[0]
        assert not d.feasible[1] and not d.served[1]
        assert "too far" in d.reason[1]
        assert d.alpha[1] == 0 and np.allclose(d.w[1], 0)
        assert d.harvested_w[1] > 0  # still harvests the energy beams
    # Jointly infeasible: co-located UAS at a rate two streams cannot share.
    pos = np.array([[400.0, 400.0], [400.5, 400.0]])
    d = opt.solve(SlotRequest.build(pos, 20.0, 1.5, 1.0, 0.8), "exact")
    assert int(np.sum(d.feasible)) == 1 and "jointly infeasible" in " ".join(d.reason)


def test_warm_start_skips_iterations(opt):
    pos = np.array([[260.0, 230.0], [140.0, 300.0], [330.0, 80.0]])
    req = SlotRequest.build(pos, 20.0, 0.5, 1.0, 0.8)
    first = opt.solve(req, "exact")
    again = opt.solve(req, "exact", previous=first)
    # Same slot again from its own converged split: the AO has nothing left to gain.
    assert again.iterations <= first.iterations and again.all_feasible
    assert again.sum_harvested_w >= first.sum_harvested_w * (1 - 1e-6)


def test_warm_slots_probe_only_after_a_gain_or_every_interval():
    """Along a smooth flight the probing policy saves conic solves and loses (almost) nothing:
    the probes only ever keep an improvement, and a warm slot probes again after a gain or
    ``probe_interval`` slots. Tolerance: 1e-3 of the summed harvest (measured 1e-5 on the
    default flight); the solves are counted through each decision's solver statuses."""
    t = np.linspace(0.0, 6.0, 60)
    tracks = [
        np.column_stack([260.0 - 8 * t, 230.0 + 3 * t]),
        np.column_stack([140.0 + 6 * t, 300.0 - 5 * t]),
        np.column_stack([330.0 - 2 * t, 80.0 + 9 * t]),
    ]
    totals = {}
    for interval in (1, 10):
        opt = SlotOptimiser(BS, LINK, probe_interval=interval)
        previous, harvest, solves, ages = None, 0.0, 0, []
        for n in range(t.size):
            req = SlotRequest.build(np.array([tr[n] for tr in tracks]), 20.0, 0.5, 1.0, 0.8)
            previous = opt.solve(req, "exact", previous)
            assert previous.all_feasible
            harvest += previous.sum_harvested_w
            solves += len(previous.solver_status)
            ages.append(previous.probe_age)
        totals[interval] = (harvest, solves, ages)
    (h1, s1, a1), (h10, s10, a10) = totals[1], totals[10]
    assert h10 >= h1 * (1 - 1e-3)
    assert s10 < 0.8 * s1
    assert max(a10) <= 9 and max(a10) >= 1 and a1.count(0) >= a10.count(0)
    with pytest.raises(BeamformingError, match="probe_interval"):
        SlotOptimiser(BS, LINK, probe_interval=0)


def test_probes_after_a_converged_ao_end_the_slot():
    """When the AO has converged and every probe fails, it stops at the best split instead of
    taking one more AO step there (a step the stopping rule had already declined). Along a
    smooth flight probing every slot, a slot whose first iteration converged and whose probes
    (halve, double) gained nothing costs exactly 1 + 2 conic solves, counted by its solver
    statuses (the old rule took a fourth)."""
    t = np.linspace(0.0, 3.0, 30)
    tracks = [
        np.column_stack([260.0 - 8 * t, 230.0 + 3 * t]),
        np.column_stack([140.0 + 6 * t, 300.0 - 5 * t]),
        np.column_stack([330.0 - 2 * t, 80.0 + 9 * t]),
    ]
    opt = SlotOptimiser(BS, LINK, probe_interval=1)
    previous, checked = None, 0
    for n in range(t.size):
        previous = opt.solve(
            SlotRequest.build(np.array([tr[n] for tr in tracks]), 20.0, 0.5, 1.0, 0.8), "exact", previous
        )
        assert previous.all_feasible
        if n > 0 and previous.iterations == 1 and not previous.probe_gained:
            ao_solves = len(previous.solver_status) - previous.search_solves  # the split search's come last
            assert previous.probe_age == 0 and ao_solves == 3, (n, previous.solver_status)
            checked += 1
    assert checked >= t.size // 2


def test_the_split_gradient_is_the_value_functions_slope():
    """dF/dalpha from the fixed-alpha multipliers (envelope theorem, ``alpha_search``) equals
    central differences of the solved optimum F(alpha) (Clarabel: steps of 1e-3 relative, F
    smooth there and solved to ~1e-9), at splits 1.5x the optimum's on a slot of the default
    flight (UAS 1 near its destination, UAS 3 at 140 m: where warm starts stalled); the dual
    solver's multipliers give the same gradient (its solves are certified to a 1e-6 gap only,
    too coarse for differences)."""
    from gcs_bs.beamforming.alpha_search import harvest_gradient

    req = SlotRequest.for_scenario(SC, [(4.156, 2.763), (105.069, 95.540)], [0.4765625] * 2, 1.0, [1, 3])
    grads = {}
    for beam_solver in ("clarabel", "dual"):
        opt = SlotOptimiser(BS, LINK, beam_solver=beam_solver)
        prob, _ = opt.problem(req)
        conic = opt._conic("psd", 2, 2, False)
        alpha = SlotOptimiser(BS, LINK, beam_solver="clarabel").solve(req, "exact").alpha * 1.5

        def value(a, conic=conic, prob=prob):
            res = conic.solve(prob, a)
            assert res.ok
            return float(np.sum(prob.eta * (1 - a) * (res.received.sum(axis=1) + 1.0))), res

        _, res = value(alpha)
        grads[beam_solver] = harvest_gradient(prob, alpha, res.received, res.lam, res.nu)
        if beam_solver == "clarabel":
            for i in range(2):
                step = np.zeros(2)
                step[i] = 1e-3 * alpha[i]
                fd = (value(alpha + step)[0] - value(alpha - step)[0]) / (2 * step[i])
                assert grads[beam_solver][i] == pytest.approx(fd, rel=1e-2)
    assert grads["dual"] == pytest.approx(grads["clarabel"], rel=1e-2)
