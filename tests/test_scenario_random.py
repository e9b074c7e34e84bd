"""The random scenario corpus: one seed one file, every file loads, every class is built as claimed."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from lawn_swipt.cli import main
from protocol.scenario import Nfz, Scenario, Uas
from protocol.scenario_load import load_scenario, parse_scenario
from protocol.scenario_random import (
    CLASSES,
    GeneratedScenario,
    RandomScenarioOptions,
    generate_scenario,
    scenario_yaml,
)

N_SEEDS = 200


@pytest.fixture(scope="module")
def corpus() -> list[tuple[GeneratedScenario, str]]:
    out = []
    for seed in range(N_SEEDS):
        generated = generate_scenario(RandomScenarioOptions(seed=seed))
        out.append((generated, scenario_yaml(generated)))
    return out


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path: Path, capsys):
    assert main(["scenario", "random", "--seed", "11", "-o", str(tmp_path / "a.yaml")]) == 0
    assert main(["scenario", "random", "--seed", "11", "-o", str(tmp_path / "b.yaml")]) == 0
    assert main(["scenario", "random", "--seed", "11"]) == 0
    stdout = capsys.readouterr().out
    a = (tmp_path / "a.yaml").read_bytes()
    assert a == (tmp_path / "b.yaml").read_bytes() == stdout.encode()
    assert main(["scenario", "random", "--seed", "12", "-o", str(tmp_path / "c.yaml")]) == 0
    assert (tmp_path / "c.yaml").read_bytes() != a
    assert main(["scenario", "show", str(tmp_path / "a.yaml")]) == 0
    assert load_scenario(tmp_path / "a.yaml").name == "random-11"


def test_every_generated_file_loads_as_the_generated_scenario(corpus):
    texts = set()
    for generated, text in corpus:
        assert parse_scenario(yaml.safe_load(text)) == generated.scenario
        assert text.startswith(f"# Random scenario: lawn-swipt scenario random --seed {generated.options.seed}\n")
        assert f"# classes: {', '.join(generated.classes)} " in text
        texts.add(text)
    assert len(texts) == N_SEEDS


def _unit(u: Uas) -> tuple[np.ndarray, np.ndarray, float]:
    s, d = np.array(u.start_m), np.array(u.destination_m)
    return s, (d - s) / np.hypot(*(d - s)), float(np.hypot(*(d - s)))


def _off_line_m(u: Uas, z: Nfz) -> tuple[float, float]:
    """(fraction along u's line, signed distance off it) of z's centre at t = 0."""
    s, e, dist = _unit(u)
    rel = np.array(z.centre_m) - s
    return float(rel @ e) / dist, float(e[0] * rel[1] - e[1] * rel[0])


def _has_class(s: Scenario, cls: str) -> bool:
    """Whether ``s``'s geometry (not its labels) is an instance of ``cls``; rounding to 0.01 m allowed."""
    cruise = s.stream.cruise_speed_mps
    static = [z for z in s.nfz if not z.is_mobile]
    movers = [z for z in s.nfz if z.is_mobile]
    if cls == "many_uas":
        return 10 <= len(s.uas) <= 20
    if cls == "large_airspace":
        return s.airspace.x_max_m - s.airspace.x_min_m > 500.0
    if cls == "fast_mover":
        return any(0.3 * cruise - 0.01 <= math.hypot(*z.velocity_mps) <= 0.5 * cruise + 0.01 for z in movers)
    for u in s.uas:
        if cls == "behind":
            for z in static:
                frac, off = _off_line_m(u, z)
                gap = math.dist(z.centre_m, u.destination_m) - z.enlarged_radius_m
                if abs(off) < 0.05 and frac < 1.0 and 1.0 - 0.02 <= gap <= 5.0 + 0.02:
                    return True
        if cls == "on_line" and any(abs(_off_line_m(u, z)[1]) < 0.05 for z in static):
            return True
        if cls == "symmetric":
            for z in static:
                frac, off = _off_line_m(u, z)
                if abs(off) < 0.05 and abs(frac - 0.5) < 1e-3:
                    return True
                for w in static:
                    f2, o2 = _off_line_m(u, w)
                    mirrored = abs(f2 - frac) < 1e-3 and off > 1.0 and abs(off + o2) < 0.05
                    if w is not z and abs(w.radius_m - z.radius_m) < 1e-9 and mirrored:
                        return True
    if cls == "overlap":
        t = np.linspace(0.0, s.stream.max_duration_s, 1801)
        for m in movers:
            track = m.centre_at(t)
            for z in static:
                if (np.hypot(*(track - np.array(z.centre_m)).T) < z.radius_m + m.radius_m).any():
                    return True
    return False


def test_every_class_is_produced_and_its_geometry_is_what_the_label_says(corpus):
    labelled = Counter(c for g, _ in corpus for c in g.classes)
    assert set(labelled) == set(CLASSES)
    for cls in CLASSES:
        # the seed draws each class with probability 0.25 (two) or 0.5: >= 25 of 200 is > 4 sigma below
        assert labelled[cls] >= 25, (cls, labelled)
    for generated, _ in corpus:
        for cls in generated.classes:
            assert _has_class(generated.scenario, cls), (generated.options.seed, cls)
    assert max(len(g.scenario.uas) for g, _ in corpus) <= 20
    assert max(g.scenario.airspace.x_max_m for g, _ in corpus) > 1000.0


def test_options_fix_counts_classes_and_airspace():
    g = generate_scenario(
        RandomScenarioOptions(seed=3, n_uas=4, n_static=2, n_moving=1, airspace_m=800.0, classes=("behind", "on_line"))
    )
    s = g.scenario
    assert len(s.uas) == 4 and s.airspace.x_max_m == 800.0 and s.stream.max_duration_s == 288.0
    assert g.classes == ("behind", "on_line", "large_airspace")
    notes = ["behind", "on_line", "background static", "background static", "background moving"]
    assert [n.split(":")[0] for n in g.nfz_notes] == notes
    assert _has_class(s, "behind") and _has_class(s, "on_line")
    big = generate_scenario(RandomScenarioOptions(seed=5, n_uas=20, classes=tuple(CLASSES)))
    assert len(big.scenario.uas) == 20 and set(big.classes) == set(CLASSES)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--class", "spiral"], "unknown class 'spiral'"),
        (["--class", "many_uas", "--uas", "3"], "class many_uas needs --uas >= 10, got 3"),
        (["--uas", "0"], "--uas must be >= 1, got 0"),
        (["--airspace-m", "500", "--class", "large_airspace"], "class large_airspace needs --airspace-m > 500"),
        (["--airspace-m", "100", "--static", "30", "--uas", "3"], "no valid scenario in 200 draws"),
        (["-o", "/nonexistent-dir/x.yaml"], "cannot write /nonexistent-dir/x.yaml"),
    ],
)
def test_bad_options_give_one_line_and_status_2(capsys, argv, message):
    assert main(["scenario", "random", "--seed", "1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lawn-swipt scenario: error: ") and message in err[0]


def test_a_generated_file_of_every_geometry_class_plans_without_a_traceback(tmp_path: Path, capsys):
    """`plan` runs on it to the end (whether each reference is safe is the planner's issue-15 work)."""
    path = tmp_path / "all.yaml"
    argv = ["scenario", "random", "--seed", "2", "--uas", "2", "--static", "0", "--moving", "0", "-o", str(path)]
    assert main([*argv, "--class", "overlap", "behind", "on_line", "symmetric", "fast_mover"]) == 0
    capsys.readouterr()
    assert main(["plan", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("scenario random-2: 2 UAS, ") and [line[:6] for line in out[1:]] == ["UAS 1:", "UAS 2:"]
