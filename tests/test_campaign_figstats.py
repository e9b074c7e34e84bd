"""The campaign figures' statistics: interval coverage on synthetic data with a known mean, and
the slot alignments (common slots, equal served sets) on hand-made keys.

Coverage is counted over many seeded replications; each bound is a few binomial standard errors
around the nominal 95 % (sd = sqrt(0.95 * 0.05 / trials)), and the Generators are seeded, so the
counts are fixed numbers, not flaky draws.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lawn_swipt.campaign.figstats import (
    bootstrap_ci,
    cluster_t_interval,
    common_keys,
    dkw_halfwidth,
    ecdf,
    equal_served_keys,
    padded_histories,
    t_interval,
)


def _coverage(intervals: list, truth: float) -> float:
    return float(np.mean([c.low <= truth <= c.high for c in intervals]))


def test_t_interval_covers_a_known_mean_95_percent() -> None:
    rng = np.random.default_rng(19)
    trials = 1000  # binomial sd of the coverage 0.0069
    ci = [t_interval(rng.normal(3.0, 2.0, size=8)) for _ in range(trials)]
    assert 0.93 <= _coverage(ci, 3.0) <= 0.97
    one = t_interval([1.0, 2.0, 3.0])
    # mean 2, s = 1, t_{0.975, 2} = 4.3027: half-width 4.3027 / sqrt(3)
    assert one.estimate == 2.0 and one.halfwidth == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert math.isnan(t_interval([5.0]).low) and t_interval([]).n == 0


def test_cluster_interval_covers_where_a_slot_interval_does_not() -> None:
    """Slots of one flight share the flight's offset: the t interval over flight means covers the
    mean of the flight distribution; the naive one over all slots is far too narrow."""
    rng = np.random.default_rng(7)
    trials, flights, slots = 400, 6, 20  # coverage sd 0.011
    clustered, naive = [], []
    for _ in range(trials):
        offset = rng.normal(0.0, 1.0, size=flights)
        values = (offset[:, None] + rng.normal(0.0, 1.0, size=(flights, slots))).ravel()
        labels = np.repeat(np.arange(flights), slots)
        clustered.append(cluster_t_interval(values, labels))
        naive.append(t_interval(values))
    assert 0.91 <= _coverage(clustered, 0.0) <= 0.99
    assert _coverage(naive, 0.0) < 0.75
    assert clustered[0].n == flights
    # one flight: the interval over its slots
    single = cluster_t_interval([1.0, 2.0, 3.0], [0, 0, 0])
    assert single.n == 3 and single.estimate == 2.0


def test_bootstrap_median_interval_covers() -> None:
    rng = np.random.default_rng(3)
    boot = np.random.default_rng(4)
    trials = 200  # coverage sd 0.015; the percentile interval of a median runs a little wide or narrow
    ci = [bootstrap_ci(rng.exponential(1.0, size=40), np.median, boot, n_boot=400) for _ in range(trials)]
    assert 0.89 <= _coverage(ci, math.log(2.0)) <= 0.99
    # resampling whole clusters: every value of a cluster comes along
    c = bootstrap_ci([1.0, 1.0, 5.0, 5.0], np.mean, np.random.default_rng(0), clusters=[0, 0, 1, 1], n_boot=200)
    assert c.n == 2 and c.low >= 1.0 and c.high <= 5.0
    a = bootstrap_ci([1.0, 2.0, 3.0], np.mean, np.random.default_rng(5), n_boot=100)
    b = bootstrap_ci([1.0, 2.0, 3.0], np.mean, np.random.default_rng(5), n_boot=100)
    assert (a.low, a.high) == (b.low, b.high)  # a seeded Generator gives the same interval


def test_dkw_band_holds_over_the_whole_cdf() -> None:
    rng = np.random.default_rng(11)
    n, trials = 60, 400
    eps = dkw_halfwidth(n)
    assert eps == pytest.approx(math.sqrt(math.log(40.0) / 120.0))
    inside = 0
    for _ in range(trials):
        v, y = ecdf(rng.uniform(size=n))
        # sup |F_n - F| for U(0, 1): at each jump, both sides of the step
        sup = max(np.max(np.abs(y - v)), np.max(np.abs(y - 1.0 / n - v)))
        inside += sup <= eps
    assert inside / trials >= 0.93  # DKW is conservative: the nominal 95 % is a floor


def test_common_and_equal_served_keys() -> None:
    keys = {"exact": {1, 2, 3, 4}, "paper": {2, 4}, "mrt": {1, 2, 4}}
    assert common_keys(keys) == {2, 4}
    served = {
        "exact": {1: "1,2,3", 2: "1,2", 3: "1,2", 4: "2"},
        "mrt": {1: "1,2,3", 2: "1", 3: "1,2", 5: "2"},
    }
    # key 2: different sets; key 4 and 5: only one scheme has them
    assert equal_served_keys(served) == {1, 3}


def test_padded_histories() -> None:
    h = padded_histories([(1.0, 2.0), (4.0,), ()])
    assert h.tolist() == [[1.0, 2.0], [4.0, 4.0]]
    assert padded_histories([(1.0, 2.0)], normalise=True).tolist() == [[0.5, 1.0]]
