"""Planner guarantees on adversarial and random scenarios, checked by an independent oracle.

Every planned reference must keep clearance >= margin to every NFZ at every time (moving zones
where they are then) and fly at >= the scenario's minimum speed outside the arrival radius, or
planning must fail with one PlannerError line naming the UAS, the zone and the time.

The oracle does not use the planner's (or protocol's) clearance code: it interpolates the
reference linearly to 10 points per slot and takes plain numpy distances to each zone centre
``centre + velocity t``. Tolerance: between two samples the true path leaves its chord by at
most (v_rel dt)^2 / (8 R) for relative speed v_rel and a path bending round an enlarged circle
of radius R; with v_rel <= 15 m/s (cruise + a half-cruise mover), dt = 0.1 s and R >= 20 m that
is 14 mm, so the oracle allows 0.02 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bs.planner import (
    PlannerError,
    PlannerSettings,
    find_problem,
    plan_reference,
    plan_references,
    reference_clearance,
)
from gcs_bs.planner.reference import Reference
from lawn_swipt.cli import main
from protocol.scenario import Scenario
from protocol.scenario_load import dump_scenario, load_scenario, parse_scenario, scenario_to_dict

SAG_TOL_M = 0.02


def _scenario(uas, nfz, size: float = 500.0) -> Scenario:
    data = scenario_to_dict(load_scenario())
    data["airspace"] = dict(x_min_m=0.0, x_max_m=size, y_min_m=0.0, y_max_m=size)
    data["base_station"]["position_m"] = [size / 2, size / 2]
    base = data["uas"][0]
    data["uas"] = [
        dict(base, id=i + 1, start_m=[float(v) for v in s], destination_m=[float(v) for v in d])
        for i, (s, d) in enumerate(uas)
    ]
    data["nfz"] = [
        dict(
            name=f"Z{i + 1}",
            centre_m=[float(v) for v in c],
            radius_m=float(r),
            velocity_mps=[float(v) for v in vel],
            margin_m=5.0,
        )
        for i, (c, r, vel) in enumerate(nfz)
    ]
    return parse_scenario(data)


def _oracle(sc: Scenario, ref: Reference) -> float:
    """Checks one reference independently; returns its smallest gap to radius + margin (m)."""
    vehicle = next(u for u in sc.uas if u.id == ref.uas_id)
    t, x, y, v = ref.t_s, ref.state[:, 0], ref.state[:, 1], ref.state[:, 3]
    fine = np.linspace(0.0, t[-1], 10 * (len(t) - 1) + 1)
    fx, fy = np.interp(fine, t, x), np.interp(fine, t, y)
    worst = np.inf
    for zone in sc.nfz:
        cx = zone.centre_m[0] + zone.velocity_mps[0] * fine
        cy = zone.centre_m[1] + zone.velocity_mps[1] * fine
        gap = np.sqrt((fx - cx) ** 2 + (fy - cy) ** 2) - zone.radius_m - zone.margin_m
        k = int(np.argmin(gap))
        assert gap[k] >= -SAG_TOL_M, (ref.uas_id, zone.name, fine[k], gap[k])
        worst = min(worst, float(gap[k]))
    dx, dy = x - vehicle.destination_m[0], y - vehicle.destination_m[1]
    away = np.sqrt(dx**2 + dy**2) > sc.stream.arrival_radius_m
    away[-1] = False
    assert np.all(v[away] >= sc.control.min_speed_mps * (1 - 1e-9)), (ref.uas_id, float(np.min(v[away])))
    assert np.all(v <= sc.control.max_speed_mps)
    # the declared speed is the path's: chords agree with the mean of the end speeds to 5 %
    chord = np.sqrt(np.diff(x) ** 2 + np.diff(y) ** 2) / ref.dt_s
    mean = 0.5 * (v[1:] + v[:-1])
    assert np.all(np.abs(chord - mean)[away[1:]] <= 0.05 * mean[away[1:]] + 1e-6)
    a = sc.airspace
    assert np.all((x >= a.x_min_m) & (x <= a.x_max_m) & (y >= a.y_min_m) & (y <= a.y_max_m))
    assert ref.arrived and np.hypot(dx[-1], dy[-1]) <= sc.stream.arrival_radius_m
    return worst


def _plan_or_one_line(sc: Scenario) -> dict[int, Reference] | None:
    try:
        refs = plan_references(sc)
    except PlannerError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("UAS ") and "NFZ '" in text and "t = " in text, text
        return None
    for ref in refs.values():
        _oracle(sc, ref)
    return refs


def _raw_problem(sc: Scenario):
    raw = plan_references(sc, PlannerSettings(repair=False))
    for u in sc.uas:
        p = find_problem(
            sc, raw[u.id].t_s, raw[u.id].state, u.destination_m, raw[u.id].arrived, stall_fraction=0.25, stall_s=5.0
        )
        if p is not None:
            return p
    return None


LINE = ((480.0, 250.0), (20.0, 250.0))
ADVERSARIAL = {
    # a 2 m/s mover runs across a static zone as the UAS goes round it: the bare field enters by 20 m
    "mover_crosses_static": ([LINE], [((250, 250), 40, (0, 0)), ((270, 350), 25, (0, -2.0))], "margin"),
    # a zone centred on the straight line: the field's front stagnation point holds the UAS
    "centred_on_line": ([LINE], [((250, 250), 40, (0, 0))], "stagnation"),
    # the destination 10 m behind a zone's margin, on the line
    "destination_behind": ([((480, 250), (150, 250))], [((200, 250), 35, (0, 0))], "stagnation"),
    # two overlapping static zones across the path
    "overlapping_static": ([((480, 260), (20, 240))], [((250, 230), 40, (0, 0)), ((250, 290), 40, (0, 0))], None),
    # a mover at half the cruise speed, head-on along the path, and one crossing it
    "fast_movers": ([LINE], [((100, 255), 35, (5.0, 0)), ((250, 365), 30, (0, -5.0))], None),
}


@pytest.mark.parametrize("name", list(ADVERSARIAL))
def test_adversarial_scenario_plans_clear(name):
    uas, nfz, broken = ADVERSARIAL[name]
    sc = _scenario(uas, nfz)
    if broken is not None:  # the bare field really fails here: the repair is exercised
        problem = _raw_problem(sc)
        assert problem is not None and problem.kind == broken
    refs = plan_references(sc)
    for ref in refs.values():
        assert _oracle(sc, ref) >= -SAG_TOL_M
        straight = np.hypot(*np.subtract(uas[0][0], uas[0][1])) / sc.stream.cruise_speed_mps
        assert ref.duration_s <= 1.5 * straight


def test_default_references_are_untouched():
    sc = load_scenario()
    bare = plan_references(sc, PlannerSettings(repair=False))
    for uas_id, ref in plan_references(sc).items():
        assert np.array_equal(ref.state, bare[uas_id].state) and np.array_equal(ref.u, bare[uas_id].u)


def _ring(dest=(250.0, 250.0)):
    """A destination walled in by eight overlapping static zones: no clear path exists."""
    ang = np.arange(8) * np.pi / 4
    zones = [((dest[0] + 70 * np.cos(a), dest[1] + 70 * np.sin(a)), 28, (0, 0)) for a in ang]
    return _scenario([((480.0, 480.0), dest)], zones)


def test_unsafe_geometry_fails_with_one_line(tmp_path, capsys):
    sc = _ring()
    with pytest.raises(PlannerError) as info:
        plan_reference(sc, sc.uas[0])
    text = str(info.value)
    assert "\n" not in text and text.startswith("UAS 1: ") and "NFZ 'Z" in text and "t = " in text
    path = tmp_path / "ring.yaml"
    path.write_text(dump_scenario(sc))
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lawn-swipt plan: error: UAS 1: ") and "NFZ 'Z" in err[0]


def random_scenario(rng: np.random.Generator) -> Scenario:
    """A random adversarial scenario: zones on start-destination lines, just before destinations,
    overlapping pairs, movers up to half the cruise speed aimed at a path point (or at a static
    zone) when the UAS would be there; starts and destinations kept 3 m outside every margin."""
    cruise, horizon = 10.0, 180.0
    size = float(rng.choice([500.0, 500.0, 800.0]))
    times = np.arange(0.0, horizon, 1.0)
    while True:
        uas = []
        for _ in range(int(rng.integers(1, 5))):
            while True:
                s, d = rng.uniform(0, size, 2), rng.uniform(0.05 * size, 0.95 * size, 2)
                if np.hypot(*(s - d)) > 0.4 * size:
                    break
            uas.append((s, d))
        zones = []
        for _ in range(int(rng.integers(1, 5))):
            kind = int(rng.integers(0, 4))
            s, d = uas[int(rng.integers(len(uas)))]
            r = float(rng.uniform(15, 45))
            if kind == 0:
                c = s + rng.uniform(0.3, 0.7) * (d - s)
            elif kind == 1:
                c = d - (d - s) / np.hypot(*(d - s)) * (r + 5 + rng.uniform(3, 10))
            else:
                c = rng.uniform(0.1 * size, 0.9 * size, 2)
            zones.append((c, r, np.zeros(2)))
            if rng.random() < 0.3:
                a = rng.uniform(0, 2 * np.pi)
                zones.append((c + 1.2 * r * np.array([np.cos(a), np.sin(a)]), float(rng.uniform(15, 35)), np.zeros(2)))
        for _ in range(int(rng.integers(0, 3))):
            a = rng.uniform(0, 2 * np.pi)
            v = rng.uniform(0.5, 0.5 * cruise) * np.array([np.cos(a), np.sin(a)])
            s, d = uas[int(rng.integers(len(uas)))]
            meet = s + rng.uniform(0.3, 0.7) * (d - s)
            when = np.hypot(*(meet - s)) / cruise
            if rng.random() < 0.5:
                meet = zones[int(rng.integers(len(zones)))][0]
            zones.append((meet - v * when, float(rng.uniform(15, 35)), v))
        ok = True
        for c, r, v in zones:
            track = c[None, :] + v[None, :] * times[:, None]
            for s, d in uas:
                ok &= bool(np.hypot(*(s - c)) >= r + 8.0)
                ok &= bool(np.min(np.hypot(*(d[None, :] - track).T)) >= r + 8.0)
        if ok:
            return _scenario(uas, zones, size)


def test_random_scenarios_plan_clear_or_fail_with_one_line():
    rng = np.random.default_rng(1515)
    planned = 0
    for _ in range(30):
        sc = random_scenario(rng)
        if _plan_or_one_line(sc) is not None:
            planned += 1
    assert planned >= 27  # measured: 30 of 30


def test_reference_clearance_uses_each_zone_where_it_is_then():
    # a mover (A) that reaches x = 100 at t = 10 s, and a static zone (B) overlapping its path there
    sc = _scenario([((0.0, 0.0), (400.0, 400.0))], [((50, 150), 20, (5.0, 0.0)), ((100, 180), 15, (0, 0))])
    t = np.arange(0.0, 20.01, 0.1)
    path = np.column_stack([np.full_like(t, 100.0), 100.0 + 2.0 * t])  # north along x = 100 at 2 m/s
    c = reference_clearance(t, path, sc.nfz_set)
    # A at time t is at (50 + 5 t, 150): distance from (100, 100 + 2 t); by hand on the same grid
    dist_a = np.hypot(100.0 - (50 + 5 * t), 100 + 2 * t - 150)
    dist_b = np.hypot(0.0, 100 + 2 * t - 180)
    assert c.per_zone_m["Z1"] == pytest.approx(np.min(dist_a) - 20, abs=1e-12)
    assert c.per_zone_m["Z2"] == pytest.approx(np.min(dist_b) - 15, abs=1e-12)
    gap = np.minimum(dist_a - 25, dist_b - 20)  # the union of both enlarged zones
    k = int(np.argmin(gap))
    assert c.min_margin_m == pytest.approx(gap[k], abs=1e-12) and c.t_s == pytest.approx(t[k])
    assert c.zone == ("Z1" if dist_a[k] - 25 <= dist_b[k] - 20 else "Z2")
    assert c.min_edge_m == pytest.approx(min(c.per_zone_m.values()), abs=1e-12)
    assert c.position_m == pytest.approx(tuple(path[k]))
