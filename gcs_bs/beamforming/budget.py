"""A slot's compute budget: when the station's deadline is near, the slot ends on its best
certified point, and at the deadline on a safe decision (issue 17, 6).

A :class:`SlotBudget` is a setting with two limits, each in wall seconds from the start of
``SlotOptimiser.solve`` and/or in fixed-alpha solves (the solve counts are a simulated budget
that tests use, since wall time must not decide a test):

* the soft limit (``wall_s``, ``solves``): the optimiser consults :meth:`SlotClock.exhausted`
  only where it could stop with a certified decision in hand: before a solve that would
  refine an accepted AO point (an AO iteration, a probe, a split-search step) and between
  candidate sets of the drop decision once one of them has been solved. A slot ended there is
  ``cut_short`` in its decision (logged, counted by ``summary``).
* the hard limit (``deadline_s``, ``deadline_solves``): :meth:`SlotClock.check` runs before
  every fixed-alpha solve and every stream test, accepted point or not, and raises
  :class:`SlotDeadline` once it has passed; ``SlotOptimiser.solve`` then returns the safe
  decision (the previous slot's beams at this slot's channels, or MRT: closed forms only,
  ``gcs_bs.beamforming.fallback``), flagged ``deadline``. So a slot's work is bounded by the
  deadline plus one solve, whatever the geometry, instead of by the time its first
  certified point takes.

The clock also charges the slot's CPU time (``time.process_time``) to phases
(:meth:`SlotClock.phase`: the exact stream test, the AO, the split search, the final
construction), exclusive of the phases nested inside them, for the timing record.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from gcs_bs.solver_guard import SlotDeadline, is_deadline

__all__ = ["SlotBudget", "SlotClock", "SlotDeadline", "is_deadline", "preempting"]


@dataclass(frozen=True)
class SlotBudget:
    """The soft limit (``wall_s`` seconds from the start of the slot's solve and/or ``solves``
    fixed-alpha solves: stop refining) and the hard one (``deadline_s`` / ``deadline_solves``:
    stop, on the safe decision if no certified point is in hand); None: no such limit."""

    wall_s: float | None = None
    solves: int | None = None
    deadline_s: float | None = None
    deadline_solves: int | None = None
    #: ``deadline_s`` also preempts a solve in progress (:func:`preempting`: a SIGALRM timer;
    #: the station's real-time main thread only)
    preempt: bool = False


class SlotClock:
    """One slot's spending against a :class:`SlotBudget` (``clock``: seconds, monotone;
    ``cpu``: this process's CPU seconds)."""

    def __init__(
        self,
        budget: SlotBudget | None,
        clock: Callable[[], float] = time.perf_counter,
        cpu: Callable[[], float] = time.process_time,
    ) -> None:
        self.budget = budget
        self._clock, self._cpu = clock, cpu
        self._t0 = clock()
        self.solves = 0
        #: the budget stopped a refinement this slot
        self.cut_short = False
        #: the hard limit passed this slot (the safe decision flew)
        self.deadline = False
        #: CPU seconds by phase, exclusive of nested phases (:meth:`phase`)
        self.cpu_s: dict[str, float] = {}
        self._phases: list[str] = ["other"]
        self._mark = cpu()
        self._held = 0  # inside held(): the timer's signal is deferred
        self._deferred = False

    def solved(self) -> None:
        """One more fixed-alpha solve spent."""
        self.solves += 1

    def _past(self, solves: int | None, wall_s: float | None) -> bool:
        return (solves is not None and self.solves >= solves) or (
            wall_s is not None and self._clock() - self._t0 >= wall_s
        )

    def exhausted(self) -> bool:
        """Is the soft budget (or the hard one) spent? Asked only where the slot may stop with
        a certified point (module docstring); a True answer marks the slot cut short."""
        b = self.budget
        if b is None:
            return False
        spent = self._past(b.solves, b.wall_s) or self._past(b.deadline_solves, b.deadline_s)
        self.cut_short = self.cut_short or spent
        return spent

    def past_deadline(self) -> bool:
        """Has the hard limit passed? (Never raises: what a compiled solver's callback asks,
        ``BeamConic.stop``.)"""
        b = self.budget
        return self.deadline or (b is not None and self._past(b.deadline_solves, b.deadline_s))

    def has_deadline(self) -> bool:
        """Does this slot's budget have a hard limit?"""
        b = self.budget
        return b is not None and (b.deadline_s is not None or b.deadline_solves is not None)

    def check(self) -> None:
        """Raise :class:`SlotDeadline` if the hard limit has passed (asked before every solve
        and stream test, module docstring; where a certified point is in hand
        :meth:`exhausted` has already stopped the slot)."""
        b = self.budget
        if b is not None and self._past(b.deadline_solves, b.deadline_s):
            self.deadline = True
            raise SlotDeadline

    @contextmanager
    def held(self) -> Iterator[None]:
        """While inside (a compiled solver that calls back into Python, ``BeamConic.hold``),
        the preempting timer only marks the deadline; it is raised here on the way out."""
        self._held += 1
        try:
            yield
        finally:
            self._held -= 1
        if self._held == 0 and self._deferred:
            self._deferred = False
            raise SlotDeadline

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Charge the CPU time spent inside to ``name`` (nested phases to themselves)."""
        self._charge()
        self._phases.append(name)
        try:
            yield
        finally:
            self._charge()
            self._phases.pop()

    def _charge(self) -> None:
        now = self._cpu()
        top = self._phases[-1]
        self.cpu_s[top] = self.cpu_s.get(top, 0.0) + (now - self._mark)
        self._mark = now

    def cpu_by_phase(self) -> dict[str, float]:
        """CPU seconds by phase so far (``other``: outside every phase)."""
        self._charge()
        return dict(self.cpu_s)


@contextmanager
def preempting(clock: SlotClock) -> Iterator[None]:
    """While inside, the clock's ``deadline_s`` raises :class:`SlotDeadline` wherever the slot's
    Python code is (a SIGALRM interval timer), if its budget asks to ``preempt`` and this is the
    main thread (signals are delivered there only); otherwise a no-op. Safe to interrupt: the
    solvers keep their state only once a solve returned normally (``BeamConic``), and the
    caller discards every partial result of the slot for the safe decision."""
    b = clock.budget
    if b is None or b.deadline_s is None or not b.preempt or threading.current_thread() is not threading.main_thread():
        yield
        return
    left = b.deadline_s - (clock._clock() - clock._t0)
    if left <= 0.0:
        clock.deadline = True
        raise SlotDeadline
    armed = [True]

    def alarm(signum: int, frame: object) -> None:
        if armed[0]:
            armed[0] = False
            clock.deadline = clock.cut_short = True
            if clock._held:  # inside a compiled solver's callback: raised once it returned
                clock._deferred = True
                return
            raise SlotDeadline

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, left)
    try:
        yield
    finally:
        try:
            armed[0] = False  # a signal from here on is ignored
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, previous)
