"""The conic AO of Section V-B: the fixed-alpha beam problem alternated with the closed-form split.

This module does the numbers of each iteration (a :class:`~gcs_bs.beamforming.conic.BeamConic`
solve, the split, the harvest); what to do next (go on, probe another split, stop) is the
:class:`~gcs_bs.beamforming.probe.ProbePolicy`'s.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs_bs.beamforming.alpha_search import SearchPoint, harvest_gradient, search_split
from gcs_bs.beamforming.budget import SlotClock, SlotDeadline
from gcs_bs.beamforming.conic import BeamConic, ConicResult
from gcs_bs.beamforming.geometry import closed_form_alpha, lift
from gcs_bs.beamforming.probe import AoState, Outcome, ProbePolicy, probe_split
from gcs_bs.beamforming.problem import AoResult, SlotProblem
from protocol.link import harvested_power_w

__all__ = ["conic_ao"]


@dataclass(frozen=True, eq=False)
class _Point:
    """An iterate: reduced blocks ``y``, the split, its per-UAS harvest and objective (normalised)."""

    y: np.ndarray
    alpha: np.ndarray
    harvest: np.ndarray
    value: float


@dataclass(eq=False)
class _Trace:
    """What one AO run accumulates: every solve's status and time, the accepted iterates."""

    noise_w: float
    objective: list[float] = field(default_factory=list)
    harvest: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    solver_time_s: float = 0.0
    search_solves: int = 0
    search_gained: bool = False
    curvature: np.ndarray | None = None
    best: _Point | None = None
    #: the split and solve whose beams gave ``best`` (the split search starts there)
    best_solve: tuple[np.ndarray, ConicResult] | None = None

    def solved(self, res: ConicResult) -> None:
        self.statuses.append(res.status)
        self.solver_time_s += res.solve_time_s

    def accept(self, point: _Point) -> None:
        self.objective.append(point.value * self.noise_w)
        self.harvest.append(float(np.sum(point.harvest)) * self.noise_w)
        self.best = point


def _objective(fairness: bool, ell: np.ndarray) -> Callable[[np.ndarray], float]:
    """The scheme's objective of per-UAS harvests: min_k P^e_k / ell_k (fairness) or the sum."""
    if fairness:
        return lambda p: float(np.min(p / ell))
    return lambda p: float(np.sum(p))


def _evaluate(
    problem: SlotProblem, res: ConicResult, alpha: np.ndarray, fixed_split: bool, value: Callable[[np.ndarray], float]
) -> tuple[_Point, Outcome]:
    """The closed-form split for the solved beams (kept as is for a fixed split) and the outcome."""
    y, rec = res.y, res.received
    trace = float(np.sum(np.trace(y, axis1=1, axis2=2)))
    if trace > 1.0:  # solver round-off beyond the budget: scale back onto it
        y, rec = y / trace, rec / trace
    k, served = problem.n_uas, problem.served
    own = rec[np.arange(k), np.arange(k)]
    p_r = rec.sum(axis=1) + 1.0
    if fixed_split:
        new_alpha = alpha
    else:
        cf, _ = closed_form_alpha(own, p_r - own, problem.g_min, problem.n_p, problem.alpha_max(p_r))
        new_alpha = np.where(served, cf, 0.0)
    pe_before = harvested_power_w(problem.eta, np.where(served, alpha, 0.0), p_r)
    pe_after = harvested_power_w(problem.eta, new_alpha, p_r)
    point = _Point(y, new_alpha, pe_after, value(pe_after))
    can_probe = bool(np.any(served & (new_alpha > 1e-9)))
    return point, Outcome(True, point.value, value(pe_before), can_probe)


def conic_ao(
    problem: SlotProblem,
    conic: BeamConic,
    alpha0: np.ndarray,
    state: AoState,
    policy: ProbePolicy,
    max_iterations: int,
    search_factor: float = 0.1,
    max_search_solves: int = 12,
    curvature: np.ndarray | None = None,
    clock: SlotClock | None = None,
) -> AoResult:
    """Alternate ``conic`` (its kind and fairness say the scheme) and the split from ``alpha0``;
    for ``exact`` then the quasi-Newton split search until a step's predicted gain is below
    ``search_factor`` times the run's tolerance (relative), within ``max_search_solves``
    solves (0: none), its first step scaled by ``curvature`` (the previous slot's, if any).
    ``clock`` counts the solves; once a point is accepted, a spent budget ends the run on the
    best point; before one, a passed deadline raises ``SlotDeadline`` (:mod:`~gcs_bs.beamforming.budget`)."""
    red = problem.red
    directions = red.c / np.sqrt(red.norms2)[:, None] if conic.kind == "mrt" else None
    value = _objective(conic.fairness, problem.ell)
    trace = _Trace(problem.noise_w)
    try:
        state = _iterate(problem, conic, alpha0, state, policy, max_iterations, clock, trace, directions, value)
    except SlotDeadline:  # preempted (budget.preempting): a certified point in hand ends the run on it
        if trace.best is None or trace.best_solve is None:
            raise
    if (
        max_search_solves > 0
        and trace.best is not None
        and conic.kind == "psd"
        and not conic.fairness
        and not state.fixed_split
        and not (clock is not None and clock.deadline)
    ):
        phase = contextlib.nullcontext() if clock is None else clock.phase("search")
        with phase, contextlib.suppress(SlotDeadline):  # preempted: the AO's best stands
            _search(problem, conic, trace, value, search_factor * state.tolerance, max_search_solves, curvature, clock)
    return _result(problem, conic, directions, trace, alpha0, state)


