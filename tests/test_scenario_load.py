"""Scenario loading: the default round-trips, and every kind of bad input names its key path."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lawn_swipt.cli import main
from protocol.errors import ScenarioError
from protocol.scenario_load import default_scenario_text, dump_scenario, load_scenario, parse_scenario


def _default_data() -> dict:
    return yaml.safe_load(default_scenario_text())


def test_default_scenario_is_the_paper_section_vi():
    s = load_scenario()
    assert [u.start_m for u in s.uas] == [(500.0, 230.0), (100.0, 500.0), (400.0, 500.0)]
    assert all(u.destination_m == (1.0, 1.0) and u.altitude_m == 20.0 and u.eh_efficiency == 0.8 for u in s.uas)
    bs = s.base_station
    assert bs.position_m == (200.0, 200.0) and bs.height_m == 5.0 and bs.n_antennas == 6
    assert math.isclose(bs.pmax_w, 10.0) and math.isclose(bs.noise_w, 1e-11) and math.isclose(bs.beta0, 1e-3)
    table_i = {
        "NFZ1": ((140, 200), 30, False),
        "NFZ2": ((250, 350), 26, True),
        "NFZ3": ((250, 110), 34, True),
        "NFZ4": ((100, 400), 28, True),
        "NFZ5": ((400, 300), 30, False),
        "NFZ6": ((300, 200), 22, True),
    }
    assert {z.name: (z.centre_m, z.radius_m, z.is_mobile) for z in s.nfz} == table_i
    assert (s.stream.c0, s.stream.cv, s.control.horizon) == (5.0, 1.2, 10)
    assert math.isclose(s.stream.theta1_rad, math.pi / 6) and math.isclose(s.stream.theta2_rad, 5 * math.pi / 6)


def test_resolved_scenario_round_trips_through_yaml():
    s = load_scenario()
    assert parse_scenario(yaml.safe_load(dump_scenario(s))) == s


def _mutate(path: str, value):
    data = _default_data()
    node = data
    keys = path.replace("]", "").replace("[", ".").split(".")
    for key in keys[:-1]:
        node = node[int(key)] if isinstance(node, list) else node[key]
    last = keys[-1]
    if value is _DELETE:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


_DELETE = object()

BAD_CASES = [
    # (key path, new value, expected one-line message)
    ("nfz[2].radius_m", -3, "nfz[2].radius_m: must be > 0, got -3"),
    ("control.dt_s", 0, "control.dt_s: must be >= 0.02 (slots of 20 ms .. 1 s), got 0"),
    ("control.horizon", 0, "control.horizon: must be >= 1, got 0"),
    ("base_station.n_antennas", "six", "base_station.n_antennas: must be an integer, got 'six'"),
    ("wind.gust_sigma_mps", float("nan"), "wind.gust_sigma_mps: must be a finite number, got nan"),
    ("base_station.pmax_dbm", float("inf"), "base_station.pmax_dbm: must be a finite number, got inf"),
    ("link.fbl_formula", "shannon", "link.fbl_formula: must be one of correct, paper, got 'shannon'"),
    ("uas[1].id", 1, "uas[1].id: duplicate UAS id (also uas[0]), got 1"),
    ("uas[0].start_m", [600.0, 230.0], "uas[0].start_m: outside the airspace, got [600, 230]"),
    (
        "uas[2].destination_m",
        [140.0, 180.0],
        "uas[2].destination_m: inside NFZ 'NFZ1' (radius + margin 35 m, static) at t = 0 s, got [140, 180]",
    ),
    ("control.u_min_mps2", [5.0, -4.0], "control.u_min_mps2[0]: must be <= control.u_max_mps2[0] (4), got 5"),
    ("control.du_max_mps2", [1.0, -2.0], "control.du_min_mps2[1]: must be <= control.du_max_mps2[1] (-2), got -1"),
    ("control.q", [1.0, -1.0, 1.0, 1.0], "control.q: must be positive semidefinite, smallest eigenvalue -1"),
    ("control.r", [[1.0, 2.0], [0.0, 1.0]], "control.r: must be symmetric, got [[1.0, 2.0], [0.0, 1.0]]"),
    ("uas[0].eh_efficiency", 1.5, "uas[0].eh_efficiency: must be <= 1, got 1.5"),
    (
        "stream.unknown_knob",
        3,
        "stream.unknown_knob: unknown key (allowed: c0, cv, theta1_rad, theta2_rad, "
        "cruise_speed_mps, arrival_radius_m, superposition, source_at_start, max_duration_s)",
    ),
    ("link.blocklength", _DELETE, "link.blocklength: missing required key"),
    ("uas[0].battery.initial_soc", True, "uas[0].battery.initial_soc: must be a number, got True"),
]


@pytest.mark.parametrize(("path", "value", "message"), BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_scenario_names_key_path_and_value(path, value, message):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_mutate(path, value))
    assert str(err.value) == message


@pytest.mark.parametrize(("path", "value", "message"), BAD_CASES[:6], ids=[c[0] for c in BAD_CASES[:6]])
def test_cli_rejects_bad_scenario_with_one_line_and_status_2(tmp_path: Path, capsys, path, value, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_mutate(path, value)))
    assert main(["scenario", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"lawn-swipt scenario: error: {message}"]


def test_cli_errors_for_missing_and_unparsable_files(tmp_path: Path, capsys):
    assert main(["scenario", "show", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read scenario" in capsys.readouterr().err
    broken = tmp_path / "broken.yaml"
    broken.write_text("airspace: [1, 2\n")
    assert main(["scenario", "show", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "is not valid YAML at line" in err and "Traceback" not in err
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    assert main(["scenario", "show", str(top)]) == 2
    assert "<root>: must be a mapping" in capsys.readouterr().err


def test_installed_command_prints_resolved_scenario_and_no_traceback(tmp_path: Path):
    ok = subprocess.run([sys.executable, "-m", "lawn_swipt.cli", "scenario", "show"], capture_output=True, text=True)
    assert ok.returncode == 0 and parse_scenario(yaml.safe_load(ok.stdout)) == load_scenario()
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_mutate("nfz[2].radius_m", -3)))
    res = subprocess.run(
        [sys.executable, "-m", "lawn_swipt.cli", "scenario", "show", str(bad)], capture_output=True, text=True
    )
    assert res.returncode == 2
    assert res.stderr.strip() == "lawn-swipt scenario: error: nfz[2].radius_m: must be > 0, got -3"
