"""A slot's compute budget: when the station's deadline is near, the slot ends on its best
certified point (issue 17, 6).

A :class:`SlotBudget` is a setting (wall seconds from the start of ``SlotOptimiser.solve``,
and/or a number of fixed-alpha solves: the latter is a simulated budget that tests use, since
wall time must not decide a test). A :class:`SlotClock` counts one slot's solves against it.
The optimiser consults :meth:`SlotClock.exhausted` only where it could stop with a certified
decision in hand: before a solve that would refine an accepted AO point (an AO iteration, a
probe, a split-search step) and between candidate sets of the drop decision once one of them
has been solved. Before the first accepted point the slot goes on whatever the budget says,
so a slot is never returned uncertified; it is then merely late. A slot ended by the budget
is ``cut_short`` in its decision (logged, counted by ``summary``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["SlotBudget", "SlotClock"]


@dataclass(frozen=True)
class SlotBudget:
    """At most ``wall_s`` seconds from the start of the slot's solve and/or ``solves``
    fixed-alpha solves before the slot stops refining (None: no such limit)."""

    wall_s: float | None = None
    solves: int | None = None


class SlotClock:
    """One slot's spending against a :class:`SlotBudget` (``clock``: seconds, monotone)."""

    def __init__(self, budget: SlotBudget | None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.budget = budget
        self._clock = clock
        self._t0 = clock()
        self.solves = 0
        #: the budget stopped a refinement this slot
        self.cut_short = False

    def solved(self) -> None:
        """One more fixed-alpha solve spent."""
        self.solves += 1

    def exhausted(self) -> bool:
        """Is the budget spent? Asked only where the slot may stop (module docstring); a True
        answer marks the slot cut short."""
        b = self.budget
        if b is None:
            return False
        spent = (b.solves is not None and self.solves >= b.solves) or (
            b.wall_s is not None and self._clock() - self._t0 >= b.wall_s
        )
        self.cut_short = self.cut_short or spent
        return spent
