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


def _check_dual_bound(data: DualData, cert) -> float:
    """The certificate's multipliers checked independently of the solver: x >= 0, B PSD and
    every served ``B - a_k lambda_k c_k c_k^T`` PSD (eigenvalues), so ``d(x)`` is an upper bound
    on the primal optimum by weak duality; returns ``d(x)`` recomputed."""
    lam, nu, mu = np.array(cert.lam), np.array(cert.nu), cert.mu
    assert np.all(lam >= 0) and np.all(nu >= 0) and mu > 0
    c = data.c
    bmat = mu * np.eye(c.shape[1]) + (c.T * (lam - nu - data.w)) @ c
    scale = np.max(np.abs(bmat))
    assert np.min(np.linalg.eigvalsh(bmat)) >= -1e-12 * scale
    for i in np.flatnonzero(data.served):
        assert np.min(np.linalg.eigvalsh(bmat - data.a[i] * lam[i] * np.outer(c[i], c[i]))) >= -1e-12 * scale
    return float(mu - lam @ data.b - nu @ data.e)


def _scaled_sinr(data: DualData, factor: float) -> DualData:
    """The same problem with every SINR target g_min scaled by ``factor`` (a = 1 + 1/g)."""
    import dataclasses

    g = 1.0 / np.where(data.served, data.a - 1.0, 1.0)
    return dataclasses.replace(data, a=np.where(data.served, 1.0 + 1.0 / (g * factor), 0.0))


def test_k32_nt64_near_the_feasibility_edge_certified_by_the_primal_dual_fallback():
    """K=32 on 64 antennas, at 90 % of the SINR level where the bench flight's first slot turns
    infeasible (clusters of nearly collinear ULA channels, cos > 0.999): the barrier path needs
    hundreds of Newton steps there, the primal-dual method ~40 iterations. The certificate is
    checked independently of the solver (a Clarabel solve of this size takes ~30 s): the primal
    recomputed from the blocks is feasible, the certificate's multipliers are dual feasible
    (eigenvalues), and the two objectives are within the gap, which proves optimality to 1e-6."""
    from gcs_bs.beamforming.dual_barrier import _feasible
    from gcs_bs.beamforming.dual_pd import primal_dual
    from lawn_swipt.bench.slot import _flight

    sc, start, _, rate = _flight(32, 64, 7)
    req = SlotRequest.for_scenario(sc, start, rate, uas_ids=[sc.uas[i % len(sc.uas)].id for i in range(32)])
    problem, _ = SlotOptimiser(sc.base_station, sc.link).problem(req)
    c = problem.red.c
    cos = np.abs((c / np.linalg.norm(c, axis=1)[:, None]) @ (c / np.linalg.norm(c, axis=1)[:, None]).T)
    assert np.max(cos - np.eye(32)) > 0.999  # the degenerate geometry this case is about
    data = _scaled_sinr(dual_data(problem, np.where(problem.served, 0.5, 0.0)), 0.9)
    dual = _Dual(data)
    x0 = _feasible(dual, _cold_start(dual))
    res = primal_dual(dual, x0, 1e-3)
    assert res.status == "converged" and res.iterations <= 60
    sol = solve_dual(data, budget=60)  # the barrier stalls in 60 steps: the primal-dual path certifies
    cert = sol.certificate
    assert cert.ok, cert
    p_val = _check_primal(data, sol.y, RESIDUAL_TOL)
    d_val = _check_dual_bound(data, cert)
    assert d_val == pytest.approx(cert.dual_objective, rel=1e-12)
    assert p_val <= d_val * (1 + 1e-12) and (d_val - p_val) <= GAP_TOL * d_val
    w_phys = lift(sol.y[:32], problem.red, problem.pmax_w)
    assert np.all(numerical_rank(w_phys)[problem.served] == 1)


def test_more_uas_than_antennas_infeasible_proved_without_nan_and_feasible_matches_clarabel():
    """K=20 on Nt=6 (the 'gap nan' case): at SE 0.2 the dual proves infeasibility, with a
    certificate that carries inf where there is no primal (never nan) and a dual point checked
    independently; at SE 0.05 the same geometry is feasible and agrees with Clarabel."""
    import math

    problem, alpha = _problem(20, 6, 0, se=0.2)
    data = dual_data(problem, alpha)
    cert = solve_dual(data).certificate
    assert cert.status == "infeasible"
    values = (cert.gap_rel, cert.residual_rel, cert.dual_objective, cert.primal_objective, cert.mu, *cert.lam, *cert.nu)
    assert not any(math.isnan(v) for v in values)
    assert cert.gap_rel == math.inf and cert.primal_objective == -math.inf
    assert _check_dual_bound(data, cert) < 0  # a dual-feasible point below 0 <= any primal value
    problem, alpha = _problem(20, 6, 0, se=0.05)
    data = dual_data(problem, alpha)
    sol = solve_dual(data)
    assert sol.certificate.ok, sol.certificate
    ref = BeamConic("psd", 20, problem.red.c.shape[1], False).solve(problem, alpha)
    assert ref.ok
    p_ref = float(data.w @ ref.received.sum(axis=1))
    assert abs(_check_primal(data, sol.y, RESIDUAL_TOL) - p_ref) <= (GAP_TOL + 1e-7) * p_ref


