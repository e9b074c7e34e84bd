"""Where every random draw of a vehicle comes from: seeded Generators, one stream per purpose.

The wind of UAS ``k`` in run ``seed_index`` uses ``default_rng([seed, seed_index, k])`` (the
in-process ``track`` loop and the networked vehicle share this, so both fly the same wind);
the decode draw of slot ``n`` uses its own ``default_rng([seed, seed_index, k, n, 1])``, so
a lost or reordered datagram never shifts the draws of later slots.
"""

from __future__ import annotations

import numpy as np

__all__ = ["decode_uniform", "wind_rng"]

_DECODE_STREAM = 1


def wind_rng(seed: int, uas_id: int, seed_index: int = 0) -> np.random.Generator:
    """The Generator of UAS ``uas_id``'s wind gusts."""
    return np.random.default_rng([seed, seed_index, uas_id])


def decode_uniform(seed: int, uas_id: int, slot: int, seed_index: int = 0) -> float:
    """The uniform U(0, 1) drawn for the decode of slot ``slot``: decoded when it is >= eps."""
    return float(np.random.default_rng([seed, seed_index, uas_id, slot, _DECODE_STREAM]).random())
