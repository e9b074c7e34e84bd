"""Sweep trends on a coarse stride of the default flight (quick)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs_bs.beamforming.sweep import flight_slots, mean_history, plot_sweep, run_flight, write_sweep_csv
from protocol.mavlink import command_frame_bits
from protocol.scenario_load import load_scenario, with_overrides

SC = load_scenario()
D = command_frame_bits(False)


@pytest.fixture(scope="module")
def slots():
    return flight_slots(SC, 120)


def test_harvest_rises_with_pmax_and_antennas(slots):
    lo = run_flight(with_overrides(SC, {"base_station.pmax_dbm": 30.0}), "exact", slots, D)
    hi = run_flight(SC, "exact", slots, D)
    assert np.mean(hi["harvest_w"]) > np.mean(lo["harvest_w"])
    few = run_flight(with_overrides(SC, {"base_station.n_antennas": 4}), "exact", slots, D)
    assert np.mean(hi["harvest_w"]) > np.mean(few["harvest_w"])


def test_exact_on_or_above_benchmarks_where_they_serve_the_same_uas(slots):
    ex = run_flight(SC, "exact", slots, D)
    assert np.all(ex["iterations"] <= 20)
    for scheme in ("random-ps", "fairness", "mrt"):
        other = run_flight(SC, scheme, slots, D)
        same = ex["served"] == other["served"]
        # 1e-6 relative: solver tolerance on equal problems (same served set).
        assert np.all(ex["harvest_w"][same] >= other["harvest_w"][same] * (1 - 1e-6)), scheme


# --- SE threshold (Fig. 9) ----------------------------------------------------------------
# R_req = max(D/l, threshold) with D/l = 384/1024 = 0.375 bit/use.
FLOOR = D / SC.link.blocklength
THRESHOLDS = (FLOOR, 0.75, 1.5, 3.0)


def _at_threshold(threshold: float, scheme: str, slots) -> dict:
    return run_flight(with_overrides(SC, {"link.se_threshold_bps_hz": threshold}), scheme, slots, D)


@pytest.fixture(scope="module")
def by_threshold(slots):
    return {s: [_at_threshold(t, s, slots) for t in THRESHOLDS] for s in ("exact", "fairness", "random-ps")}


def test_threshold_below_the_frame_floor_changes_nothing(slots):
    assert pytest.approx(0.375) == FLOOR
    low = _at_threshold(0.1, "exact", slots)
    at = _at_threshold(FLOOR, "exact", slots)
    assert low["rate_req"] == at["rate_req"] == FLOOR
    # Same R_req, same g_min, same deterministic solver path: identical results.
    np.testing.assert_array_equal(low["harvest_w"], at["harvest_w"])


def test_served_sets_shrink_as_the_threshold_rises(by_threshold):
    for scheme, runs in by_threshold.items():
        for lo, hi in itertools.pairwise(runs):
            # As many UAS served at the looser threshold as at the stricter one, slot by slot: a
            # set servable at the stricter is servable at the looser, and the drop decision keeps
            # the most streams (then the most harvest, so which UAS may differ; issue 17).
            assert np.all(hi["served_mask"].sum(axis=1) <= lo["served_mask"].sum(axis=1)), scheme
        assert np.mean(runs[-1]["served"]) < np.mean(runs[0]["served"]), scheme


def _same_set_ratios(lo: dict, hi: dict, key: str = "harvest_w") -> np.ndarray:
    same = np.all(lo["served_mask"] == hi["served_mask"], axis=1)
    return hi[key][same] / lo[key][same]


def test_harvest_falls_as_the_threshold_rises_for_the_same_served_uas(by_threshold):
    """Per slot with the same served set a higher g_min only shrinks the feasible set.

    Dropping a UAS turns its beam into energy, so the flight average is not monotone
    (it rises again above 1 bit/s/Hz); the comparison is therefore per slot and served set.
    exact and random-ps maximise sum P^e (random-ps keeps its seeded draws of alpha, the
    same per slot at every threshold); fairness maximises min_k P^e_k.
    """
    for scheme, runs in by_threshold.items():
        ratios = []
        for lo, hi in itertools.pairwise(runs):
            key = "min_harvest_w" if scheme == "fairness" else "harvest_w"
            for r in (lo, hi):
                r["min_harvest_w"] = np.min(r["harvest_uas_w"], axis=1)
            ratio = _same_set_ratios(lo, hi, key)
            # 1e-6 relative: Clarabel's accuracy (~1e-8) on two problems of equal optimum.
            assert np.all(ratio <= 1.0 + 1e-6), (scheme, ratio)
            ratios.append(ratio)
        allr = np.concatenate(ratios)
        assert allr.size >= 8, scheme  # enough slots compared for the trend to mean something
        assert np.mean(allr) < 0.9, (scheme, np.mean(allr))
    # Flight averages from the floor to 0.75 bit/s/Hz, where (nearly) every UAS is still served.
    for scheme in ("exact", "fairness"):
        lo, hi = by_threshold[scheme][:2]
        assert np.mean(hi["harvest_w"]) < 0.8 * np.mean(lo["harvest_w"]), scheme


# --- convergence (Fig. 5) -----------------------------------------------------------------
def test_ao_converges_within_ten_iterations_and_monotonically(slots):
    warm = run_flight(SC, "exact", slots, D)
    cold = run_flight(SC, "exact", slots, D, warm_start=False)
    fair = run_flight(SC, "fairness", slots, D, warm_start=False)
    # The paper's "no more than 10 iterations" at the default R_req = D/l: measured at this
    # stride exact cold mean 4.9 (max 6), warm 4.4 (max 6), fairness 2, on the 1e-6 rule.
    for run in (warm, cold, fair):
        assert np.mean(run["iterations"]) <= 10.0
        assert np.max(run["iterations"]) <= 20
    assert np.mean(warm["harvest_w"]) >= np.mean(cold["harvest_w"]) * (1 - 1e-3)
    # At a stricter SE threshold (0.5 bit/s/Hz) it does not hold from a cold start (mean ~14
    # iterations, the AO creeps where SINRs bind), but 10 iterations reach within 10 % (0.94).
    strict = run_flight(with_overrides(SC, {"link.se_threshold_bps_hz": 0.5}), "exact", slots, D, warm_start=False)
    assert mean_history(strict["histories"], normalise=True)[9] >= 0.9
    for h in cold["histories"] + warm["histories"] + strict["histories"]:
        steps = np.diff(np.asarray(h)) / np.asarray(h)[1:]
        # Monotone non-decreasing (each step re-solves a problem the last point is feasible
        # for), up to 1e-6 relative for the conic solver's accuracy.
        assert np.all(steps >= -1e-6), steps
    for scheme, limit in (("mrt", 2), ("random-ps", 1)):
        assert np.max(run_flight(SC, scheme, slots, D, warm_start=False)["iterations"]) <= limit, scheme


def test_value_sweep_table_and_figure(tmp_path, by_threshold, slots):
    import csv

    rows = [
        {"x": t, "scheme": s, **r} for s, runs in by_threshold.items() for t, r in zip(THRESHOLDS, runs, strict=True)
    ]
    write_sweep_csv("threshold", rows, slots, tmp_path / "t.csv", SC.control.dt_s)
    with (tmp_path / "t.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(rows)
    for line, r in zip(table, rows, strict=True):
        assert float(line["mean_served"]) == pytest.approx(np.mean(r["served"]), abs=1e-4)
        assert float(line["rate_req_bit_per_use"]) == pytest.approx(max(FLOOR, r["x"]), abs=1e-6)
        assert float(line["mean_energy_per_slot_j"]) == pytest.approx(
            np.mean(r["harvest_w"]) * SC.control.dt_s, rel=1e-8
        )
    png = tmp_path / "t.png"
    plot_sweep("threshold", rows, slots, png, SC.control.dt_s, SC.link.fbl_formula, fixed="test", rate_floor=FLOOR)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 200_000
