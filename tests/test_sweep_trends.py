"""Sweep trends on a coarse stride of the default flight (quick)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bs.beamforming.sweep import flight_slots, run_flight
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