def test_degenerate_channels_collinear_and_duplicated_uas_match_clarabel():
    """Two UAS on exactly collinear channels (one 3 dB weaker) and a third duplicated: the
    channel matrix is rank deficient, the dual's multipliers of the pair are coupled; the
    certified solve agrees with Clarabel and its beams are rank one."""
    from gcs_bs.beamforming.geometry import reduce_channels

    problem, alpha = _problem(4, 8, 21, se=0.05)
    bs = with_overrides(SC, {"base_station.n_antennas": 8}).base_station
    h = problem.h.copy()
    h[1] = h[0] / np.sqrt(2.0)
    h[3] = h[2]
    red = reduce_channels(h, bs.pmax_w, bs.noise_w)
    degenerate = problem.__class__(**{**problem.__dict__, "h": h, "red": red})
    assert np.linalg.matrix_rank(red.c, tol=1e-9 * np.abs(red.c).max()) < 4
    data = dual_data(degenerate, alpha)
    sol = solve_dual(data)
    ref = BeamConic("psd", 4, red.c.shape[1], False).solve(degenerate, alpha)
    if not ref.ok:
        assert sol.certificate.status == "infeasible" or ref.status != "PrimalInfeasible"
        return
    assert sol.certificate.ok, sol.certificate
    p_ref = float(data.w @ ref.received.sum(axis=1))
    assert abs(_check_primal(data, sol.y, RESIDUAL_TOL) - p_ref) <= (GAP_TOL + 1e-7) * p_ref


def test_failed_certificate_falls_back_to_clarabel_and_is_counted():
    """A dual solve that runs out of its Newton budget (2 steps from the cold start, and 2
    primal-dual iterations) is not certified: the slot's solve is Clarabel's, the fallback is
    counted in the slot summary and the run total, and the failed certificate has no nan."""
    problem, alpha = _problem(3, 6, 5)
    data = dual_data(problem, alpha)
    cert = solve_dual(data, budget=2).certificate
    assert cert.status == "failed" and not cert.ok
    assert cert.gap_rel == float("inf") and cert.residual_rel == float("inf")
    log = CertificateLog()
    conic = DualConic(3, problem.red.c.shape[1], log, budget=2)
    res = conic.solve(problem, alpha)
    assert res.ok and res.status != "Dual"
    ref = BeamConic("psd", 3, problem.red.c.shape[1], False).solve(problem, alpha)
    np.testing.assert_allclose(res.received, ref.received, rtol=1e-9, atol=0)  # the Clarabel path's answer
    summary = log.summary()
    assert summary is not None and summary.solves == 1 and summary.fallbacks == 1 and summary.method == "clarabel"
    assert summary.gap_rel is None and log.fallbacks_total == 1


def test_bench_slot_json_has_both_solvers_and_every_timed_solve_certified(tmp_path, capsys):
    """``bench slot --no-large --slots 3 --json``: the dual and Clarabel timed on the same
    problems, wall and CPU percentiles, the certificate counted on every timed solve."""
    import argparse
    import json

    from lawn_swipt.bench import slot

    parser = argparse.ArgumentParser()
    slot.add_arguments(parser)
    out = tmp_path / "slot.json"
    assert slot.run(parser.parse_args(["--no-large", "--slots", "3", "--json", str(out)])) == 0
    (case,) = json.loads(out.read_text())["cases"]
    assert (case["k"], case["nt"]) == (3, 6) and case["target_p50_ms"] == 0.3
    timed = case["dual_solve_ms"]["n"]
    assert timed == 2 == case["clarabel_solve_cpu_ms"]["n"]  # slot 1's cold start is not timed
    assert case["certified"] + case["infeasible"] + case["fallbacks"] == timed
    assert case["max_gap_rel"] <= GAP_TOL and case["max_residual_rel"] <= RESIDUAL_TOL
    assert case["speedup_cpu"] > 0 and case["dual_solve_cpu_ms"]["p50"] > 0
    assert "K=3 Nt=6" in capsys.readouterr().out


