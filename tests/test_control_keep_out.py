"""MPC keep-out that holds in flight (issue 15, deliverable 3).

Corpus flights that entered an NFZ with the previous MPC (soft rows on the linearised
prediction, no look-ahead, the relaxed plan flown when infeasible, an unreachable reference
chased), flown in-process over the window around that entry, lossless and with commands
lost; the tube's wind numbers against the wind process itself; the exact ground-frame
prediction against the truth model; and the fallback when the keep-out QP is infeasible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bs.control import MpcController, MpcOptions
from gcs_bs.control.keep_out import K_SIGMA, double_integrator_matrix, gust_displacement_sigma_m, tightening_m
from gcs_bs.control.synthetic import arc_reference
from gcs_bs.planner import plan_reference
from protocol.scenario import WindSettings
from protocol.scenario_load import load_scenario
from protocol.scenario_random import RandomScenarioOptions, generate_scenario
from protocol.seeding import wind_rng
from uas_sim.dynamics import TruthModel, VehicleLimits, truth_model_for
from uas_sim.wind import WindProcess

# (seed, UAS, first slot, last slot): with the previous MPC these windows entered an NFZ by
# 0.48 m (seed 2, a symmetric layout, at slot 131), 0.53 m (seed 43, slot 108: the whole
# 28.6 s flight), 0.50 m (seed 33, a destination behind a zone, slot 654) and 16.4 m (seed
# 34: a reversal it could not follow from slot 316 on, 125 m of error, into NFZ7 at 610)
ENTRY_WINDOWS = [(2, 12, 60, 200), (43, 2, 0, 500), (33, 1, 560, 960), (34, 8, 280, 900)]


def _fly_window(seed: int, uas_id: int, first: int, last: int, loss: float = 0.0) -> tuple[float, bool | None]:
    """Fly UAS ``uas_id`` of corpus scenario ``seed`` with the MPC from its reference state at
    slot ``first`` until ``last`` or arrival (past the reference's end); commands lost with
    probability ``loss`` are held (the scenario's policy) and the controller's memory is reset
    to the held input, as the station does. Returns (min clearance to the physical radius,
    arrived; None when the window ends before the reference does)."""
    scenario = generate_scenario(RandomScenarioOptions(seed=seed)).scenario
    uas = scenario.uas_by_id(uas_id)
    ref = plan_reference(scenario, uas)
    ctrl = MpcController(scenario)
    vehicle = truth_model_for(scenario, ref.state[first], wind_rng(scenario.seed, uas_id, 0))
    drops = np.random.default_rng([seed, uas_id])
    dt = scenario.control.dt_s
    clearance, applied = math.inf, None
    for n in range(first, last):
        state = vehicle.state
        clearance = min(clearance, float(scenario.nfz_set.clearance_m(state[:2], n * dt).min()))
        if n >= len(ref) - 1 and bool(scenario.has_arrived(uas, state[:2])):
            return clearance, True
        u = ctrl.step(vehicle.observed_state(), n, ref).u
        if applied is not None and drops.random() < loss:
            ctrl.reset(applied)  # lost: the vehicle holds its last input
        else:
            applied = u
        vehicle.step(applied, dt)
    return clearance, (False if last >= len(ref) else None)


@pytest.mark.parametrize(("seed", "uas_id", "first", "last"), ENTRY_WINDOWS)
def test_corpus_flights_that_entered_stay_out_and_arrive(seed, uas_id, first, last):
    clearance, arrived = _fly_window(seed, uas_id, first, last)
    assert clearance >= 0.0  # the margin may be used, the zone itself never
    assert arrived is not False  # arrival wherever the window is long enough (seed 2's is not)


@pytest.mark.parametrize(("seed", "uas_id", "first", "last"), ENTRY_WINDOWS[2:])
def test_corpus_flights_stay_out_with_lost_commands(seed, uas_id, first, last):
    # 5 % of commands lost (the default link's target is 1e-3 a block): harsher than SITL
    clearance, arrived = _fly_window(seed, uas_id, first, last, loss=0.05)
    assert clearance >= 0.0 and arrived


def test_gust_tube_equals_the_wind_process_statistics():
    settings = WindSettings((-1.5, 1.0), 0.6, 3.0)
    dt, nc, paths = 0.1, 20, 4000
    sigma = gust_displacement_sigma_m(settings.gust_sigma_mps, settings.gust_tau_s, dt, nc)
    rng = np.random.default_rng(11)
    dev = np.zeros((paths, nc))
    for k in range(paths):
        wind = WindProcess(settings, rng)
        w = np.vstack([wind.velocity_mps(), wind.sample_path(dt, nc - 1)])[:, 0]  # w_0 .. w_{nc-1}, x axis
        # position deviation at step j: dt * sum_{i=1}^{j-1} (w_i - w_0) (held a slot each)
        dev[k] = dt * np.concatenate(([0.0], np.cumsum(w[1:] - w[0])))
    # a standard deviation from 4000 samples: relative standard error 1/sqrt(2 * 4000) = 1.1 %,
    # so 5 % is > 4 standard errors
    assert np.allclose(dev[:, 1:].std(axis=0), sigma[1:], rtol=0.05)
    assert sigma[0] == 0.0
    # the docstring's numbers: 3 sigma + min speed * t at j = 10 is 1.74 m < margin / 2 = 2.5
    tube = tightening_m(np.array([5.0]), settings, dt, nc, 1.0)[0]
    assert K_SIGMA * sigma[9] + 1.0 == pytest.approx(1.74, abs=0.005)
    assert np.all(tube[:10] == 2.5) and tube[14] == pytest.approx(2.86, abs=0.005)


def test_ground_frame_prediction_equals_the_truth_model():
    # no wind: the rows' prediction p_j = p_0 + j dt v_0 + (D u)_j is the truth's position
    limits = VehicleLimits((-4.0, -4.0), (4.0, 4.0), 1.0, 16.0)
    nc, nk, dt = 10, 20, 0.1
    rng = np.random.default_rng(5)
    u = rng.uniform(-1.5, 1.5, size=(nc, 2))
    x0 = np.array([100.0, 50.0, 0.7, 9.0])
    truth = TruthModel(x0, limits, None)
    flown = [truth.step(u[min(j, nc - 1)], dt)[:2] for j in range(nk)]
    v0 = x0[3] * np.array([math.cos(x0[2]), math.sin(x0[2])])
    pred = (
        x0[:2]
        + np.arange(1, nk + 1)[:, None] * dt * v0
        + (double_integrator_matrix(nk, dt, nc) @ u.ravel()).reshape(nk, 2)
    )
    # RK4 with 10 sub-steps of 10 ms on the unicycle form: error ~ h^4 per unit time, far below 1e-6 m
    assert np.allclose(np.array(flown), pred, atol=1e-6, rtol=0)


def test_infeasible_keep_out_brakes_and_turns_away():
    sc = load_scenario()
    zone = sc.nfz[0]  # NFZ1, static, radius 30 at (140, 200)
    cx, cy = zone.centre_m
    # 12 m/s at the zone, 3 m outside its radius and 10 m off its centre line: no plan within
    # the boxes stays out of radius + tube, so even the least-violating plan may enter
    ref = arc_reference((cx - zone.radius_m - 40.0, cy + 10.0), 0.0, 10.0, 0.0, 200, 0.1)
    ctrl = MpcController(sc, MpcOptions(horizon=10, keep_out=True))
    x = np.array([cx - zone.radius_m - 3.0, cy + 10.0, 0.0, 12.0])
    cmd = ctrl.step(x, 50, ref)
    assert cmd.status == "fallback (keep-out infeasible)"
    assert ctrl._plan_enters(ctrl.last_qp, ctrl.last_solution[:20])
    # the command accelerates along the outward normal (-0.95, 0.31): a full increment on
    # both axes (the normal scaled to the 4 m/s^2 box is (-4, 1.3), beyond the 1 m/s^2 step)
    outward = np.array([x[0] - cx, x[1] - cy]) / math.hypot(x[0] - cx, x[1] - cy)
    assert cmd.delta_u == pytest.approx([sc.control.du_min_mps2[0], sc.control.du_max_mps2[1]])
    assert float(cmd.delta_u @ outward) > 0.0
    # the same state again: another full increment, towards the box edge along the normal
    cmd2 = ctrl.step(x, 51, ref)
    assert cmd2.status == "fallback (keep-out infeasible)"
    assert cmd2.u[0] == pytest.approx(cmd.u[0] + sc.control.du_min_mps2[0])
    assert cmd2.u[1] == pytest.approx(4.0 * outward[1] / -outward[0])  # (-4, 1.3): on the normal


def test_default_flight_is_not_warped():
    # the default flight's errors stay below the governor's threshold: the slot is the slot
    sc = load_scenario()
    uas = sc.uas[2]
    ref = plan_reference(sc, uas)
    ctrl = MpcController(sc)
    vehicle = truth_model_for(sc, ref.state[0], wind_rng(sc.seed, uas.id, 0))
    for n in range(300):
        ctrl.step(vehicle.observed_state(), n, ref)
        assert ctrl.last_reference_slot == n
        vehicle.step(ctrl.u_prev, sc.control.dt_s)
