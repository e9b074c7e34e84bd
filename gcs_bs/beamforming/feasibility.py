"""Can a set of data streams be served at Pmax? Decided exactly, with a certificate (issue 17, 2).

With the EH floors dropped, the split that makes the SINR rows easiest is ``alpha = 1``, so a
set of streams is servable iff the classic downlink minimum-power problem

    min tr S   s.t.  (1 + 1/g_k) c_k^T W_k c_k - c_k^T S c_k >= 1 + n_p   (k served)

(normalised units: noise 1, powers in Pmax) has a value <= 1 (the jointly convex problem in
(W, V, alpha) of Shi, Liu, Xu, Zhang 2014 without EH rows has its optimum at alpha = 1). Its
Lagrange dual is ``max sum_k lam_k (1 + n_p)`` s.t. ``lam_k (1 + 1/g_k) c_k^T B^-1 c_k <= 1``,
``B = I + sum_j lam_j c_j c_j^T``, and the uplink fixed point
``lam_k <- 1 / ((1 + 1/g_k) c_k^T B(lam)^-1 c_k)`` climbs monotonically from 0 through dual
feasible points (Schubert and Boche; each iterate is checked, not trusted), so
``sum lam_k (1 + n_p)`` is a certified lower bound on the minimum power at every step. The
beams ``B^-1 c_k`` with powers from the K SINR equalities (refined against the rows) give a
verified primal point, an upper bound. The test ends when the upper bound is <= 1
(servable: the point is the certificate) or the lower bound is > 1 (not servable: the dual
point is). Whom to drop when the whole set is not servable: every subset, largest first
(exact, up to ``ENUMERATE_MAX`` streams), or greedily beyond (drop the stream with the
largest multiplier until servable, then add back any that fit).

Warm starts (fleet scale, issue 17 6): the iteration may start from any dual point scaled
into the dual-feasible set (:func:`_feasible_start`): from a feasible ``lam0`` (``lam0 <=
f(lam0)``, ``f`` the fixed-point map, which is monotone) every iterate stays feasible and
climbs, so each lower bound is as certified as from 0 and the end point is the same fixed
point; only the number of iterations changes. The greedy's tests start from the previous
test's point (without the dropped stream) and the whole set's from the previous slot's.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["ENUMERATE_MAX", "MinPower", "min_power", "servable_subsets", "unservable_batch"]

#: up to this many reachable streams the drop choice enumerates every subset (2^K tests)
ENUMERATE_MAX = 8


@dataclass(frozen=True, eq=False)
class MinPower:
    """The minimum-power test of one stream set (normalised powers: 1 is Pmax).

    ``lower`` is certified (a dual-feasible point's value), ``upper`` the power of a verified
    primal point (inf without one); ``servable`` is ``upper <= 1``, and ``lower > 1`` proves
    the opposite. ``beams`` (K, r) and ``powers`` (K,) are the primal point (zero rows for
    streams outside the set), ``lam`` the dual point."""

    served: np.ndarray
    lower: float
    upper: float
    beams: np.ndarray
    powers: np.ndarray
    lam: np.ndarray
    iterations: int

    @property
    def servable(self) -> bool:
        return self.upper <= 1.0

    @property
    def decided(self) -> bool:
        return self.upper <= 1.0 or self.lower > 1.0


def _primal(c: np.ndarray, g: np.ndarray, b: np.ndarray, binv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Beams along ``B^-1 c_k``, powers meeting every SINR row with equality, their total (inf
    when no nonnegative powers meet the rows)."""
    u = c @ binv  # rows: (B^-1 c_k)^T (B symmetric)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    gram = (c @ u.T) ** 2  # G[k, j] = (c_k . u_j)^2
    m = np.diag((1.0 + 1.0 / g) * np.diag(gram)) - gram
    rhs = b
    try:
        p = np.linalg.solve(m, rhs)
        for _ in range(2):  # iterative refinement: each row is a difference of large terms
            p = p + np.linalg.solve(m, rhs - m @ p)
    except np.linalg.LinAlgError:
        return u, np.zeros(c.shape[0]), np.inf
    if np.any(p < 0) or not np.all(np.isfinite(p)):
        return u, p, np.inf
    rows = (1.0 + 1.0 / g) * np.diag(gram) * p - gram @ p  # recomputed, not trusted
    if np.any(rows < b * (1.0 - 1e-9)):
        p = p * float(np.max(b / np.maximum(rows, 1e-300)))  # scaling up keeps the rows' signs
        rows = (1.0 + 1.0 / g) * np.diag(gram) * p - gram @ p
        if np.any(rows < b * (1.0 - 1e-9)):
            return u, p, np.inf
    return u, p, float(np.sum(p))


def _feasible_start(cs: np.ndarray, a: np.ndarray, lam0: np.ndarray) -> np.ndarray:
    """``lam0`` scaled down into the dual-feasible set ``lam_k a_k c_k^T B(lam)^-1 c_k <= 1``
    (0 if a few scalings do not get there). ``t lam0`` is feasible for t small enough: the
    row ``t lam_k a_k c_k^T (I / t + sum lam_j c_j c_j^T)^-1 c_k`` falls with t."""
    r = cs.shape[1]
    lam = np.where(np.isfinite(lam0) & (lam0 > 0), lam0, 0.0)
    for _ in range(6):
        if not np.any(lam > 0):
            break
        binv = np.linalg.inv(np.eye(r) + (cs.T * lam) @ cs)
        worst = float(np.max(lam * a * np.einsum("kr,rs,ks->k", cs, binv, cs)))
        if worst <= 1.0:
            return lam
        lam = lam * (0.95 / worst)
    return np.zeros_like(lam)


def min_power(
    c: np.ndarray,
    g: np.ndarray,
    b: float | np.ndarray,
    served: np.ndarray,
    max_iterations: int = 2000,
    start: np.ndarray | None = None,
) -> MinPower:
    """The test of the module docstring for the streams ``served`` of reduced channels ``c``
    (K, r) with thresholds ``g`` and right-hand sides ``b`` (scalar or per UAS): ``1 + n_p``
    for a free split (alpha = 1), ``1 + n_p / alpha_k`` for a fixed one (``random-ps``).
    ``start`` (K,): a dual point to start from (a previous test's ``lam``; scaled into the
    feasible set first, see the module docstring), else 0."""
    k, r = c.shape
    idx = np.flatnonzero(served)
    beams, powers, lam = np.zeros((k, r)), np.zeros(k), np.zeros(k)
    if idx.size == 0:
        return MinPower(served.copy(), 0.0, 0.0, beams, powers, lam, 0)
    cs, gs, b = c[idx], g[idx], np.broadcast_to(np.asarray(b, dtype=float), (k,))[idx]
    a = 1.0 + 1.0 / gs
    lk = np.zeros(idx.size) if start is None else _feasible_start(cs, a, np.asarray(start, dtype=float)[idx])
    lower, upper, u, p, it = 0.0, np.inf, np.zeros_like(cs), np.zeros(idx.size), 0
    for it in range(1, max_iterations + 1):
        bmat = np.eye(r) + (cs.T * lk) @ cs
        binv = np.linalg.inv(bmat)
        quad = np.einsum("kr,rs,ks->k", cs, binv, cs)
        # the dual point lk (from the last step) is feasible iff lk a quad <= 1: check, then bound
        if np.all(lk * a * quad <= 1.0 + 1e-12):
            lower = max(lower, float(lk @ b) / (1.0 + 1e-12))
        if it % 5 == 1 or lower > 1.0:
            u_new, p_new, total = _primal(cs, gs, b, binv)
            if total < upper:  # the best verified point so far
                u, p, upper = u_new, p_new, total
        if upper <= 1.0 or lower > 1.0 or (np.isfinite(upper) and upper - lower <= 1e-12 * upper):
            break
        lk = 1.0 / (a * quad)
    beams[idx], powers[idx], lam[idx] = u, p, lk
    return MinPower(served.copy(), lower, upper, beams, powers, lam, it)


def unservable_batch(
    c: np.ndarray, g: np.ndarray, b: float | np.ndarray, masks: np.ndarray, starts: np.ndarray, iterations: int = 60
) -> np.ndarray:
    """Which of the stream sets ``masks`` (T, K) the fixed point proves unservable within
    ``iterations`` steps, all T at once (one batched inverse a step instead of T): from the
    dual points ``starts`` (T, K), each scaled into its feasible set as in :func:`min_power`,
    a set is proved unservable when a checked dual-feasible iterate's bound exceeds 1. False
    says only "not proved": the caller tests those one by one."""
    t_n, k = masks.shape
    r = c.shape[1]
    a = 1.0 + 1.0 / g
    bb = np.broadcast_to(np.asarray(b, dtype=float), (k,))
    lam = np.zeros((t_n, k))
    for t in range(t_n):
        idx = np.flatnonzero(masks[t])
        lam[t, idx] = _feasible_start(c[idx], a[idx], np.asarray(starts[t], dtype=float)[idx])
    proved = np.zeros(t_n, dtype=bool)
    live = np.ones(t_n, dtype=bool)
    eye = np.eye(r)
    for _ in range(iterations):
        rows = np.flatnonzero(live)
        if rows.size == 0:
            break
        lr = lam[rows]
        binv = np.linalg.inv(eye + np.einsum("tk,kr,ks->trs", lr, c, c))
        quad = np.einsum("kr,trs,ks->tk", c, binv, c)
        feasible = np.all(np.where(masks[rows], lr * a * quad <= 1.0 + 1e-12, True), axis=1)
        bound = (lr @ bb) / (1.0 + 1e-12)
        done = feasible & (bound > 1.0)
        proved[rows[done]] = True
        live[rows[done]] = False
        lam[rows] = np.where(masks[rows], 1.0 / (a * quad), 0.0)
    return proved


def servable_subsets(
    c: np.ndarray,
    g: np.ndarray,
    b: float | np.ndarray,
    reachable: np.ndarray,
    enumerate_max: int = ENUMERATE_MAX,
    whole: MinPower | None = None,
    warm_kept: np.ndarray | None = None,
) -> tuple[list[MinPower], MinPower, str, int]:
    """The largest servable subsets of the ``reachable`` streams (all of that size when
    enumerated; one when greedy), the test of the whole set, the method used (``none``: the
    whole set is servable) and the number of tests run (the whole set's counted, also when
    given as ``whole``: the caller ran it, warm from the previous slot).

    The greedy's tests start from the test before them; its drop order follows each test's
    final multipliers: a heuristic, with every kept set certified servable and every drop
    after an unservable test. ``warm_kept`` (greedy only): the previous slot's kept set; if it
    is still servable the drop phase starts there instead of at the whole set (a warm greedy:
    the kept set changes only when the geometry forces it). The add-back then tries every
    other stream; the sets a batched fixed point proves unservable (:func:`unservable_batch`)
    are skipped, which changes no outcome: a superset of an unservable set is unservable."""
    if whole is None:
        whole = min_power(c, g, b, reachable)
    if whole.servable:
        return [whole], whole, "none", 1
    idx = list(np.flatnonzero(reachable))
    tests = 1
    if len(idx) <= enumerate_max:
        for size in range(len(idx) - 1, 0, -1):
            found = []
            for keep in itertools.combinations(idx, size):
                mask = np.zeros_like(reachable)
                mask[list(keep)] = True
                test = min_power(c, g, b, mask)
                tests += 1
                if test.servable:
                    found.append(test)
            if found:
                return found, whole, "enumeration", tests
        return [], whole, "enumeration", tests
    mask, test = reachable.copy(), whole
    dropped: list[int] = []
    if warm_kept is not None and np.any(warm_kept & reachable) and np.any(reachable & ~warm_kept):
        kept = warm_kept & reachable
        trial_test = min_power(c, g, b, kept, start=np.where(kept, whole.lam, 0.0))
        tests += 1
        if trial_test.servable:
            mask, test = kept.copy(), trial_test
            dropped = [int(i) for i in np.flatnonzero(reachable & ~kept)][::-1]
    while not test.servable and np.any(mask):
        worst = int(np.argmax(np.where(mask, test.lam, -np.inf)))  # the costliest row of the bound
        mask[worst] = False
        dropped.append(worst)
        test = min_power(c, g, b, mask, start=np.where(mask, test.lam, 0.0))
        tests += 1
    if dropped and test.servable:
        trials = np.repeat(mask[None, :], len(dropped), axis=0)
        trials[np.arange(len(dropped)), dropped] = True
        skip = unservable_batch(c, g, b, trials, np.repeat(test.lam[None, :], len(dropped), axis=0))
        tests += len(dropped)
        dropped = [i for i, out in zip(dropped, skip, strict=True) if not out]
    for i in reversed(dropped):  # add back whatever still fits
        trial = mask.copy()
        trial[i] = True
        more = min_power(c, g, b, trial, start=test.lam)
        tests += 1
        if more.servable:
            mask, test = trial, more
    return ([test] if test.servable and np.any(mask) else []), whole, "greedy", tests
