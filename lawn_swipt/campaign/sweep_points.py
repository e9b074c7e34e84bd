"""Per-point statistics of slot-sweep rows (Figs. 5-9), every comparison on the same slots.

A slot sample is keyed (x, flight, slot): x the swept value, flight the (scenario, seed) the
slot belongs to, slot its index in that flight. At each x only the keys every scheme has are
used (:func:`figstats.common_keys`), so a scheme sampled more coarsely is not averaged over other
slots than the rest. Harvest "at equal served sets" compares each scheme with a reference
scheme on the keys where both serve the same UAS: the per-slot ratio harvest / reference
harvest, averaged per flight and then over flights (:func:`figstats.cluster_t_interval`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lawn_swipt.campaign.figstats import MeanCI, cluster_t_interval, common_keys, equal_served_keys
from lawn_swipt.campaign.figtable import CampaignTable

__all__ = [
    "SLOT_COLUMNS",
    "PointStats",
    "SlotView",
    "flight_labels",
    "point_stats",
    "slot_view",
]

#: Columns every slot figure reads (``served_set`` only for the equal-served-set comparison).
SLOT_COLUMNS: tuple[str, ...] = ("seed", "scheme", "slot", "sum_harvest_w", "served")


def flight_labels(table: CampaignTable) -> np.ndarray:
    """Which flight each row belongs to: its scenario (when the table has several) and seed."""
    seeds = [f"{s:g}" if isinstance(s, float) else str(s) for s in table.col("seed").tolist()]
    if table.has("scenario") and len(set(table.col("scenario").tolist())) > 1:
        return np.array([f"{a}/{b}" for a, b in zip(table.col("scenario").tolist(), seeds, strict=True)])
    return np.array(seeds)


@dataclass(frozen=True, eq=False)
class SlotView:
    """Row index of every (x, flight, slot) key per scheme; x is 0 for a one-point sweep."""

    table: CampaignTable
    x_name: str | None
    rows: dict[str, dict[tuple[float, str, int], int]]

    @property
    def schemes(self) -> list[str]:
        return list(self.rows)

    def xs(self) -> list[float]:
        """The swept values, ascending."""
        return sorted({k[0] for d in self.rows.values() for k in d})


def slot_view(table: CampaignTable, x_name: str | None) -> SlotView:
    """Index a table's slot rows by scheme and (x, flight, slot); a repeated key keeps the last row."""
    table.require(SLOT_COLUMNS + ((x_name,) if x_name else ()), "a slot figure")
    flights = flight_labels(table)
    slots = table.col("slot").astype(float).astype(int)
    x = table.col(x_name).astype(float) if x_name else np.zeros(len(table))
    rows: dict[str, dict[tuple[float, str, int], int]] = {}
    for i, s in enumerate(table.col("scheme").tolist()):
        rows.setdefault(str(s), {})[(float(x[i]), str(flights[i]), int(slots[i]))] = i
    return SlotView(table, x_name, rows)


@dataclass(frozen=True)
class PointStats:
    """One (x, scheme): harvest and served count on the common slots, and the ratio to the
    reference scheme on the slots where both serve the same UAS set."""

    x: float
    scheme: str
    n_slots: int
    n_flights: int
    harvest_w: MeanCI
    served: MeanCI
    ratio_equal: MeanCI
    n_equal: int
    harvest_all_equal_w: MeanCI
    n_all_equal: int


def _same_x(keys: set[tuple[float, str, int]], x: float) -> set[tuple[float, str, int]]:
    return {k for k in keys if k[0] == x}


def _stat(view: SlotView, scheme: str, keys: list, column: str) -> MeanCI:
    idx = [view.rows[scheme][k] for k in keys]
    return cluster_t_interval(view.table.col(column)[idx].astype(float), [k[1] for k in keys])


def _served_labels(view: SlotView) -> Callable[[str, tuple[float, str, int]], str]:
    """The UAS set a slot's decision serves. A decision that meets no SINR targets (``feasible``
    0) or is the station's safe fallback (``fallback`` 1, uncertified) serves no set and matches
    no other scheme's slot: comparing its harvest would reward missing the targets. (Rows from
    before a column existed read as empty: feasible, no fallback.)"""
    t = view.table
    sets = t.col("served_set")
    n = len(sets)
    feasible = t.col("feasible").astype(float) if t.has("feasible") else np.ones(n)
    fallback = t.col("fallback").astype(float) if t.has("fallback") else np.zeros(n)
    unserved = (feasible == 0) | (np.nan_to_num(fallback) != 0)

    def label(scheme: str, key: tuple[float, str, int]) -> str:
        row = view.rows[scheme][key]
        return f"{scheme}: none" if unserved[row] else str(sets[row])

    return label


def point_stats(view: SlotView, reference: str) -> list[PointStats]:
    """Statistics of every (x, scheme), x ascending, schemes in table order."""
    has_sets = view.table.has("served_set")
    served_label = _served_labels(view) if has_sets else None
    harvest = view.table.col("sum_harvest_w").astype(float)
    out = []
    for x in view.xs():
        # A scheme with no rows at x (a campaign still running) is left out of the point.
        at_x = {s: k for s, d in view.rows.items() if (k := _same_x(set(d), x))}
        keys = sorted(common_keys(at_x), key=lambda k: (k[1], k[2]))
        sets: dict[str, dict[tuple[float, str, int], str]] = {}
        if has_sets:
            assert served_label is not None
            sets = {s: {k: served_label(s, k) for k in keys} for s in at_x}
        all_equal = sorted(equal_served_keys(sets), key=lambda k: (k[1], k[2])) if has_sets else []
        for s in at_x:
            ratio, n_eq = MeanCI(math.nan, math.nan, math.nan, 0), 0
            if has_sets and reference in at_x:
                pair = [k for k in keys if sets[s][k] == sets[reference][k]]
                ref_h = harvest[[view.rows[reference][k] for k in pair]]
                own_h = harvest[[view.rows[s][k] for k in pair]]
                ok = ref_h > 0
                n_eq = int(np.sum(ok))
                ratio = cluster_t_interval(own_h[ok] / ref_h[ok], [k[1] for k, g in zip(pair, ok, strict=True) if g])
            out.append(
                PointStats(
                    x=x,
                    scheme=s,
                    n_slots=len(keys),
                    n_flights=len({k[1] for k in keys}),
                    harvest_w=_stat(view, s, keys, "sum_harvest_w"),
                    served=_stat(view, s, keys, "served"),
                    ratio_equal=ratio,
                    n_equal=n_eq,
                    harvest_all_equal_w=_stat(view, s, all_equal, "sum_harvest_w")
                    if all_equal
                    else MeanCI(math.nan, math.nan, math.nan, 0),
                    n_all_equal=len(all_equal),
                )
            )
    return out
