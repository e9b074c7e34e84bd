"""Algorithm 2 as the paper writes it: SDR + SCA problem ``p4``, then problem ``p6``, in cvxpy.

The faithful baseline and the speed comparison for the ``exact`` scheme. Each iteration
rebuilds both problems (as the paper's CVX code would) with the SCA local points
``zeta^(l), delta^(l)`` of eqs. ``constr3``-``constr7`` taken from the previous solve, and
solves them with Clarabel. Complex Hermitian W_k, V of full size Nt. Units are
noise-normalised (NOTES 5): ``h~ = h sqrt(Pmax / sigma^2)``, W as fractions of Pmax.
The FBL dispersion term carries the factor of the link's formula (``protocol.link.fbl_factor``:
``log2(e)``, or 1 for ``"paper"``); an unknown formula is an error.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.special import ndtri

from gcs_bs.beamforming.problem import AoResult, SlotProblem, fbl_formula_factor
from gcs_bs.solver_guard import FaultInjector, SolverFailure, solver_call
from protocol.scenario import LinkSettings

__all__ = ["paper_ao"]

_OK = ("optimal", "optimal_inaccurate")


def _vub(zeta: cp.Expression | np.ndarray, zeta_l: np.ndarray):
    """Eq. ``constr3``: tangent upper bound of ``sqrt(1 - (1+zeta)^-2)`` at ``zeta_l``."""
    root = np.sqrt(1.0 - (1.0 + zeta_l) ** -2)
    return root + (zeta - zeta_l) / ((1.0 + zeta_l) ** 3 * root)


def _rate_constraint(zeta: cp.Expression, zeta_l: np.ndarray, rate_req: np.ndarray, coef: float) -> cp.Constraint:
    """Eq. ``constr4``; ``coef`` is ``Qinv(eps) / sqrt(l)`` times the FBL formula's factor."""
    return cp.log(1.0 + zeta) / math.log(2.0) - cp.multiply(coef, _vub(zeta, zeta_l)) >= rate_req


def _sca_product(zeta, delta_hat, zeta_l):
    """Right side of eq. ``constr7`` divided by ``delta^(l)``: the Lemma 2 bound of ``zeta delta``.

    With ``delta = delta_hat delta^(l)`` (a rescaling for the solver's sake, the constraint is
    unchanged) ``(1/2)(zeta_l/delta_l delta^2 + delta_l/zeta_l zeta^2) / delta_l
    = (1/2)(zeta_l delta_hat^2 + zeta^2 / zeta_l)``.
    """
    return 0.5 * (cp.multiply(zeta_l, cp.square(delta_hat)) + cp.multiply(1.0 / zeta_l, cp.square(zeta)))


@dataclass(frozen=True, eq=False)
class _Sca:
    """What every iteration of one run shares: the problem, its full-size channel outer
    products ``hmat[k] = h~_k h~_k^H``, the served indices, the objective scale and the FBL
    coefficient ``Qinv(eps) / sqrt(l)`` times the formula's factor."""

    problem: SlotProblem
    hmat: np.ndarray
    srv: np.ndarray
    scale: float
    coef: float
    faults: FaultInjector | None = None


@dataclass(frozen=True, eq=False)
class _Solved:
    """A p4 or p6 solve: its status, and the values of its variables when it solved."""

    status: str
    x: np.ndarray | None = None  # p4: the blocks W_1..W_K, V; p6: the served splits
    zeta: np.ndarray | None = None
    delta: np.ndarray | None = None
    time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status in _OK


def _solve(
    prob: cp.Problem, variables: tuple[cp.Variable, ...], label: str, faults: FaultInjector | None = None
) -> tuple[_Solved, list[np.ndarray]]:
    """Solve ``prob`` with Clarabel; the variables' values if it solved (``label:status``).
    A solver error or panic is a :class:`SolverFailure` (not an infeasible slot)."""
    t = time.perf_counter()
    with solver_call(f"cvxpy-clarabel ({label})", faults):
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError as exc:
            raise SolverFailure(f"cvxpy-clarabel ({label})", f"SolverError: {exc}") from exc
    elapsed = time.perf_counter() - t
    solved = _Solved(f"{label}:{prob.status}", time_s=elapsed)
    if prob.status not in _OK:
        return solved, []
    return solved, [np.asarray(v.value) for v in variables]


