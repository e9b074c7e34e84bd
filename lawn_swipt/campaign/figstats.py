"""Confidence intervals for the campaign figures, and the slot alignments that keep comparisons fair.

Methods (the README's "The paper's figures" names them):

- a mean over slots and seeds: each seed's (flight's) slots are averaged first, then a Student
  t interval is taken over the per-seed means (:func:`cluster_t_interval`); the slots of one
  flight are correlated, the seeds are independent draws. With one seed the interval is a t
  interval over its slots, an interval for that flight's average (slots treated as a sample of
  its slots).
- a median (Fig. 4): percentile bootstrap over seeds (every UAS of a resampled seed comes
  along), from a seeded ``numpy.random.Generator`` (:func:`bootstrap_ci`).
- an empirical CDF (Fig. 4): the Dvoretzky-Kiefer-Wolfowitz band, ``sqrt(ln(2/a) / 2n)``
  either side (:func:`dkw_halfwidth`), simultaneous over the whole curve.
- comparisons between schemes use the same slots: :func:`common_keys` keeps only (point, seed,
  slot) keys every scheme has, and :func:`equal_served_keys` only those where every scheme
  serves the same set of UAS, so no scheme wins by serving fewer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "CI_LEVEL",
    "MeanCI",
    "bootstrap_ci",
    "cluster_t_interval",
    "common_keys",
    "dkw_halfwidth",
    "ecdf",
    "equal_served_keys",
    "padded_histories",
    "t_interval",
]

_K = TypeVar("_K", bound=Hashable)

#: Two-sided confidence level of every interval drawn.
CI_LEVEL: float = 0.95


@dataclass(frozen=True)
class MeanCI:
    """An estimate with its two-sided interval; ``n`` is the number of independent units."""

    estimate: float
    low: float
    high: float
    n: int

    @property
    def halfwidth(self) -> float:
        """Half the interval's width (nan when undefined)."""
        return (self.high - self.low) / 2.0

    def text(self, scale: float = 1.0, digits: int = 3) -> str:
        """``est [low, high]`` scaled, for tables and the README."""
        return f"{self.estimate * scale:.{digits}g} [{self.low * scale:.{digits}g}, {self.high * scale:.{digits}g}]"


def t_interval(values: Sequence[float] | np.ndarray, level: float = CI_LEVEL) -> MeanCI:
    """Student t interval for the mean of independent values (nan bounds with fewer than 2)."""
    from scipy.special import stdtrit  # the t quantile as a ufunc (scipy.stats' ppf costs ~ms a call)

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return MeanCI(math.nan, math.nan, math.nan, 0)
    mean = float(np.mean(v))
    if n < 2:
        return MeanCI(mean, math.nan, math.nan, n)
    half = float(stdtrit(n - 1, 0.5 + level / 2.0)) * float(np.std(v, ddof=1)) / math.sqrt(n)
    return MeanCI(mean, mean - half, mean + half, n)


def cluster_t_interval(
    values: Sequence[float] | np.ndarray, clusters: Sequence[Hashable] | np.ndarray, level: float = CI_LEVEL
) -> MeanCI:
    """Mean over clusters (seeds) of each cluster's mean, with a t interval over the clusters.

    With a single cluster, the t interval over its values (the slots of one flight).
    """
    v = np.asarray(values, dtype=float)
    c = np.asarray(clusters)
    if v.shape[0] != c.shape[0]:
        raise ValueError(f"{v.shape[0]} values but {c.shape[0]} cluster labels")
    keep = np.isfinite(v)
    v, c = v[keep], c[keep]
    labels = list(dict.fromkeys(c.tolist()))
    if len(labels) < 2:
        return t_interval(v, level)
    means = np.array([np.mean(v[c == lab]) for lab in labels])
    return t_interval(means, level)


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[..., Any],
    rng: np.random.Generator,
    clusters: Sequence[Hashable] | np.ndarray | None = None,
    n_boot: int = 2000,
    level: float = CI_LEVEL,
) -> MeanCI:
    """Percentile bootstrap interval of ``statistic`` (called as ``statistic(a, axis=-1)``, as
    ``np.median``); resamples whole clusters when given."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return MeanCI(math.nan, math.nan, math.nan, 0)
    est = float(statistic(v, axis=-1))
    if clusters is None:
        groups = [v[i : i + 1] for i in range(v.size)]
    else:
        c = np.asarray(clusters)
        groups = [v[c == lab] for lab in dict.fromkeys(c.tolist())]
    if len(groups) < 2:
        return MeanCI(est, math.nan, math.nan, len(groups))
    draws = rng.integers(0, len(groups), size=(n_boot, len(groups)))
    if len({g.size for g in groups}) == 1:  # equal clusters: one array op for every resample
        stats = np.asarray(statistic(np.stack(groups)[draws].reshape(n_boot, -1), axis=-1), dtype=float)
    else:
        stats = np.array([float(statistic(np.concatenate([groups[i] for i in row]), axis=-1)) for row in draws])
    lo, hi = np.quantile(stats, [0.5 - level / 2.0, 0.5 + level / 2.0])
    return MeanCI(est, float(lo), float(hi), len(groups))


def dkw_halfwidth(n: int, level: float = CI_LEVEL) -> float:
    """Half-width of the DKW confidence band of an empirical CDF of ``n`` iid values."""
    if n < 1:
        return math.nan
    return math.sqrt(math.log(2.0 / (1.0 - level)) / (2.0 * n))


def ecdf(values: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and their empirical CDF heights i/n."""
    v = np.sort(np.asarray(values, dtype=float))
    return v, np.arange(1, v.size + 1) / max(v.size, 1)


def common_keys(keys_by_scheme: dict[str, set[_K]]) -> set[_K]:
    """The keys every scheme has (the same slots for every scheme of a point)."""
    sets = list(keys_by_scheme.values())
    if not sets:
        return set()
    out = set(sets[0])
    for s in sets[1:]:
        out &= s
    return out


def equal_served_keys(served_by_scheme: dict[str, dict[_K, str]]) -> set[_K]:
    """Keys (point, seed, slot) that every scheme has and where every scheme serves the same set."""
    common = common_keys({s: set(d) for s, d in served_by_scheme.items()})
    return {k for k in common if len({d[k] for d in served_by_scheme.values()}) == 1}


def padded_histories(histories: Sequence[Sequence[float]], normalise: bool = False) -> np.ndarray:
    """(slots, iterations) array of AO histories, each padded with its final value.

    With ``normalise`` each row is divided by its final value, so slots of very different
    harvest weigh the same (as ``gcs_bs.beamforming.sweep_stats.mean_history``).
    """
    kept = [np.asarray(h, dtype=float) for h in histories if len(h)]
    if not kept:
        return np.zeros((0, 0))
    longest = max(h.shape[0] for h in kept)
    padded = np.array([np.concatenate([h, np.full(longest - h.shape[0], h[-1])]) for h in kept])
    if normalise:
        padded = padded / np.where(padded[:, -1:] > 0, padded[:, -1:], 1.0)
    return padded
