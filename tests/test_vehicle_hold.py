"""The failsafe hold law (``uas_sim.vehicle.hold_input``): brakes first, whatever the heading."""

from __future__ import annotations

import math

import numpy as np

from protocol.scenario_load import load_scenario
from uas_sim.dynamics import truth_model_for
from uas_sim.vehicle import HoldSettings, hold_input


def test_hold_brakes_from_any_heading_and_speed_with_a_demand_the_box_leaves_unchanged() -> None:
    s = load_scenario(None)
    hold = HoldSettings.for_scenario(s)
    c = s.control
    assert hold.max_accel_mps2 == 4.0 and hold.speed_mps < s.stream.cruise_speed_mps
    for v0 in (c.max_speed_mps, 14.0, s.stream.cruise_speed_mps):
        for theta in np.linspace(-math.pi, math.pi, 24, endpoint=False):
            truth = truth_model_for(s, [100.0, 100.0, theta, v0], np.random.default_rng(1))
            centre = (100.0, 100.0)  # a vehicle holds where the failsafe began
            speeds = []
            for _ in range(20):  # 2 s
                u = hold_input(truth.state, centre, hold)
                assert np.hypot(*u) <= hold.max_accel_mps2 * (1 + 1e-12)  # inside the box's disc
                assert np.array_equal(np.clip(u, c.u_min_mps2, c.u_max_mps2), u)
                speeds.append(truth.state[3])
                truth.step(u, c.dt_s)
            # along-track demand min(4, hs - v): never speeds up above the hold speed (the turn
            # leaks <= 0.35 m/s^2 into speed within a slot, as the heading turns under a held u)
            assert np.all(np.diff(speeds) <= 0.35 * c.dt_s), (v0, theta)
            # 4 m/s^2 until within 4 m/s of the hold speed, then gain 1/s: <= 8.0 m/s at 2 s from 16
            assert (
                truth.state[3]
                <= hold.speed_mps + 4.0 * math.exp(-(2.0 - (c.max_speed_mps - hold.speed_mps - 4.0) / 4.0)) + 0.1
            )