def _p4(run: _Sca, alpha: np.ndarray, zeta_l: np.ndarray, delta_l: np.ndarray) -> _Solved:
    """Problem ``p4``: the beams for fixed ``alpha`` (SDR, SCA at ``zeta_l, delta_l``)."""
    pr, srv = run.problem, run.srv
    k, nt = pr.h.shape
    eta = pr.eta
    w_vars = [cp.Variable((nt, nt), hermitian=True) for _ in range(k + 1)]
    rec = [[cp.real(cp.trace(run.hmat[j] @ w_vars[b])) for b in range(k + 1)] for j in range(k)]
    p_r = [cp.sum(cp.hstack(rec[j])) + 1.0 for j in range(k)]
    cons = [wv >> 0 for wv in w_vars]
    cons.append(cp.sum(cp.hstack([cp.real(cp.trace(wv)) for wv in w_vars])) <= 1.0)
    cons += [eta[j] * (1.0 - alpha[j]) * p_r[j] >= pr.pe for j in range(k) if pr.eh_active[j]]
    sca: tuple[cp.Variable, ...] = ()
    if len(srv):
        zeta, delta = cp.Variable(len(srv)), cp.Variable(len(srv))
        sca = (zeta, delta)
        cons.append(_rate_constraint(zeta, zeta_l[srv], pr.rate_req[srv], run.coef))
        for n, j in enumerate(srv):
            others = cp.sum(cp.hstack([rec[j][b] for b in range(k + 1) if b != j]))
            cons.append((alpha[j] * (others + 1.0) + pr.n_p) / delta_l[j] <= delta[n])
            cons.append(alpha[j] * rec[j][j] / delta_l[j] >= _sca_product(zeta[n], delta[n], zeta_l[j]))
        for j in range(k):
            if not pr.served[j]:
                cons.append(w_vars[j] == 0)
    else:
        cons += [w_vars[j] == 0 for j in range(k)]
    obj = cp.sum(cp.hstack([eta[j] * (1.0 - alpha[j]) * p_r[j] for j in range(k)])) / run.scale
    solved, values = _solve(cp.Problem(cp.Maximize(obj), cons), (*w_vars, *sca), "p4", run.faults)
    if not values:
        return solved
    x = np.array(values[: k + 1])
    if not len(srv):
        return _Solved(solved.status, x, time_s=solved.time_s)
    return _Solved(solved.status, x, values[k + 1], values[k + 2], solved.time_s)


def _p6(run: _Sca, p_rv: np.ndarray, own: np.ndarray, zeta_l: np.ndarray, delta_l: np.ndarray) -> _Solved:
    """Problem ``p6``: the served splits for fixed beams (received ``p_rv``, own signal ``own``)."""
    pr, srv = run.problem, run.srv
    eta = pr.eta
    a = cp.Variable(len(srv))
    zeta, delta = cp.Variable(len(srv)), cp.Variable(len(srv))
    cons = [
        a >= 0,
        a <= 1,
        _rate_constraint(zeta, zeta_l[srv], pr.rate_req[srv], run.coef),
        cp.multiply(a, (p_rv[srv] - own[srv]) / delta_l[srv]) + pr.n_p / delta_l[srv] <= delta,
        cp.multiply(a, own[srv] / delta_l[srv]) >= _sca_product(zeta, delta, zeta_l[srv]),
    ]
    cons += [eta[j] * (1.0 - a[n]) * p_rv[j] >= pr.pe for n, j in enumerate(srv) if pr.eh_active[j]]
    prob6 = cp.Problem(cp.Maximize(cp.sum(cp.multiply(eta[srv] * p_rv[srv], 1.0 - a)) / run.scale), cons)
    solved, values = _solve(prob6, (a, zeta, delta), "p6", run.faults)
    if not values:
        return solved
    return _Solved(solved.status, values[0], values[1], values[2], solved.time_s)


