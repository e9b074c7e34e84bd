"""References from the guidance field: arrival, clearance to moving NFZs, kinematic consistency."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bs.planner import PlannerError, PlannerSettings, Reference, min_clearance, plan_reference, plan_references
from protocol.scenario_load import load_scenario, parse_scenario, scenario_to_dict, with_overrides


def _check_kinematics(ref: Reference, min_speed: float, skip: int = 0) -> None:
    """State and u agree with eq. (nonlinear_model): x' = v cos(theta), (x', y')' = u.

    ``skip`` leading samples are left out (a source at the start is singular: the heading
    settles within the first second there).
    """
    dt = ref.dt_s
    x, y, th, v = ref.state[skip:].T
    vel = v * np.exp(1j * th)
    u = ref.u[skip:, 0] + 1j * ref.u[skip:, 1]
    # positions: trapezoid rule on the velocity, error <= dt^3/12 max|jerk| per step (jerk ~ du/dt)
    # The last metre is excluded here and below: the sink is singular there and the heading
    # turns within one slot.
    far = np.abs(x + 1j * y - complex(x[-1], y[-1]))[1:] > 1.0
    jerk = np.abs(np.diff(u)) / dt
    step = np.diff(x + 1j * y) - dt * (vel[1:] + vel[:-1]) / 2
    assert np.all((np.abs(step) <= dt**3 / 12 * 2 * np.maximum(jerk, 1.0) + 1e-9)[far])
    # velocity: trapezoid on u; the error is <= dt/2 times the variation of u within the step,
    # bounded by the largest sample-to-sample change of u around it (u resolved at dt).
    du = np.abs(np.diff(u))
    local = np.maximum.reduce([du, np.r_[du[1:], 0.0], np.r_[0.0, du[:-1]]])
    dvel = np.diff(vel) - dt * (u[1:] + u[:-1]) / 2
    assert np.all((np.abs(dvel) <= dt * local / 2 + 1e-9)[far])
    # and globally: the integral of u reproduces the velocity change to 1 % of the total variation
    assert abs(np.sum(dvel[far])) <= 0.01 * np.sum(np.abs(np.diff(vel)))
    assert np.all(np.abs(np.diff(th)) < 0.5)  # unwrapped: no 2 pi jumps
    assert np.all(v[:-1] >= min_speed * (1 - 1e-9))


def test_paper_scenario_references_arrive_and_keep_the_margin(capsys):
    sc = load_scenario()
    start = time.perf_counter()
    refs = plan_references(sc)
    elapsed = time.perf_counter() - start
    margins = {zone.name: zone.margin_m for zone in sc.nfz}
    with capsys.disabled():
        print(f"\n[planner] default scenario (3 UAS, 6 NFZs) planned in {elapsed * 1e3:.0f} ms")
    assert set(refs) == {u.id for u in sc.uas}
    for vehicle in sc.uas:
        ref = refs[vehicle.id]
        clear = min_clearance(ref, sc)
        with capsys.disabled():
            print(
                f"[planner] UAS {vehicle.id}: {ref.duration_s:.1f} s, {ref.path_length_m():.0f} m, clearance "
                + ", ".join(f"{k}={c:.2f}" for k, c in clear.items())
            )
        assert ref.arrived
        assert abs(complex(*ref.state[-1, :2]) - complex(*vehicle.destination_m)) <= sc.stream.arrival_radius_m
        # clearance = distance to the NFZ centre at that time - physical radius; >= margin
        for name, value in clear.items():
            assert value >= margins[name], (vehicle.id, name, value)
        _check_kinematics(ref, sc.control.min_speed_mps)
        assert np.allclose(ref.t_s, np.arange(len(ref)) * sc.control.dt_s)
        assert np.all(
            np.abs(ref.state[:, 3]) <= sc.stream.cruise_speed_mps + sum(np.hypot(*z.velocity_mps) for z in sc.nfz)
        )
    # each mobile NFZ really meets a UAS (the scenario exercises the moving-zone safeguards)
    for zone in sc.nfz:
        if zone.is_mobile:
            assert min(min_clearance(r, sc)[zone.name] for r in refs.values()) < zone.margin_m + 15.0


@pytest.mark.parametrize("overrides", [{"stream.superposition": "paper"}, {"stream.source_at_start": True}])
def test_variants_arrive_safely(overrides):
    sc = with_overrides(load_scenario(), overrides)
    for ref in plan_references(sc).values():
        assert ref.arrived
        for zone in sc.nfz:
            assert min_clearance(ref, sc)[zone.name] >= zone.margin_m
        _check_kinematics(ref, sc.control.min_speed_mps, skip=10 if sc.stream.source_at_start else 0)


def test_min_clearance_uses_the_nfz_position_at_that_time():
    sc = load_scenario()
    zone = next(z for z in sc.nfz if z.is_mobile)
    t = np.arange(0, 101) * 0.1
    later = np.array(zone.centre_at(10.0))  # the path sits where the zone will be at t = 10 s only
    state = np.column_stack([np.full_like(t, later[0]), np.full_like(t, later[1]) + 0.0, 0 * t, 0 * t + 1])
    state[:-1, 1] += 200.0  # far away until the last sample, taken at t = 10 s
    ref = Reference(uas_id=1, dt_s=0.1, t_s=t, state=state, u=np.zeros((len(t), 2)), arrived=False)
    assert min_clearance(ref, sc)[zone.name] == pytest.approx(-zone.radius_m, abs=1e-9)


def test_start_inside_an_nfz_is_a_planner_error():
    sc = load_scenario()
    with pytest.raises(PlannerError, match="inside NFZ"):
        plan_reference(sc, sc.uas[0], start_override=sc.nfz[0].centre_m)
    with pytest.raises(PlannerError, match="outside the airspace"):
        plan_reference(sc, sc.uas[0], start_override=(600.0, 10.0))


def _one_static_nfz(dest, centre, radius):
    data = scenario_to_dict(load_scenario())
    data["nfz"] = [
        {"name": "O", "centre_m": list(centre), "radius_m": radius, "velocity_mps": [0.0, 0.0], "margin_m": 5.0}
    ]
    data["uas"] = [dict(data["uas"][0], destination_m=list(dest))]
    return parse_scenario(data)


@settings(max_examples=12, deadline=None)
@given(
    dest=st.tuples(st.floats(0, 500), st.floats(0, 500)),
    centre=st.tuples(st.floats(80, 420), st.floats(80, 420)),
    radius=st.floats(10.0, 60.0),
    side=st.integers(0, 3),
    along=st.floats(0.0, 500.0),
)
def test_boundary_starts_never_enter_a_static_nfz(dest, centre, radius, side, along):
    if np.hypot(dest[0] - centre[0], dest[1] - centre[1]) <= radius + 15.0:
        return
    sc = _one_static_nfz(dest, centre, radius)
    start = [(along, 0.0), (500.0, along), (along, 500.0), (0.0, along)][side]
    if (
        np.hypot(start[0] - centre[0], start[1] - centre[1]) <= radius + 5.0
        or np.hypot(start[0] - dest[0], start[1] - dest[1]) < 1.0
    ):
        return
    # the bare field (no barrier safeguard): the enlarged circle is a streamline, so the path
    # cannot cross it; RK4 error along it is ~1e-5 m (measured against 8 sub-steps)
    ref = plan_reference(sc, sc.uas[0], start_override=start, settings=PlannerSettings(barrier=False))
    assert min_clearance(ref, sc)["O"] >= 5.0 - 1e-3
