"""When the conic AO probes other power splits, and when it stops: the probe policy as a value.

The AO alternates the fixed-alpha beam problem and the closed-form split. It stalls (or
creeps) where the SINR rows bind (alpha* = alpha), so once an iteration gains less than
``probe_below`` it *probes*: it tries other splits from the best one (halve the costliest
split; for ``exact`` also double every split, since a warm start can leave alpha too small)
and keeps a probe only if it improves the objective, so the sequence stays monotone.

Across slots (DEVELOPERS.md, "The lockstep slot and its speed"): a slot warm-started from the
previous one probes only if that slot's probes gained, or ``probe_interval`` slots after the
last probe, and stops once an iteration gains less than ``warm_tolerance``; a cold start
iterates to ``tolerance`` and may always probe. This policy trades solves for harvest and
has broken things twice; every transition of :meth:`ProbePolicy.next` has its unit test
(``tests/test_beamforming_probe.py``), and any change to it is checked on the sweep tests and
slot by slot on recorded requests.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

__all__ = ["Action", "AoState", "Decision", "Outcome", "ProbeKind", "ProbePolicy", "StartKind", "probe_split"]

ProbeKind = Literal["halve", "double"]
#: ``warm``: from the previous slot's split; ``cold``: from the default split; ``fixed``: a
#: split that is not optimised (``random-ps``: one beam solve).
StartKind = Literal["warm", "cold", "fixed"]
#: ``step``: the plain AO goes on from the accepted split; ``probe``: try ``Decision.probe``
#: from the best split; ``best``: back to the best split for a plain AO step; ``stop``.
Action = Literal["step", "probe", "best", "stop"]


@dataclass(frozen=True)
class AoState:
    """Where one AO run is: its stopping tolerance, what it may still probe, what it found.

    ``reference`` is the objective of the best split (None before the first solve);
    ``probing`` says the last solve was a probe, ``pending`` the probes left in this round;
    ``converged`` that the iteration which started the round met ``tolerance``.
    """

    tolerance: float
    kinds: tuple[ProbeKind, ...]
    allow_probes: bool
    fixed_split: bool = False
    may_probe: bool = False
    reference: float | None = None
    probing: bool = False
    pending: tuple[ProbeKind, ...] = ()
    converged: bool = False
    probed: bool = False
    gained: bool = False


@dataclass(frozen=True)
class Outcome:
    """One beam solve at the current split, as the policy sees it.

    ``value`` is the objective at the closed-form split of the new beams, ``start_value`` the
    objective of the new beams at the split they were solved for; ``can_probe``: some served
    UAS has a split above 1e-9 at the new point (there is a split to halve).
    """

    ok: bool
    value: float = 0.0
    start_value: float = 0.0
    can_probe: bool = False


@dataclass(frozen=True)
class Decision:
    """What the AO does after a solve: keep its point (``accept``) and then ``action``."""

    state: AoState
    action: Action
    accept: bool = False
    probe: ProbeKind | None = None


@dataclass(frozen=True)
class ProbePolicy:
    """The AO's probe and stop rules (see the module docstring); the constants are relative gains."""

    tolerance: float = 1e-6
    warm_tolerance: float = 1e-4
    probe_interval: int = 10
    probe_below: float = 0.05

    # ---- across slots ----------------------------------------------------------------
    def warm_probes(self, previous_gained: bool, previous_age: int) -> bool:
        """May a slot warm-started from a previous one probe? After a gain, or every interval."""
        return previous_gained or previous_age + 1 >= self.probe_interval

    @staticmethod
    def probe_age(probed: bool, previous_age: int | None) -> int:
        """Slots since the last probe (0: this one), ``previous_age`` None without a previous slot."""
        return 0 if probed or previous_age is None else previous_age + 1

    @staticmethod
    def kinds(scheme: str) -> tuple[ProbeKind, ...]:
        """The probes of a round, in turn: halving for every scheme, doubling too for ``exact``."""
        return ("halve", "double") if scheme == "exact" else ("halve",)

    def start(self, start: StartKind, scheme: str, warm_probes: bool = True) -> AoState:
        """The state of an AO run from a ``start`` split (``warm_probes``: :meth:`warm_probes`)."""
        kinds = self.kinds(scheme)
        if start == "warm":
            return AoState(self.warm_tolerance, kinds, warm_probes, may_probe=warm_probes)
        if start == "cold":
            return AoState(self.tolerance, kinds, True, may_probe=True)
        return AoState(self.tolerance, kinds, warm_probes, fixed_split=True, may_probe=warm_probes)

    # ---- within a slot ---------------------------------------------------------------
    def next(self, state: AoState, outcome: Outcome) -> Decision:
        """The transition after one solve."""
        if state.probing:
            if not outcome.ok or outcome.value <= self._ref(state) * (1.0 + self.tolerance):
                return self._after_failed_probe(state)  # infeasible, or no gain: the next probe
            state = replace(state, probing=False, pending=(), gained=True)
        elif not outcome.ok:
            return Decision(state, "stop")
        return self._accepted(state, outcome)

    def _after_failed_probe(self, state: AoState) -> Decision:
        """The next probe of the round; else back to the plain AO at the best split, unless the
        AO had converged before the round (that step is one its stopping rule declined)."""
        if state.pending:
            nxt = replace(state, pending=state.pending[1:], may_probe=True)
            return Decision(nxt, "probe", probe=state.pending[0])
        if state.converged:
            return Decision(replace(state, probing=False, may_probe=False), "stop")
        return Decision(replace(state, probing=False, may_probe=False), "best")

    def _accepted(self, state: AoState, outcome: Outcome) -> Decision:
        """A new best point: stop, start a probe round, or go on."""
        reference = outcome.start_value if state.reference is None else state.reference
        change = abs(outcome.value - reference) / max(abs(outcome.value), 1e-300)
        state = replace(state, reference=outcome.value)
        if state.fixed_split:
            return Decision(state, "stop", accept=True)
        if change <= self.probe_below and state.may_probe and outcome.can_probe:
            first, *rest = state.kinds
            state = replace(
                state,
                probing=True,
                pending=tuple(rest),
                may_probe=True,
                probed=True,
                converged=change <= state.tolerance,
            )
            return Decision(state, "probe", accept=True, probe=first)
        if change <= state.tolerance:
            return Decision(state, "stop", accept=True)
        may_probe = state.allow_probes and (state.may_probe or change > self.probe_below)
        return Decision(replace(state, may_probe=may_probe), "step", accept=True)

    @staticmethod
    def _ref(state: AoState) -> float:
        if state.reference is None:  # cannot happen: a probe follows an accepted solve
            raise RuntimeError("a probe before any accepted AO iteration")
        return state.reference


def probe_split(kind: ProbeKind, alpha: np.ndarray, served: np.ndarray, harvest: np.ndarray) -> np.ndarray:
    """The probed split from the best one ``alpha`` (``harvest``: its per-UAS P^e).

    ``halve``: the split of the UAS whose split costs the most harvest; ``double``: every
    served split, staying strictly below 1.
    """
    out = alpha.copy()
    if kind == "halve":
        gain = np.where(served, alpha * harvest / np.maximum(1.0 - alpha, 1e-12), -1.0)
        out[int(np.argmax(gain))] *= 0.5
        return out
    return np.where(served & (alpha > 0), np.minimum(2.0 * alpha, 0.5 * (1.0 + alpha)), alpha)