def _start(problem: SlotProblem, alpha: np.ndarray, start_received: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first SCA local points ``zeta^(0), delta^(0)`` at a feasible start."""
    k = problem.n_uas
    s0 = start_received[np.arange(k), np.arange(k)]
    i0 = start_received.sum(axis=1) - s0
    delta_l = alpha * (i0 + 1.0) + problem.n_p
    zeta_l = np.maximum(np.where(problem.served, alpha * s0 / delta_l, problem.g_min), 1e-6)
    return zeta_l, delta_l


def paper_ao(
    problem: SlotProblem,
    link: LinkSettings,
    alpha0: np.ndarray,
    start_received: np.ndarray,
    max_iterations: int,
    tolerance: float,
    faults: FaultInjector | None = None,
) -> AoResult:
    """Run Algorithm 2's AO loop from the split ``alpha0``.

    ``start_received[k, b]`` (normalised ``h~_k^H W_b h~_k`` of a feasible start, b = K is V)
    gives the first SCA local points: ``delta^(0) = alpha (I + 1) + n_p`` and ``zeta^(0)``
    the SINR there. An unknown FBL formula is a :class:`FblFormulaError`.
    """
    coef = ndtri(1.0 - link.target_eps) / math.sqrt(link.blocklength) * fbl_formula_factor(link.fbl_formula)
    ht = problem.h * math.sqrt(problem.pmax_w / problem.noise_w)
    hmat = np.einsum("ki,kj->kij", ht, np.conj(ht))
    scale = float(np.sum(problem.eta * np.sum(np.abs(ht) ** 2, axis=1)))
    run = _Sca(problem, hmat, np.flatnonzero(problem.served), scale, coef, faults)
    alpha = np.where(problem.served, alpha0, 0.0)
    zeta_l, delta_l = _start(problem, alpha, start_received)
    objective: list[float] = []
    statuses: list[str] = []
    solver_time = 0.0
    best: _Iteration | None = None
    reference: float | None = None
    for _ in range(max_iterations):
        it = _iteration(run, alpha, zeta_l, delta_l)
        statuses += it.statuses
        solver_time += it.time_s
        if it.wv is None:
            break
        zeta_l, delta_l = it.zeta_l, it.delta_l
        if reference is None:
            reference = it.start_value
        objective.append(it.value * problem.noise_w)
        best = it
        converged = abs(it.value - reference) <= tolerance * abs(it.value)
        reference = it.value
        alpha = it.alpha
        if converged:
            break
    if best is None or best.wv is None:
        return AoResult.failed(alpha0, tuple(statuses), solver_time)
    wv = 0.5 * (best.wv + np.conj(np.transpose(best.wv, (0, 2, 1))))
    history = tuple(objective)
    return AoResult(True, problem.pmax_w * wv, best.alpha, len(history), history, history, tuple(statuses), solver_time)


@dataclass(frozen=True, eq=False)
class _Iteration:
    """One AO iteration: its solves, the beams ``wv`` (None if p4 failed), the split, the
    objective before (at the old split) and after, and the moved SCA local points."""

    statuses: list[str]
    time_s: float
    wv: np.ndarray | None
    alpha: np.ndarray
    start_value: float
    value: float
    zeta_l: np.ndarray
    delta_l: np.ndarray


def _iteration(run: _Sca, alpha: np.ndarray, zeta_l: np.ndarray, delta_l: np.ndarray) -> _Iteration:
    """p4 for the beams at ``alpha``, then p6 for the splits at those beams."""
    pr = run.problem
    beams = _p4(run, alpha, zeta_l, delta_l)
    if beams.x is None:
        return _Iteration([beams.status], beams.time_s, None, alpha, 0.0, 0.0, zeta_l, delta_l)
    recv = np.real(np.einsum("kij,bji->kb", run.hmat, beams.x))
    zeta_l, delta_l = _moved(run, beams, zeta_l, delta_l)
    own = recv[np.arange(pr.n_uas), np.arange(pr.n_uas)]
    p_rv = recv.sum(axis=1) + 1.0
    start_value = float(np.sum(pr.eta * (1.0 - alpha) * p_rv))
    new_alpha, statuses, time_s = alpha.copy(), [beams.status], beams.time_s
    if len(run.srv):
        split = _p6(run, p_rv, own, zeta_l, delta_l)
        statuses.append(split.status)
        time_s += split.time_s
        if split.x is not None:
            new_alpha[run.srv] = np.clip(split.x, 0.0, 1.0)
            zeta_l, delta_l = _moved(run, split, zeta_l, delta_l, copy=False)
    value = float(np.sum(pr.eta * (1.0 - new_alpha) * p_rv))
    return _Iteration(statuses, time_s, beams.x, new_alpha, start_value, value, zeta_l, delta_l)


def _moved(
    run: _Sca, solved: _Solved, zeta_l: np.ndarray, delta_l: np.ndarray, copy: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The SCA local points moved to a solve's ``zeta, delta`` (``delta`` is relative to ``delta^(l)``)."""
    srv = run.srv
    if not len(srv) or solved.zeta is None or solved.delta is None:
        return zeta_l, delta_l
    if copy:
        zeta_l, delta_l = zeta_l.copy(), delta_l.copy()
    zeta_l[srv], delta_l[srv] = np.maximum(solved.zeta, 1e-9), np.maximum(solved.delta * delta_l[srv], 1e-12)
    return zeta_l, delta_l
