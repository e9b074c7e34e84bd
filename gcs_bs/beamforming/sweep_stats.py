"""Statistics of the AO histories a sweep records, shared by its table (``sweep``) and its
figures (``sweep_plot``)."""

from __future__ import annotations

import numpy as np

__all__ = ["CONVERGED_WITHIN", "iterations_to_within", "mean_history"]

#: Relative distance to the final value that counts as "converged" in Fig. 5's summary.
CONVERGED_WITHIN: float = 0.01


def mean_history(histories: list[tuple[float, ...]], normalise: bool = False) -> np.ndarray:
    """Average over slots of the per-iteration harvest, each padded with its final value.

    With ``normalise`` each slot's history is divided by its final value first, so slots of
    very different harvest (microwatts near the BS, tenths far away) weigh the same.
    """
    kept = [np.asarray(h, dtype=float) for h in histories if len(h)]
    if not kept:
        return np.zeros(0)
    longest = max(h.shape[0] for h in kept)
    padded = np.array([np.concatenate([h, np.full(longest - h.shape[0], h[-1])]) for h in kept])
    if normalise:
        padded = padded / np.where(padded[:, -1:] > 0, padded[:, -1:], 1.0)
    return padded.mean(axis=0)


def iterations_to_within(history: tuple[float, ...], rel: float = CONVERGED_WITHIN) -> int:
    """First AO iteration (1-based) whose sum P^e is within ``rel`` of the final one (0 if none)."""
    h = np.asarray(history, dtype=float)
    if h.size == 0:
        return 0
    close = np.abs(h - h[-1]) <= rel * abs(h[-1])
    return int(np.argmax(close)) + 1
