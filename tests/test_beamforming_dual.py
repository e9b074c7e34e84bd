"""The structured fixed-alpha dual solver (gcs_bs.beamforming.dual): its derivatives, its
certificate recomputed independently, agreement with the Clarabel path, rank one,
infeasibility proved by a dual point, warm starts and the optimiser's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bs.beamforming import SlotOptimiser, SlotRequest
from gcs_bs.beamforming.conic import BeamConic
from gcs_bs.beamforming.dual import GAP_TOL, RESIDUAL_TOL, DualData, _cold_start, _Dual, dual_data, solve_dual
from gcs_bs.beamforming.dual_conic import CertificateLog, DualConic
from gcs_bs.beamforming.geometry import lift, numerical_rank
from protocol.link import required_rate
from protocol.scenario_load import load_scenario, with_overrides

pytestmark = pytest.mark.filterwarnings("ignore:Solution may be inaccurate")

SC = load_scenario()


def _problem(k: int, nt: int, seed: int, se: float = 0.2):
    """A slot of ``k`` UAS at random positions for an ``nt``-antenna BS (the real ULA channels)."""
    sc = with_overrides(SC, {"base_station.n_antennas": nt})
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 500, size=(k, 2))
    rate = required_rate(0.0, 0, sc.link.blocklength, se)
    req = SlotRequest.for_scenario(sc, pos, rate, uas_ids=[sc.uas[i % len(sc.uas)].id for i in range(k)])
    opt = SlotOptimiser(sc.base_station, sc.link)
    problem, _ = opt.problem(req)
    alpha = np.where(problem.served, rng.uniform(0.2, 0.8, size=k), 0.0)
    return problem, alpha


def _check_primal(data: DualData, y: np.ndarray, tol: float) -> float:
    """Every row recomputed from the blocks: PSD, power, SINR, EH; returns the objective."""
    k = data.c.shape[0]
    assert np.min(np.linalg.eigvalsh(y)) >= -1e-12 * np.max(np.abs(y))
    rec = np.einsum("kr,brs,ks->kb", data.c, y, data.c)
    total = rec.sum(axis=1)
    assert np.sum(np.trace(y, axis1=1, axis2=2)) <= 1.0 + tol
    for i in range(k):
        if data.served[i]:
            assert data.a[i] * rec[i, i] - total[i] >= data.b[i] * (1.0 - tol)
        if data.eh[i]:
            assert total[i] >= data.e[i] - tol * max(abs(data.e[i]), 1.0)
    return float(data.w @ total)


def test_gradient_and_hessian_match_finite_differences():
    problem, alpha = _problem(4, 6, 1)
    problem = problem.__class__(**{**problem.__dict__, "eh_active": np.ones(4, bool)})
    dual = _Dual(dual_data(problem, alpha))
    x = _cold_start(dual) * np.linspace(1.0, 1.3, dual.n)
    t = 0.3
    ev = dual.evaluate(x, t)
    assert ev is not None
    grad, hess = dual.newton(x, t, ev)
    for i in range(dual.n):
        dx = np.zeros(dual.n)
        dx[i] = 1e-4 * x[i]
        plus, minus = dual.evaluate(x + dx, t), dual.evaluate(x - dx, t)
        # central differences, h = 1e-4 x_i: truncation O(h^2) ~ 1e-8 relative, round-off 1e-16 |f| / h
        assert (plus.f - minus.f) / (2 * dx[i]) == pytest.approx(grad[i], rel=1e-5, abs=1e-6 * np.abs(grad).max())
        col = (dual.newton(x + dx, t, plus)[0] - dual.newton(x - dx, t, minus)[0]) / (2 * dx[i])
        np.testing.assert_allclose(col, hess[:, i], rtol=1e-5, atol=1e-6 * np.abs(hess).max())


CASES = [(1, 2), (2, 2), (3, 6), (4, 8), (6, 12), (8, 16), (12, 24), (16, 32), (16, 8), (5, 32)]


@pytest.mark.parametrize(("k", "nt"), CASES)
def test_matches_clarabel_with_certificate_and_rank_one(k, nt):
    problem, alpha = _problem(k, nt, 100 + k * nt)
    data = dual_data(problem, alpha)
    sol = solve_dual(data)
    ref = BeamConic("psd", k, problem.red.c.shape[1], False).solve(problem, alpha)
    if not ref.ok:
        # Clarabel's own failure (NumericalError at K > Nt) leaves nothing to compare; a proof
        # of infeasibility must be matched by the dual's own proof.
        assert sol.certificate.status == "infeasible" or ref.status != "PrimalInfeasible"
        return
    cert = sol.certificate
    assert cert.ok, cert
    assert cert.gap_rel <= GAP_TOL and cert.residual_rel <= RESIDUAL_TOL
    p_dual = _check_primal(data, sol.y, RESIDUAL_TOL)
    p_ref = float(data.w @ ref.received.sum(axis=1))
    # both within their gaps of the same optimum: ours <= 1e-6 (certified), Clarabel's 1e-8
    # relative on its scaled objective, plus its 1e-8 feasibility tolerance on the rows.
    assert abs(p_dual - p_ref) <= (GAP_TOL + 1e-7) * p_ref
    assert p_dual <= cert.dual_objective * (1 + 1e-12)  # weak duality on the recomputed primal
    # rank one: every served W_k is rank one along B^-1 h_k (reduced: along u_k = B^-1 c_k)
    w_phys = lift(sol.y[:k], problem.red, problem.pmax_w)
    ranks = numerical_rank(w_phys)
    assert np.all(ranks[problem.served] == 1)


def _threshold_scale(problem, alpha):
    """The factor on g_min where the fixed-alpha problem turns infeasible (bisection, Clarabel)."""
    k, r = problem.red.c.shape
    conic = BeamConic("psd", k, r, False)
    lo, hi = 1.0, 2.0
    while conic.solve(problem.__class__(**{**problem.__dict__, "g_min": problem.g_min * hi}), alpha).ok:
        lo, hi = hi, hi * 2
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        ok = conic.solve(problem.__class__(**{**problem.__dict__, "g_min": problem.g_min * mid}), alpha).ok
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


@pytest.mark.parametrize(("k", "nt"), [(3, 6), (8, 16)])
def test_near_infeasible_solved_and_infeasible_proved(k, nt):
    problem, alpha = _problem(k, nt, 7 + k)
    scale = _threshold_scale(problem, alpha)
    # 1 % inside the threshold (closer, the path needs hundreds of Newton steps and the slot
    # falls back to Clarabel; test_dual_conic_falls_back_and_counts covers that path)
    near = problem.__class__(**{**problem.__dict__, "g_min": problem.g_min * scale * (1 - 1e-2)})
    data = dual_data(near, alpha)
    sol = solve_dual(data)
    assert sol.certificate.ok, sol.certificate
    _check_primal(data, sol.y, RESIDUAL_TOL)
    far = problem.__class__(**{**problem.__dict__, "g_min": problem.g_min * scale * 1.5})
    data = dual_data(far, alpha)
    sol = solve_dual(data)
    cert = sol.certificate
    assert cert.status == "infeasible"
    # the certificate, checked independently: a dual-feasible point (B PSD, every B - a_k
    # lambda_k c_k c_k^T PSD, multipliers >= 0) with a negative dual objective; for a feasible
    # primal the objective would be >= the primal optimum >= 0 (weak duality).
    lam, nu, mu = np.array(cert.lam), np.array(cert.nu), cert.mu
    assert np.all(lam >= 0) and np.all(nu >= 0) and mu > 0
    c = data.c
    bmat = mu * np.eye(c.shape[1]) + (c.T * (lam - nu - data.w)) @ c
    assert np.min(np.linalg.eigvalsh(bmat)) >= 0
    for i in range(k):
        assert np.min(np.linalg.eigvalsh(bmat - data.a[i] * lam[i] * np.outer(c[i], c[i]))) >= -1e-12 * mu
    d_val = mu - lam @ data.b - nu @ data.e
    assert d_val < 0 and d_val == pytest.approx(cert.dual_objective, rel=1e-12)


def test_warm_start_from_a_nearby_problem():
    problem, alpha = _problem(6, 12, 3)
    first = solve_dual(dual_data(problem, alpha))
    assert first.certificate.ok and first.start is not None
    moved = alpha * 1.02
    warm = solve_dual(dual_data(problem, moved), first.start)
    cold = solve_dual(dual_data(problem, moved))
    assert warm.certificate.ok and cold.certificate.ok
    assert warm.certificate.primal_objective == pytest.approx(cold.certificate.primal_objective, rel=2 * GAP_TOL)


def test_dual_conic_falls_back_and_counts():
    """A problem outside the dual's domain (a served split of 1) goes to Clarabel, counted."""
    problem, alpha = _problem(3, 6, 5)
    log = CertificateLog()
    conic = DualConic(3, problem.red.c.shape[1], log)
    res = conic.solve(problem, alpha)
    assert res.ok and res.status == "Dual"
    bad = alpha.copy()
    bad[np.flatnonzero(problem.served)[0]] = 1.0
    res = conic.solve(problem, bad)
    assert res.status != "Dual"
    summary = log.summary()
    assert summary is not None and summary.solves == 2 and summary.fallbacks == 1 and summary.method == "clarabel"
    assert log.fallbacks_total == 1


