"""Closed-loop tracking on the paper scenario: the paper's claims as they hold, and NFZ clearance."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from lawn_swipt.loop import PAPER_SPECS, ControllerSpec, fly, plan_for_seed, random_entry_points, run_seed
from protocol.scenario_load import load_scenario

N_SEEDS = 20


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def default_seed(scenario):
    _, refs = plan_for_seed(scenario, 0)
    return {spec.label: fly(scenario, refs, spec, 0) for spec in PAPER_SPECS}


@pytest.fixture(scope="module")
def twenty_seeds(scenario):
    specs = (ControllerSpec("mpc", 10), ControllerSpec("mpc", 20))
    with ProcessPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(run_seed, [scenario] * N_SEEDS, range(N_SEEDS), [specs] * N_SEEDS))
    return [r for per_seed in runs for r in per_seed]


def test_default_seed_mpc_nc20_beats_lqr_and_pid(default_seed):
    rmse = {lab: {t.uas_id: t.rmse_m for t in res.tracks} for lab, res in default_seed.items()}
    for uas_id in rmse["lqr"]:
        # The paper's claim (Fig. 4) as it holds here: MPC at Nc = 20 beats LQR and PID for
        # every UAS, and Nc = 20 beats Nc = 10. At Nc = 10 (a 1 s look-ahead, R on the
        # increments) MPC does NOT beat the practitioner-tuned PID nor, for every UAS, LQR:
        # reported in the README, not asserted away.
        assert rmse["mpc-N20"][uas_id] < rmse["lqr"][uas_id]
        assert rmse["mpc-N20"][uas_id] < rmse["pid"][uas_id]
        assert rmse["mpc-N20"][uas_id] < rmse["mpc-N10"][uas_id]
    for res in default_seed.values():
        assert all(t.arrived for t in res.tracks)
        assert all(t.failed_solves == 0 for t in res.tracks)


def test_twenty_seeds_nc20_no_worse_than_nc10_and_clearance(twenty_seeds):
    by = {lab: [t for r in twenty_seeds if r.label == lab for t in r.tracks] for lab in ("mpc-N10", "mpc-N20")}
    assert len(by["mpc-N10"]) == N_SEEDS * 3
    mean10 = np.mean([t.rmse_m for t in by["mpc-N10"]])
    mean20 = np.mean([t.rmse_m for t in by["mpc-N20"]])
    assert mean20 <= mean10
    for lab, tracks in by.items():
        assert all(t.arrived for t in tracks), lab
        # keep-out rows on (the default): the flown path never enters an NFZ (physical radius,
        # at the NFZ's position at that time); sampled every 0.1 s, a path bending round a
        # circle of radius >= 22 m sags at most (1.6 m)^2 / (8 x 22 m) = 1.5 cm between samples
        assert min(t.min_clearance_m for t in tracks) >= 0.015, lab


def test_entry_points_on_boundary_and_deterministic(scenario):
    a = random_entry_points(scenario, np.random.default_rng(1))
    b = random_entry_points(scenario, np.random.default_rng(1))
    assert a == b
    for x, y in a.values():
        on_edge = min(
            abs(x - scenario.airspace.x_min_m),
            abs(x - scenario.airspace.x_max_m),
            abs(y - scenario.airspace.y_min_m),
            abs(y - scenario.airspace.y_max_m),
        )
        assert on_edge < 1e-9
        for zone in scenario.nfz:
            assert np.hypot(x - zone.centre_m[0], y - zone.centre_m[1]) > zone.radius_m + zone.margin_m


def test_track_cli_reports_and_rejects(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "lawn_swipt.cli",
            "track",
            "--controller",
            "pid",
            "--json",
            str(tmp_path / "m.json"),
            "--plot",
            str(tmp_path / "p.png"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "RMSE" in out.stdout and (tmp_path / "p.png").stat().st_size > 10_000
    bad = subprocess.run(
        [sys.executable, "-m", "lawn_swipt.cli", "track", "--horizon", "0"], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
