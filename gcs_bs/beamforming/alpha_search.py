"""A quasi-Newton search over the PS ratios on the fixed-alpha value function (issue 17, 3).

The AO (fixed-alpha beam problem, closed-form split) stalls where the SINR rows bind: the
closed form then returns the split it was given although the harvest still rises in some
direction (a warm start left a split too small, say). The fixed-alpha problem's
multipliers give that direction exactly. By the envelope theorem the optimal harvest
``F(alpha) = max sum_k eta_k (1 - alpha_k)(a_k(S) + 1)`` has

    dF/dalpha_k = -eta_k (a_k(S) + 1) + lam_k n_p / alpha_k^2 - nu_k pe / (eta_k (1 - alpha_k)^2)

with ``lam_k`` the SINR row's multiplier and ``nu_k`` the EH row's (``ConicResult.lam``,
``.nu``: any fixed-alpha solver that returns them serves). The search runs BFGS on
``u = log alpha`` (the splits span decades) with a backtracking line search on ``F``
itself, so every accepted step is a solved, feasible point and the harvest never falls.
A split at its bound 1 whose gradient points past it is held (projected BFGS).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs_bs.beamforming.problem import SlotProblem

__all__ = ["SearchPoint", "harvest_gradient", "search_split"]


@dataclass(frozen=True, eq=False)
class SearchPoint:
    """A solved split: its harvest ``value`` (normalised), gradient in ``alpha`` and the solve."""

    alpha: np.ndarray
    value: float
    gradient: np.ndarray
    result: object


def harvest_gradient(
    problem: SlotProblem, alpha: np.ndarray, received: np.ndarray, lam: np.ndarray, nu: np.ndarray
) -> np.ndarray:
    """``dF/dalpha`` of the fixed-alpha optimum (module docstring); 0 for unserved UAS."""
    q = received.sum(axis=1)
    eta, served = problem.eta, problem.served & (alpha > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = (
            -eta * (q + 1.0)
            + lam * problem.n_p / alpha**2
            - nu * problem.pe * (1.0 + 1e-7) / (eta * (1.0 - alpha) ** 2)
        )
    return np.where(served, g, 0.0)


def search_split(
    start: SearchPoint,
    evaluate: Callable[[np.ndarray], SearchPoint | None],
    served: np.ndarray,
    tolerance: float,
    max_solves: int,
    curvature: np.ndarray | None = None,
    stop: Callable[[], bool] | None = None,
    max_infeasible: int = 3,
) -> tuple[SearchPoint, int, np.ndarray]:
    """BFGS ascent on ``log alpha`` from ``start``; ``evaluate`` solves one split (None when
    infeasible). Stops when the predicted gain of a step is below ``tolerance`` (relative) or
    after ``max_solves`` solves, or at the ``max_infeasible``-th infeasible trial: the split then
    sits on the edge of the feasible set, where the SINR multipliers blow up and the model
    with them, and the search would crawl on (each short step preceded by infeasible ones) to
    ``max_solves`` for gains of ~1e-4 (the 20-UAS soak geometry). ``curvature`` (K,): the diagonal of the inverse Hessian a
    previous slot's search ended with (NaN where unknown), the first step's scale: along a
    flight it changes slowly, so the first step needs no backtracking. ``stop`` (the slot's
    budget) is asked before every solve: True ends the search on the best point so far
    (every point it holds is a solved one). Returns the best point, the solves used and this
    search's diagonal for the next slot."""
    k = start.alpha.shape[0]
    free = np.flatnonzero(served & (start.alpha > 0))
    best, solves, infeasible = start, 0, 0
    out = np.full(k, np.nan)
    if free.size == 0:
        return best, 0, out
    n = free.size
    hinv = np.eye(n)
    first = True
    if curvature is not None and curvature.shape == (k,):
        known = curvature[free]
        if np.all(np.isfinite(known) & (known > 0)):
            hinv, first = np.diag(known), False
    while solves < max_solves:
        u = np.log(best.alpha[free])
        gu = best.gradient[free] * best.alpha[free]  # dF/du
        # a split at its bound alpha = 1 whose gradient pushes past it is held there (its KKT
        # condition holds): left in, the clipped step would miss the predicted gain it counts
        # and the search would crawl on to max_solves (seen at K = 50)
        g_full = gu
        held = (best.alpha[free] >= 1.0 - 1e-6) & (gu > 0)
        gu = np.where(held, 0.0, gu)
        d = hinv @ gu
        d[held] = 0.0
        if first:  # no curvature yet: the largest coordinate moves by a factor e^0.5 at most
            d *= 0.5 / max(float(np.max(np.abs(d))), 1e-300)
        d = np.clip(d, -2.0, 2.0)
        predicted = float(gu @ d)
        if predicted <= tolerance * abs(best.value):
            break
        t, moved = 1.0, False
        while solves < max_solves:
            if stop is not None and stop():
                break
            u_new = np.minimum(u + t * d, np.log1p(-1e-9))
            alpha = best.alpha.copy()
            alpha[free] = np.exp(u_new)
            point = evaluate(alpha)
            solves += 1
            infeasible += point is None
            if point is not None and point.value >= best.value + 1e-4 * t * predicted:
                s = u_new - u
                y = -(point.gradient[free] * point.alpha[free] - g_full)  # minus: BFGS on -F
                sy = float(s @ y)
                if sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
                    if first:
                        hinv = np.eye(n) * sy / float(y @ y)
                    rho = 1.0 / sy
                    v = np.eye(n) - rho * np.outer(s, y)
                    hinv = v @ hinv @ v.T + rho * np.outer(s, s)
                first = False
                best, moved = point, True
                break
            t *= 0.25
            if t * float(np.max(np.abs(d))) < 1e-7 or infeasible >= max_infeasible:
                break
        if not moved:
            break
    if not first:
        out[free] = np.diag(hinv)
    return best, solves, out