def test_optimiser_uses_the_dual_and_agrees_with_clarabel_along_a_flight():
    """exact with the dual solver beside exact with Clarabel on 20 warm-started slots."""
    sc = SC
    rng = np.random.default_rng(11)
    start = np.array([[500.0, 230.0], [100.0, 500.0], [400.0, 500.0]])
    heading = rng.uniform(0, 2 * np.pi, size=3)
    vel = 10.0 * np.column_stack([np.cos(heading), np.sin(heading)])
    rate = required_rate(0.0, 0, sc.link.blocklength, sc.link.se_threshold_bps_hz)
    dual = SlotOptimiser(sc.base_station, sc.link)
    clar = SlotOptimiser(sc.base_station, sc.link, beam_solver="clarabel")
    prev_d = prev_c = None
    for n in range(20):
        req = SlotRequest.for_scenario(sc, np.clip(start + vel * n * sc.control.dt_s, 0, 500), rate)
        prev_d = dual.solve(req, "exact", prev_d)
        prev_c = clar.solve(req, "exact", prev_c)
        cert = prev_d.certificate
        assert cert is not None and cert.fallbacks == 0 and cert.method in ("dual", "dual-infeasible")
        assert cert.gap_rel is not None and cert.gap_rel <= GAP_TOL
        assert prev_c.certificate is None
        assert np.array_equal(prev_d.feasible, prev_c.feasible)
        # the AO stops on 1e-4 warm gains and its split follows the solver's row slacks, which
        # differ within the two solvers' tolerances: the harvest agrees to a few 1e-4
        assert prev_d.sum_harvested_w == pytest.approx(prev_c.sum_harvested_w, rel=2e-3)
        assert np.all(prev_d.sdp_rank[prev_d.served] == 1)