def test_infeasible_k32_is_decided_by_the_min_power_test_without_clarabel():
    """K=32 on 64 antennas, a fixed split whose SINR rows alone need more than Pmax (the
    minimum-power test's lower bound 1.007): with the dual's budget cut to 2 steps (so it
    cannot decide) the solve is the min-power test's infeasibility proof, no Clarabel solve
    runs, and the proof is checked here independently by weak duality: for any ``Y_k, S``
    with ``tr S <= 1`` meeting the rows, ``sum lam_k b_k <= tr S - sum_k tr(Y_k B_k) <=
    1 + eps`` with ``B_k = I + sum_j lam_j c_j c_j^T - a_k lam_k c_k c_k^T`` and
    ``-eps`` the least eigenvalue of the ``B_k`` (``tr Y_k <= tr S <= 1``), so ``lam.b > 1 +
    eps`` excludes every feasible point. Then a feasible K=32 problem with the dual capped
    the same way is not handed to Clarabel either (above CLARABEL_MAX_K), counted."""
    from gcs_bs.beamforming.dual_conic import CLARABEL_MAX_K

    problem, alpha = _problem(32, 64, 1, 0.2)
    data = dual_data(problem, alpha)
    assert int(np.sum(data.served)) == 32 > CLARABEL_MAX_K
    log = CertificateLog()
    conic = DualConic(32, problem.red.c.shape[1], log, budget=2)
    res = conic.solve(problem, alpha)
    assert not res.ok and res.status == "MinPowerInfeasible"
    summary = log.summary()
    assert summary is not None and summary.method == "minpower-infeasible"
    assert summary.infeasible == 1 and summary.fallbacks == 0 and log.fallbacks_total == 0
    lam = np.array(summary.lam)
    assert np.all(lam >= 0) and np.all(lam[~data.served] == 0)
    c = data.c
    b_mat = np.eye(c.shape[1]) + (c.T * lam) @ c
    eps = 0.0
    for k in np.flatnonzero(data.served):
        bk = b_mat - data.a[k] * lam[k] * np.outer(c[k], c[k])
        eps = max(eps, -float(np.min(np.linalg.eigvalsh(bk))))
    assert float(lam @ data.b) > 1.0 + eps
    # the same problem with the rows made easier (rate 0.02 bit/use): feasible, and with the
    # dual unable to certify it the solve returns uncertified instead of a minute of Clarabel
    easy, alpha_e = _problem(32, 64, 1, 0.02)
    res = conic.solve(easy, alpha_e)
    assert not res.ok and res.status == "DualUncertified"
    summary = log.summary()
    assert summary is not None and summary.method == "uncertified" and log.fallbacks_total == 1


def test_primal_dual_points_hand_over_at_each_gap_and_the_polish_certifies():
    """The primal-dual method yields one point a handover gap (decreasing, each within its
    target, one run: the iterations only grow), its first point is :func:`primal_dual`'s for
    that target; on the K=32 near-edge slot (where the barrier's cold centring stalls) the
    solve asks the caller's cheaper infeasibility proof once before the method, and certifies
    when the proof says no; a well-conditioned K=3 solve never asks."""
    from gcs_bs.beamforming.dual_barrier import _feasible
    from gcs_bs.beamforming.dual_pd import primal_dual, primal_dual_points
    from lawn_swipt.bench.slot import _flight

    sc, start, _, rate = _flight(32, 64, 7)
    req = SlotRequest.for_scenario(sc, start, rate, uas_ids=[sc.uas[i % len(sc.uas)].id for i in range(32)])
    problem, _ = SlotOptimiser(sc.base_station, sc.link).problem(req)
    data = _scaled_sinr(dual_data(problem, np.where(problem.served, 0.5, 0.0)), 0.9)
    dual = _Dual(data)
    x0 = _feasible(dual, _cold_start(dual))
    gaps = (1e-2, 1e-4, 1e-6)
    points = list(primal_dual_points(dual, x0, gaps))
    assert [p.status for p in points] == ["converged"] * 3
    assert [p.iterations for p in points] == sorted(p.iterations for p in points)
    for p, gap in zip(points, gaps, strict=True):
        assert dual.degree * p.mu <= gap * abs(float(dual.cost @ p.x))
    first = primal_dual(dual, x0, gaps[0])
    assert first.iterations == points[0].iterations and np.array_equal(first.x, points[0].x)
    asked = []
    sol = solve_dual(data, proved_infeasible=lambda: asked.append(1) is not None)
    assert asked == [1] and sol.certificate.ok, sol.certificate
    small, alpha = _problem(3, 6, 0)
    sol = solve_dual(dual_data(small, alpha), proved_infeasible=lambda: asked.append(2) is not None)
    assert asked == [1] and sol.certificate.ok
