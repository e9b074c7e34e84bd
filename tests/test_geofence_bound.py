"""The geofence's cheap paths against its exact prediction (issue 15: the lockstep speed regression).

* :meth:`Geofence.reach_bound_m` must lie below every margin the prediction computes, for every
  escape (closed-loop and primitive, with and without a first input), on random states: it is a
  proof that the check would accept, so :meth:`Geofence.check` may skip the prediction.
* The primitives' closed form must be the fence model's own recursion flown with their inputs,
  and those inputs must lie in the actuator box (the truth's clip must not change them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario, with_overrides
from uas_sim.geofence import Geofence
from uas_sim.vehicle import HoldSettings


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario()


def _fast_movers(s: Scenario) -> Scenario:
    """The paper's airspace with two fast movers crossing a static zone."""
    return with_overrides(
        s,
        {
            "nfz": [
                {
                    "name": "S",
                    "centre_m": [250.0, 250.0],
                    "radius_m": 30.0,
                    "velocity_mps": [0.0, 0.0],
                    "margin_m": 5.0,
                },
                {
                    "name": "M1",
                    "centre_m": [100.0, 250.0],
                    "radius_m": 20.0,
                    "velocity_mps": [6.0, 0.0],
                    "margin_m": 5.0,
                },
                {
                    "name": "M2",
                    "centre_m": [250.0, 400.0],
                    "radius_m": 15.0,
                    "velocity_mps": [0.0, -5.0],
                    "margin_m": 5.0,
                },
            ]
        },
    )


def _random_state(
    rng: np.random.Generator, s: Scenario, spread_m: float
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    c = s.control
    x = np.array(
        [
            rng.uniform(-spread_m, 500.0 + spread_m),
            rng.uniform(-spread_m, 500.0 + spread_m),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(c.min_speed_mps, c.max_speed_mps),
        ]
    )
    u = rng.uniform(c.u_min_mps2, c.u_max_mps2)
    wind = rng.normal(0.0, 2.0, 2)
    return x, float(rng.uniform(0.0, 40.0)), u, wind


@pytest.mark.parametrize("fence_type", ["nfz", "all"])
@pytest.mark.parametrize("movers", [False, True])
def test_reach_bound_is_below_every_predicted_margin(scenario: Scenario, fence_type: str, movers: bool) -> None:
    s = _fast_movers(scenario) if movers else scenario
    g = Geofence.for_scenario(s, HoldSettings.for_scenario(s).speed_mps, fence_type)
    rng = np.random.default_rng(1500 + movers)
    skipped = 0
    for _ in range(120):
        x0, t, u, wind = _random_state(rng, s, 400.0)
        bound = g.reach_bound_m(x0, t, wind)
        margins = []
        for first in (u, None):
            worst, _, _, _ = g._rollout(x0, t, wind, first)
            margins.append(worst)
        x1 = g._step(x0[None, :], np.clip(u, g._lo, g._hi)[None, :], wind)[0]
        p_worst, _, _, _ = g._primitive_margins(x1, t + g.dt_s, wind, 1, np.array([complex(x1[0], x1[1])]))
        q_worst, _, _, _ = g._primitive_margins(x0, t, wind, 0)
        smallest = float(np.min(np.concatenate([*margins, p_worst, q_worst])))
        # the bound is a proof, not an estimate: it never exceeds a computed margin (1e-9: rounding)
        assert bound <= smallest + 1e-9, (x0, t, u, wind, bound, smallest)
        if bound >= 0.0:
            skipped += 1
            assert not g.check(x0, t, u, wind).limited
    # with the NFZs alone the sample reaches states far enough for the skip (in the paper's
    # 500 m airspace no point is ~190 m from every edge, so with the edge kept none skips)
    assert skipped > 0 or fence_type == "all"


def test_primitives_are_the_fence_model_flown_with_inputs_in_the_box(scenario: Scenario) -> None:
    g = Geofence.for_scenario(scenario, HoldSettings.for_scenario(scenario).speed_mps, "nfz")
    prim = g._primitives
    lim = g.limits
    rng = np.random.default_rng(77)
    for _ in range(20):
        x0, _, _, wind = _random_state(rng, scenario, 0.0)
        paths = prim.predict(x0, wind, g.steps)
        x = np.repeat(x0[None, :], len(prim), axis=0)
        # the input of each step, rebuilt from the speed profile and turn rate the paths imply
        for k in range(g.steps):
            th, v = x[:, 2], x[:, 3]
            end_v = paths.end_state[:, 3] if k == g.steps - 1 else None
            target = np.where(np.isnan(prim._target), x0[3], prim._target)
            step = np.clip(target - v, -g.dt_s * prim.a_s, g.dt_s * prim.a_s)
            a_t = step / g.dt_s
            v_ref = np.maximum(np.maximum(target, x0[3]), lim.min_speed_mps)
            omega = prim._frac * prim._a_turn / v_ref
            a_n = omega * np.maximum(v, lim.min_speed_mps)
            u = np.stack([a_t * np.cos(th) - a_n * np.sin(th), a_t * np.sin(th) + a_n * np.cos(th)], axis=1)
            if k == 0:
                np.testing.assert_allclose(u, paths.first_u_mps2, atol=1e-12)
            assert np.all(u >= np.asarray(lim.u_min_mps2) - 1e-12) and np.all(u <= np.asarray(lim.u_max_mps2) + 1e-12)
            x = g._step(x, u, wind)
            np.testing.assert_allclose(x[:, 0] + 1j * x[:, 1], paths.position_m[:, k], atol=1e-9)
            if end_v is not None:
                np.testing.assert_allclose(x[:, 3], end_v, atol=1e-9)


def test_the_scalar_first_slot_is_the_vector_step(scenario: Scenario) -> None:
    g = Geofence.for_scenario(scenario, HoldSettings.for_scenario(scenario).speed_mps, "nfz")
    rng = np.random.default_rng(5)
    for _ in range(200):
        x0, _, u, wind = _random_state(rng, scenario, 0.0)
        np.testing.assert_allclose(g._step_one(x0, u, wind), g._step(x0[None, :], u[None, :], wind)[0], atol=1e-12)