def _iterate(
    problem: SlotProblem,
    conic: BeamConic,
    alpha0: np.ndarray,
    state: AoState,
    policy: ProbePolicy,
    max_iterations: int,
    clock: SlotClock | None,
    trace: _Trace,
    directions: np.ndarray | None,
    value: Callable[[np.ndarray], float],
) -> AoState:
    """The AO iterations from ``alpha0`` into ``trace``; returns the policy's final state."""
    served = problem.served
    alpha = alpha0.copy()
    for _ in range(max_iterations):
        if trace.best is not None and clock is not None and clock.exhausted():
            break
        if clock is not None:
            clock.check()
        res = conic.solve(problem, np.where(served, alpha, 0.0), directions)
        trace.solved(res)
        if clock is not None:
            clock.solved()
        point, outcome = _evaluate(problem, res, alpha, state.fixed_split, value) if res.ok else (None, Outcome(False))
        decision = policy.next(state, outcome)
        state = decision.state
        if decision.accept and point is not None:
            trace.accept(point)
            trace.best_solve = (np.where(served, alpha, 0.0), res)
        if decision.action == "stop" or trace.best is None:
            break
        best = trace.best
        alpha = best.alpha if decision.probe is None else probe_split(decision.probe, best.alpha, served, best.harvest)
    return state


def _search(
    problem: SlotProblem,
    conic: BeamConic,
    trace: _Trace,
    value: Callable[[np.ndarray], float],
    tolerance: float,
    max_solves: int,
    curvature: np.ndarray | None,
    clock: SlotClock | None = None,
) -> None:
    """The quasi-Newton split search (:mod:`~gcs_bs.beamforming.alpha_search`) from the AO's
    best split; its end point, re-split in closed form, is accepted if it gains."""
    served = problem.served

    def point(alpha: np.ndarray, res: ConicResult) -> SearchPoint | None:
        if not res.ok or res.lam is None or res.nu is None:
            return None
        rec = res.received
        harvest = float(np.sum(problem.eta * (1.0 - alpha) * (rec.sum(axis=1) + 1.0)))
        return SearchPoint(alpha, harvest, harvest_gradient(problem, alpha, rec, res.lam, res.nu), res)

    def evaluate(alpha: np.ndarray) -> SearchPoint | None:
        res = conic.solve(problem, np.where(served, alpha, 0.0))
        trace.solved(res)
        trace.search_solves += 1
        if clock is not None:
            clock.solved()
        return point(alpha, res)

    best = trace.best
    assert best is not None and trace.best_solve is not None
    start = point(*trace.best_solve)  # the AO's own solve: its multipliers cost nothing more
    if start is None:
        return
    stop = None if clock is None else clock.exhausted
    end, _, trace.curvature = search_split(start, evaluate, served, tolerance, max_solves, curvature, stop)
    if end is start:
        return
    res = end.result
    assert isinstance(res, ConicResult)
    found, _ = _evaluate(problem, res, end.alpha, False, value)
    if found.value > best.value:
        trace.accept(found)
        trace.search_gained = True


def _result(
    problem: SlotProblem,
    conic: BeamConic,
    directions: np.ndarray | None,
    trace: _Trace,
    alpha0: np.ndarray,
    state: AoState,
) -> AoResult:
    """The best iterate as physical blocks ``W_1..W_K, V`` (V = 0 for MRT)."""
    best = trace.best
    if best is None:
        return AoResult.failed(alpha0, tuple(trace.statuses), trace.solver_time_s)
    red, k = problem.red, problem.n_uas
    if directions is not None:
        basis_dirs = directions @ red.basis.T  # (K, Nt): physical unit directions
        w_blocks = np.zeros((k + 1,) + (red.basis.shape[0],) * 2, dtype=complex)
        w_blocks[:k] = (
            problem.pmax_w * best.y[:, 0, 0, None, None] * np.einsum("ki,kj->kij", basis_dirs, np.conj(basis_dirs))
        )
    else:
        w_blocks = lift(best.y, red, problem.pmax_w)
    return AoResult(
        True,
        w_blocks,
        best.alpha,
        len(trace.objective) - int(trace.search_gained),  # AO iterations: the search's point is extra
        tuple(trace.objective),
        tuple(trace.harvest),
        tuple(trace.statuses),
        trace.solver_time_s,
        state.probed,
        state.gained,
        trace.search_solves,
        trace.curvature,
    )
