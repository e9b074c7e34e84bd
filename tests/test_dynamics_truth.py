"""Truth model: RK4 against analytic solutions, the OU gust statistics, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.scenario import WindSettings
from protocol.scenario_load import load_scenario
from uas_sim.dynamics import DynamicsError, TruthModel, VehicleLimits, kinematics_rhs, rk4_step, truth_model_for
from uas_sim.wind import WindProcess

V, OMEGA, T_END = 10.0, 0.5, 10.0


def _turn_error(h_s: float) -> float:
    """Max position error of RK4 (step h) against the analytic constant turn over T_END."""

    def law(x: np.ndarray) -> np.ndarray:  # centripetal input: v' = 0, omega = OMEGA exactly
        return V * OMEGA * np.array([-np.sin(x[2]), np.cos(x[2])])

    x = np.array([0.0, 0.0, 0.3, V])
    n = int(round(T_END / h_s))
    err = 0.0
    for i in range(1, n + 1):
        x = rk4_step(x, law, h_s, substeps=1)
        t = i * h_s
        th = 0.3 + OMEGA * t
        rho = V / OMEGA
        exact = np.array([rho * (np.sin(th) - np.sin(0.3)), -rho * (np.cos(th) - np.cos(0.3))])
        err = max(err, float(np.hypot(*(x[:2] - exact))))
    return err


def test_rk4_matches_constant_turn_and_is_fourth_order():
    # RK4's global error is ~ C T h^4 with C ~ |d^5 q/dt^5| / 120 = V OMEGA^4 / 120 ~ 5e-3 m/s^5,
    # so at h = 0.01 s over 10 s the bound is ~5e-10 m; 1e-7 leaves a factor 200 for constants.
    coarse, fine = _turn_error(0.02), _turn_error(0.01)
    assert fine < 1e-7
    # halving h divides a 4th-order error by 16; > 10 allows for the higher-order terms
    assert coarse / fine > 10.0


def test_truth_model_constant_input_is_a_parabola():
    # Constant u is constant planar acceleration: q(t) = q0 + v0 t + u t^2 / 2 exactly.
    # Per-slot RK4 on 10 sub-steps then errs only by round-off and O(h^4) terms (< 1e-9 m here).
    limits = VehicleLimits((-4.0, -4.0), (4.0, 4.0), 0.5, 40.0)
    truth = TruthModel([0.0, 0.0, 0.0, 5.0], limits, wind=None)
    u = np.array([0.5, 1.0])
    for _ in range(50):
        truth.step(u, 0.1)
    t = 5.0
    exact = np.array([5.0 * t, 0.0]) + 0.5 * u * t * t
    assert np.allclose(truth.state[:2], exact, atol=1e-8)
    vel = np.array([5.0, 0.0]) + u * t
    assert truth.state[3] == pytest.approx(np.hypot(*vel), abs=1e-9)


def test_input_clipped_and_speed_kept_in_envelope():
    limits = VehicleLimits((-4.0, -4.0), (4.0, 4.0), 1.0, 16.0)
    truth = TruthModel([0.0, 0.0, 0.0, 3.0], limits, wind=None)
    for _ in range(30):  # decelerate hard: the speed must stop at min_speed, not cross zero
        truth.step([-100.0, 0.0], 0.1)
        assert truth.state[3] >= 1.0 - 1e-12
        assert np.allclose(truth.last_input, [-4.0, 0.0])
    for _ in range(100):
        truth.step([4.0, 0.0], 0.1)
        assert truth.state[3] <= 16.0 + 1e-12


def test_wind_moves_position_not_kinematic_state():
    sc = load_scenario()
    limits = VehicleLimits.from_control(sc.control)
    calm = WindSettings(mean_mps=(2.0, -1.0), gust_sigma_mps=0.0, gust_tau_s=3.0)
    truth = TruthModel([0.0, 0.0, 0.0, 5.0], limits, WindProcess(calm, np.random.default_rng(0)))
    for _ in range(10):
        truth.step([0.0, 0.0], 0.1)
    assert np.allclose(truth.state, [5.0 + 2.0, -1.0, 0.0, 5.0], atol=1e-12)
    obs = truth.observed_state()  # course and ground speed, what a GNSS/INS reports
    assert obs[2] == pytest.approx(np.arctan2(-1.0, 7.0))
    assert obs[3] == pytest.approx(np.hypot(7.0, 1.0))


def test_same_seed_same_trajectory_and_seed_matters():
    sc = load_scenario()

    def fly(seed: int) -> np.ndarray:
        truth = truth_model_for(sc, [100.0, 100.0, 0.5, 10.0], np.random.default_rng(seed))
        rng_u = np.random.default_rng(99)
        return np.array([truth.step(rng_u.uniform(-2, 2, 2), 0.1) for _ in range(200)])

    a, b, c = fly(5), fly(5), fly(6)
    assert np.array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.1


def test_ou_gust_stationary_std_and_correlation_time():
    sigma, tau, dt, n = 0.6, 3.0, 0.1, 200_000
    wind = WindProcess(WindSettings((0.0, 0.0), sigma, tau), np.random.default_rng(123))
    g = wind.sample_path(dt, n)
    # Effective independent samples per axis ~ n dt / (2 tau) = 3333: the std estimate's
    # relative standard error is ~ 1/sqrt(2 N_eff) = 1.2%; 5% is > 4 standard errors.
    assert np.allclose(g.std(axis=0), sigma, rtol=0.05)
    # Lag-1 autocorrelation rho1 = exp(-dt/tau); tau_hat = -dt / ln(rho1). se(rho1) ~
    # sqrt((1 - rho1^2) / n) = 5.7e-4 -> se(tau_hat) ~ 0.05 s (1.8%) per axis; allow 8%.
    for axis in range(2):
        x = g[:, axis] - g[:, axis].mean()
        rho1 = float(x[1:] @ x[:-1] / (x @ x))
        assert -dt / np.log(rho1) == pytest.approx(tau, rel=0.08)
        lag = int(round(tau / dt))  # autocorrelation at lag tau is exp(-1); se ~ 0.025 here
        rho_tau = float(x[lag:] @ x[:-lag] / (x @ x))
        assert rho_tau == pytest.approx(np.exp(-1.0), abs=0.08)


def test_rhs_matches_paper_equation_and_rejects_bad_input():
    x, u = np.array([1.0, 2.0, 0.7, 4.0]), np.array([0.3, -0.2])
    f = kinematics_rhs(x, u)
    c, s = np.cos(0.7), np.sin(0.7)
    assert np.allclose(f, [4 * c, 4 * s, (-0.3 * s - 0.2 * c) / 4.0, 0.3 * c - 0.2 * s])
    limits = VehicleLimits((-4.0, -4.0), (4.0, 4.0), 1.0, 16.0)
    truth = TruthModel(x, limits, None)
    with pytest.raises(DynamicsError):
        truth.step([np.nan, 0.0], 0.1)
    with pytest.raises(DynamicsError):
        truth.step([0.0, 0.0], 0.0)


def test_scalar_fast_path_equals_vectorised_path():
    # the per-vehicle float path and the numpy path do the same arithmetic (to round-off)
    limits = VehicleLimits((-4.0, -4.0), (4.0, 4.0), 1.0, 16.0)
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-4, 4), rng.uniform(0.5, 17)])
        u, w = rng.uniform(-6, 6, 2), rng.normal(0, 2, 2)
        fast = rk4_step(x, u, 0.1, 10, limits, w)
        slow = rk4_step(x[None, :], u[None, :], 0.1, 10, limits, w[None, :])[0]
        assert np.allclose(fast, slow, rtol=0, atol=1e-12)