def test_recorded_slots_certified_in_the_log_and_match_clarabel(tmp_path):
    """A short recorded SITL flight (real processes, UDP, MCAP): every decision record carries
    a certificate without fallback, and each recorded slot's fixed-alpha problem (its logged
    estimates, rates and split) solved by the dual agrees with Clarabel within the gap."""
    import subprocess
    import sys

    from logs import open_run
    from logs.records import DecisionRecord

    out = tmp_path / "run"
    res = subprocess.run(
        [sys.executable, "-m", "lawn_swipt.cli", "run", "--duration", "2", "--out", str(out), "--seed", "7"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert res.returncode == 0, res.stderr
    run = open_run(out)
    decisions = run.records(DecisionRecord, "gcs")
    assert decisions
    opt = SlotOptimiser(SC.base_station, SC.link)
    for d in decisions:
        cert = d.beamforming.certificate
        assert cert is not None and cert.fallbacks == 0 and not cert.fallback
        assert cert.gap_rel is not None and cert.gap_rel <= GAP_TOL and cert.residual_rel <= RESIDUAL_TOL
        assert len(cert.lam) == len(d.uas) and cert.mu is not None and cert.mu > 0
        req = SlotRequest.for_scenario(
            SC,
            [(u.estimate.x_m, u.estimate.y_m) for u in d.uas],
            [u.rate_req_bits_per_use for u in d.uas],
            1.0,
            [u.id for u in d.uas],
        )
        problem, _ = opt.problem(req)
        alpha = np.where(problem.served, [u.alpha for u in d.uas], 0.0)
        data = dual_data(problem, alpha)
        sol = solve_dual(data)
        ref = BeamConic("psd", problem.n_uas, problem.red.c.shape[1], False).solve(problem, alpha)
        assert sol.certificate.ok and ref.ok
        p_ref = float(data.w @ ref.received.sum(axis=1))
        assert abs(_check_primal(data, sol.y, RESIDUAL_TOL) - p_ref) <= (GAP_TOL + 1e-7) * p_ref
