"""Linearisation, prediction matrices, the OSQP MPC against an independent cvxpy/Clarabel solve."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bs.control import LqrController, MpcController, MpcOptions, PidController, make_controller
from gcs_bs.control.horizon import BLOCK_SLOTS, HorizonModels
from gcs_bs.control.linearise import discretise, jacobians, stabilizability_rate_bits
from gcs_bs.control.prediction import augment, prediction_matrices, quadratic_cost, stacked_weights
from gcs_bs.control.synthetic import arc_reference, concat_references
from protocol.scenario_load import load_scenario, with_overrides
from uas_sim.dynamics import kinematics_rhs


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-np.pi, np.pi), v=st.floats(1.0, 20.0), u1=st.floats(-4, 4), u2=st.floats(-4, 4))
def test_jacobians_equal_central_differences(theta, v, u1, u2):
    x, u = np.array([3.0, -2.0, theta, v]), np.array([u1, u2])
    a, b = jacobians(x, u)
    # Central differences: truncation h^2 |f'''| / 6 and round-off ~ eps |f| / h. With h = 1e-5
    # (about eps^(1/3)) and |f'''| < ~10 (v >= 1, |u| <= 4) both are < 1e-9, far below 1e-6.
    h = 1e-5
    fd_a = np.column_stack([(kinematics_rhs(x + h * e, u) - kinematics_rhs(x - h * e, u)) / (2 * h) for e in np.eye(4)])
    fd_b = np.column_stack([(kinematics_rhs(x, u + h * e) - kinematics_rhs(x, u - h * e)) / (2 * h) for e in np.eye(2)])
    assert np.allclose(a, fd_a, atol=1e-6, rtol=0)
    assert np.allclose(b, fd_b, atol=1e-6, rtol=0)


def test_stabilizability_rate_zero_straight_positive_in_turns():
    a, b = jacobians(np.array([0, 0, 0.4, 10.0]), np.zeros(2))
    assert stabilizability_rate_bits(discretise(a, b, 0.1)[0]) == 0.0
    ref = arc_reference((0, 0), 0.0, 10.0, 0.3, 5, 0.1)
    a, b = jacobians(ref.state[2], ref.u[2])
    ad = discretise(a, b, 0.1)[0]
    eig = np.abs(np.linalg.eigvals(ad))
    expected = float(np.sum(np.maximum(0.0, np.log2(eig))))
    assert stabilizability_rate_bits(ad) == pytest.approx(expected)
    assert stabilizability_rate_bits(ad) >= 0.0


def test_time_invariant_prediction_matches_paper_s_and_t():
    a, b = jacobians(np.array([0, 0, 0.7, 8.0]), np.array([0.5, -1.0]))
    ad, bd = discretise(a, b, 0.1)
    ah, bh = augment(ad, bd)
    nc = 6
    s, t = prediction_matrices(np.repeat(ah[None], nc, 0), np.repeat(bh[None], nc, 0))
    d = np.hstack([np.eye(4), np.zeros((4, 2))])
    for j in range(nc + 1):
        assert np.allclose(s[4 * j : 4 * j + 4], d @ np.linalg.matrix_power(ah, j))
        for i in range(nc):
            block = t[4 * j : 4 * j + 4, 2 * i : 2 * i + 2]
            want = d @ np.linalg.matrix_power(ah, j - 1 - i) @ bh if i < j else np.zeros((4, 2))
            assert np.allclose(block, want, atol=1e-14)


def test_time_varying_prediction_equals_recursion():
    ref = concat_references(arc_reference((0, 0), 0.2, 9.0, 0.25, 8, 0.1), -0.3, 8)
    nc = 12
    a, b = jacobians(ref.state[:nc], ref.u[:nc])
    ah, bh = augment(*discretise(a, b, 0.1))
    s, t = prediction_matrices(ah, bh)
    rng = np.random.default_rng(0)
    x_hat, du = rng.normal(size=6), rng.normal(size=2 * nc)
    y = s @ x_hat + t @ du
    x = x_hat.copy()
    for j in range(nc):
        x = ah[j] @ x + bh[j] @ du[2 * j : 2 * j + 2]
        assert np.allclose(y[4 * (j + 1) : 4 * (j + 2)], x[:4], atol=1e-12)


@pytest.mark.parametrize("time_varying", [True, False])
def test_block_horizon_models_equal_the_per_slot_construction(time_varying):
    """The batched, cached reference-only QP data of a slot equals building it for that slot
    alone (Reference.window, jacobians, prediction_matrices, quadratic_cost), at block edges and
    past the end of the reference (where the window holds the last sample and u_ref is 0)."""
    ref = concat_references(arc_reference((0, 0), 0.2, 9.0, 0.25, 30, 0.1), -0.3, 20)
    nc, dt, vmin = 8, 0.1, 1.0
    q_hat, r_hat = stacked_weights(np.diag([2.0, 2.0, 0.5, 0.3]), np.diag([0.1, 0.2]), np.diag([5.0, 5, 1, 1]), nc)
    models = HorizonModels(nc, dt, vmin, q_hat, r_hat, time_varying)
    rng = np.random.default_rng(3)
    for n in (0, 1, BLOCK_SLOTS - 1, BLOCK_SLOTS, len(ref) - nc, len(ref) - 2, len(ref) + 3, 2):
        m = models.model(ref, n)
        states, u_ref = ref.window(n, nc + 1)
        lin_x, lin_u = (
            (states[:nc], u_ref[:nc]) if time_varying else (np.repeat(states[:1], nc, 0), np.repeat(u_ref[:1], nc, 0))
        )
        s, t = prediction_matrices(*augment(*discretise(*jacobians(lin_x, lin_u, vmin), dt)))
        x_hat = rng.normal(size=6)
        p, q, const = quadratic_cost(s, t, x_hat, q_hat, r_hat)
        assert np.array_equal(m.states, states) and np.array_equal(m.u_ref, u_ref)
        # batched and 2-D matrix products may sum in different orders: agreement to round-off
        for got, want in ((m.s, s), (m.t, t), (m.p, p), (m.g @ x_hat, q), (m.k_free @ x_hat, -np.linalg.solve(p, q))):
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(want).max()))
        assert float(x_hat @ m.h @ x_hat) == pytest.approx(const, rel=1e-12, abs=1e-12)


def _cvxpy_solve(qp):
    """Independent solve of the slot QP from its paper ingredients (Clarabel, tight tolerances)."""
    nd = qp.t.shape[1]
    du = cp.Variable(nd)
    y = qp.s @ qp.x_hat + qp.t @ du
    cost = cp.quad_form(y, cp.psd_wrap(qp.q_hat)) + cp.quad_form(du, cp.psd_wrap(qp.r_hat))
    cons = [du >= qp.du_lo, du <= qp.du_hi, qp.c @ du >= qp.cu_lo, qp.c @ du <= qp.cu_hi]
    slack = None
    live = np.isfinite(qp.ko_lo)
    if qp.n_slack:
        slack = cp.Variable(qp.n_slack)
        cons.append(slack >= 0)
        cost = cost + qp.slack_penalty * cp.sum(slack) + qp.slack_quadratic * cp.sum_squares(slack)
        if live.any():
            pick = np.zeros((qp.ko_a.shape[0], qp.n_slack))
            pick[np.arange(qp.ko_a.shape[0]), qp.ko_slack] = 1.0
            cons.append(qp.ko_a[live] @ du + pick[live] @ slack >= qp.ko_lo[live])
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == cp.OPTIMAL
    return du.value


def _check_against_cvxpy(sc, ctrl, ref, estimates):
    lim = ctrl.limits
    bound_hits = 0
    for n, x in estimates:
        u_prev = ctrl.u_prev if ctrl.u_prev is not None else ref.input_at(n)
        cmd = ctrl.step(x, n, ref)
        qp = ctrl.last_qp
        z = ctrl.last_solution[: qp.t.shape[1]]
        # OSQP at eps 1e-8 (polished when a constraint binds) vs Clarabel at 1e-12: in dU the QP
        # is strongly convex (Hessian eigenvalues >= 2 lambda_min(R) = 2), so a residual of
        # ~1e-8 moves the minimiser by ~1e-8 / 2 times the constraint scaling; measured <= 2e-6
        # even with an active slack (where polishing can fail); assert 1e-5.
        assert np.allclose(z, _cvxpy_solve(qp), atol=1e-5, rtol=0)
        # applied increments and inputs along the whole plan respect both boxes (1e-6: ADMM's
        # primal residual is below eps_abs + eps_rel |Az| ~ 1e-6 at these magnitudes)
        du_applied = z.reshape(-1, 2) + np.vstack([np.zeros(2), np.diff(qp.u_ref, axis=0)])
        u_plan = qp.u_ref + qp.u_tilde_prev + np.cumsum(z.reshape(-1, 2), axis=0)
        assert np.all(du_applied >= lim.du_min_mps2 - 1e-6) and np.all(du_applied <= lim.du_max_mps2 + 1e-6)
        assert np.all(u_plan >= lim.u_min_mps2 - 1e-6) and np.all(u_plan <= lim.u_max_mps2 + 1e-6)
        assert np.all(cmd.delta_u >= lim.du_min_mps2 - 1e-12) and np.all(cmd.delta_u <= lim.du_max_mps2 + 1e-12)
        assert np.allclose(cmd.u, u_prev + cmd.delta_u)
        bound_hits += int(
            np.any(
                np.isclose(du_applied, lim.du_min_mps2, atol=1e-6) | np.isclose(du_applied, lim.du_max_mps2, atol=1e-6)
            )
        )
    return bound_hits


@pytest.mark.parametrize("horizon", [10, 20])
def test_osqp_solution_equals_independent_solve_and_respects_bounds(horizon):
    sc = load_scenario()
    ref = concat_references(arc_reference((60.0, 250.0), 0.0, 10.0, 0.0, 40, 0.1), 0.35, 80)
    ctrl = MpcController(sc, MpcOptions(horizon=horizon, keep_out=False))
    rng = np.random.default_rng(3)
    # large initial errors make the increment bounds bind; later slots test warm-started updates
    estimates = [(n, ref.state[n] + rng.normal(0, [4.0, 4.0, 0.3, 2.0])) for n in range(0, 60, 3)]
    assert _check_against_cvxpy(sc, ctrl, ref, estimates) > 0


def test_keep_out_rows_equal_independent_solve_near_an_nfz():
    sc = load_scenario()
    zone = sc.nfz[0]  # NFZ1, static, radius 30 at (140, 200)
    # a straight reference that grazes the NFZ: the keep-out rows must push the plan out
    ref = arc_reference((zone.centre_m[0] - 80.0, zone.centre_m[1] + zone.radius_m + 1.0), 0.0, 10.0, 0.0, 200, 0.1)
    ctrl = MpcController(sc, MpcOptions(horizon=10, keep_out=True))
    estimates = [(n, ref.state[n] + np.array([0.0, -2.0, -0.05, 0.0])) for n in range(60, 90, 2)]
    _check_against_cvxpy(sc, ctrl, ref, estimates)
    assert np.any(ctrl.last_qp.ko_zone == 0)
    # the plan without the keep-out rows enters the zone here, so the full QP was solved too
    # (elsewhere the relaxed optimum is taken; the cvxpy comparison covers both paths)
    assert "full" in ctrl._solvers and "relaxed" in ctrl._solvers


def test_heading_error_is_wrapped_for_a_westbound_uas():
    sc = load_scenario()
    ref = arc_reference((400.0, 250.0), np.pi - 0.01, 10.0, 0.0, 60, 0.1)
    est = ref.state[0].copy()
    est[2] = -np.pi + 0.01  # the same direction, 0.02 rad off, written 2 pi - 0.02 away
    for kind in ("mpc", "lqr"):
        ctrl = make_controller(kind, sc, keep_out=False)
        cmd = ctrl.step(est, 0, ref)
        assert np.all(np.abs(cmd.u) < 0.5), (kind, cmd.u)  # a 2 pi error would saturate the input


def test_memory_reset_and_seed():
    sc = load_scenario()
    ref = arc_reference((60.0, 250.0), 0.0, 10.0, 0.2, 80, 0.1)
    ctrl = MpcController(sc, MpcOptions(horizon=10, keep_out=False))
    a = ctrl.step(ref.state[0] + [1, 1, 0, 0], 0, ref)
    ctrl.step(ref.state[1], 1, ref)
    ctrl.reset()
    b = ctrl.step(ref.state[0] + [1, 1, 0, 0], 0, ref)
    assert np.allclose(a.u, b.u, atol=1e-6)
    ctrl.reset(u_prev=[3.0, -3.0])
    c = ctrl.step(ref.state[0], 0, ref)
    assert np.all(np.abs(c.u - np.array([3.0, -3.0])) <= 1.0 + 1e-9)  # one increment from the seed


def test_baselines_track_a_circle_without_wind():
    sc = with_overrides(load_scenario(), {"wind.mean_mps": [0.0, 0.0], "wind.gust_sigma_mps": 0.0})
    from uas_sim.dynamics import truth_model_for

    ref = arc_reference((250.0, 100.0), 0.0, 10.0, 0.2, 300, 0.1)
    for ctrl in (MpcController(sc, MpcOptions(horizon=10, keep_out=False)), LqrController(sc), PidController(sc)):
        truth = truth_model_for(sc, ref.state[0], np.random.default_rng(0))
        err = []
        for n in range(len(ref)):
            err.append(np.hypot(*(truth.state[:2] - ref.state[n, :2])))
            truth.step(ctrl.step(truth.observed_state(), n, ref).u, 0.1)
        # started on the reference, no wind: the only error is the slot-hold of u on a turn
        assert max(err) < 0.5, type(ctrl).__name__
