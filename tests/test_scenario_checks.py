"""Geometry that admits no safe mission is refused by the loader: one line naming key, zone and time."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from lawn_swipt.cli import main
from protocol.errors import ScenarioError
from protocol.scenario_checks import destination_conflict
from protocol.scenario_load import default_scenario_text, load_scenario, parse_scenario
from protocol.scenario_random import RandomScenarioOptions, generate_scenario, scenario_yaml


def _paper() -> dict:
    return yaml.safe_load(default_scenario_text())


def _zone(name: str, centre: list[float], velocity: list[float], radius: float = 20.0) -> dict:
    return {"name": name, "centre_m": centre, "radius_m": radius, "velocity_mps": velocity, "margin_m": 5.0}


def _one_uas(start: list[float], dest: list[float], zones: list[dict]) -> dict:
    data = _paper()
    data["uas"] = [{**data["uas"][0], "start_m": start, "destination_m": dest}]
    data["nfz"] = zones
    return data


# Zones of radius 20 + margin 5; paper horizon stream.max_duration_s = 180 s.
REFUSED = [
    (
        "start inside a static zone's margin",
        _one_uas([100.0, 100.0], [400.0, 400.0], [_zone("Z", [120.0, 110.0], [0.0, 0.0])]),
        "uas[0].start_m: inside NFZ 'Z' (radius + margin 25 m, static) at t = 0 s, got [100, 100]",
    ),
    (
        "start inside a mover's margin at t = 0",
        _one_uas([100.0, 100.0], [400.0, 400.0], [_zone("M", [100.0, 124.0], [0.0, 3.0])]),
        "uas[0].start_m: inside NFZ 'M' (radius + margin 25 m, moving at 3 m/s) at t = 0 s, got [100, 100]",
    ),
    (
        "destination under a mover's path later (it reaches 25 m of it at t = 20 s)",
        _one_uas([100.0, 100.0], [400.0, 400.0], [_zone("M", [400.0, 325.0], [0.0, 2.5])]),
        "uas[0].destination_m: inside NFZ 'M' (radius + margin 25 m, moving at 2.5 m/s) at t = 20 s "
        "(within stream.max_duration_s = 180 s), got [400, 400]",
    ),
    (
        "destination a mover sits on from t = 0",
        _one_uas([100.0, 100.0], [400.0, 400.0], [_zone("M", [410.0, 400.0], [0.5, 0.0])]),
        "uas[0].destination_m: inside NFZ 'M' (radius + margin 25 m, moving at 0.5 m/s) at t = 0 s "
        "(within stream.max_duration_s = 180 s), got [400, 400]",
    ),
    (
        "destination outside the airspace",
        _one_uas([100.0, 100.0], [400.0, 520.0], []),
        "uas[0].destination_m: outside the airspace, got [400, 520]",
    ),
]


def _two_on_one_spot() -> dict:
    data = _paper()
    data["uas"][1]["start_m"] = [500.0, 230.5]
    return data


REFUSED.append(
    (
        "two UAS starting on one spot",
        _two_on_one_spot(),
        "uas[1].start_m: 0.5 m from uas[0].start_m (starts must be >= 1 m apart), got [500, 230.5]",
    )
)


@pytest.mark.parametrize(("case", "data", "message"), REFUSED, ids=[c[0] for c in REFUSED])
def test_unsafe_geometry_is_refused_with_one_line_and_status_2(tmp_path: Path, capsys, case, data, message):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert str(err.value) == message
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    for command in (["scenario", "show"], ["plan"]):
        assert main([*command, str(bad)]) == 2
        err_lines = capsys.readouterr().err.strip().splitlines()
        assert err_lines == [f"lawn-swipt {command[0]}: error: {message}"]


ACCEPTED = [
    # a mover passing 26 m from the destination (1 m outside its margin) at t = 40 s
    ("mover passes just outside the margin", [_zone("M", [374.0, 300.0], [0.0, 2.5])]),
    # a mover that would reach the destination only after the horizon (t = 190 s > 180 s)
    ("mover reaches the destination after the horizon", [_zone("M", [400.0, -100.0], [0.0, 2.5])]),
    # a mover moving away from the destination, 26 m off at t = 0
    ("mover leaving the destination", [_zone("M", [426.0, 400.0], [2.0, 0.0])]),
    # shared destinations are the paper's (its three UAS share [1, 1])
]


@pytest.mark.parametrize(("case", "zones"), ACCEPTED, ids=[c[0] for c in ACCEPTED])
def test_safe_geometry_next_to_the_limits_loads(case, zones):
    parse_scenario(_one_uas([100.0, 100.0], [400.0, 400.0], zones))


def test_entry_time_is_the_first_time_within_radius_plus_margin():
    zones = parse_scenario(_one_uas([100.0, 100.0], [300.0, 300.0], [_zone("M", [400.0, 325.0], [0.0, 2.5])])).nfz
    hit = destination_conflict(zones, (400.0, 400.0), 180.0)
    assert hit is not None and hit.zone.name == "M" and hit.t_s == pytest.approx(20.0, abs=1e-12)
    assert destination_conflict(zones, (400.0, 400.0), 19.9) is None


def test_the_default_scenario_still_loads():
    s = load_scenario()
    assert s.name == "paper-section-vi" and len(s.uas) == 3 and len(s.nfz) == 6


def test_the_generator_never_emits_a_refused_scenario():
    """Harder options than the corpus's defaults (many zones, many UAS, every class); each file is
    re-read through the loader, which runs the checks."""
    for seed in range(40):
        generated = generate_scenario(RandomScenarioOptions(seed=seed, n_uas=8, n_static=5, n_moving=4))
        parse_scenario(yaml.safe_load(scenario_yaml(generated)))
