"""Compiled kernels of the fixed-alpha dual's barrier method (numba, ``nopython``).

What ``dual_barrier`` and ``dual`` describe, as loops over small dense arrays: the barrier's
value, gradient and Hessian from one Cholesky of ``B``, a damped Newton centring with its line
search, the path's predictor, the starting points and the rank-one primal recovery with its
certificate numbers. At K=3/Nt=6 the numpy versions of these spent ~0.1 ms a Newton step on
array-call overhead alone (issue 17 asks 0.3 ms for a whole solve); compiled, a step is a few
microseconds and the large cases keep BLAS for their products.

Every kernel takes the problem as :data:`Problem`, a tuple of arrays built once per solve by
``dual_barrier._Dual``; failures are flags and status codes, never exceptions (a matrix that
is not positive definite is the line search's domain test, not an error). ``cache=True``: the
machine code is kept beside this file and loaded by later processes; ``dual.warm_up`` compiles
(or loads) everything before a real-time loop starts (``dual.warm_up``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: The problem as every kernel takes it: ``(c (K, r), w (K,), s_idx (n_S,), a_s (n_S,), cost (n,),
#: lam_col (K,), nu_col (K,), m_det)``; ``lam_col[k]`` / ``nu_col[k]`` is lambda_k's / nu_k's
#: index in x, or -1, so that ``d_k = x[lam_col[k]] - x[nu_col[k]] - w_k`` (the map P of
#: ``dual_barrier`` as indices).
Problem = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]
#: :func:`barrier`'s ``(ok, f, L, s)``.
Barrier = tuple[bool, float, np.ndarray, np.ndarray]

__all__ = [
    "CENTRED",
    "FAILED",
    "INFEASIBLE",
    "OUTSIDE",
    "Barrier",
    "Problem",
    "advance",
    "barrier",
    "center",
    "cold_start",
    "factors",
    "feasible",
    "follow",
    "newton",
    "problem_rows",
    "recover",
    "synchronised_t",
]

#: :func:`center`'s and :func:`follow`'s outcomes.
CENTRED, INFEASIBLE, FAILED, OUTSIDE = 1, 2, 3, 4


@njit(cache=True, error_model="numpy")
def _cholesky(a: np.ndarray) -> tuple[bool, np.ndarray]:  # pragma: no cover - compiled
    """Lower Cholesky factor of ``a``; False when ``a`` is not (numerically) positive definite."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        v = a[j, j]
        for k in range(j):
            v -= low[j, k] * low[j, k]
        if not v > 0.0:  # also nan
            return False, low
        d = math.sqrt(v)
        low[j, j] = d
        for i in range(j + 1, n):
            v = a[i, j]
            for k in range(j):
                v -= low[i, k] * low[j, k]
            low[i, j] = v / d
    return True, low


@njit(cache=True, error_model="numpy")
def _forward(low: np.ndarray, rhs: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``L^-1 rhs`` for a lower triangular ``L`` and a (n, m) right side."""
    n, m = rhs.shape
    z = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            z[i, j] = rhs[i, j]
        for k in range(i):
            lik = low[i, k]
            if lik != 0.0:
                for j in range(m):
                    z[i, j] -= lik * z[k, j]
        inv = 1.0 / low[i, i]
        for j in range(m):
            z[i, j] *= inv
    return z


@njit(cache=True, error_model="numpy")
def _chol_solve(low: np.ndarray, b: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``(L L^T)^-1 b`` for a vector ``b``."""
    n = b.size
    y = np.empty(n)
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= low[i, k] * y[k]
        y[i] = v / low[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n):
            v -= low[k, i] * x[k]
        x[i] = v / low[i, i]
    return x


@njit(cache=True, error_model="numpy")
def _lu_solve(a: np.ndarray, rhs: np.ndarray) -> tuple[bool, np.ndarray]:  # pragma: no cover - compiled
    """``a^-1 rhs`` by Gaussian elimination with partial pivoting; False when singular."""
    n = a.shape[0]
    m = a.copy()
    z = rhs.copy()
    for col in range(n):
        piv, best = col, abs(m[col, col])
        for i in range(col + 1, n):
            if abs(m[i, col]) > best:
                piv, best = i, abs(m[i, col])
        if not best > 0.0:
            return False, z
        if piv != col:
            for j in range(n):
                m[col, j], m[piv, j] = m[piv, j], m[col, j]
            for j in range(z.shape[1]):
                z[col, j], z[piv, j] = z[piv, j], z[col, j]
        for i in range(col + 1, n):
            f = m[i, col] / m[col, col]
            if f != 0.0:
                for j in range(col, n):
                    m[i, j] -= f * m[col, j]
                for j in range(z.shape[1]):
                    z[i, j] -= f * z[col, j]
    for i in range(n - 1, -1, -1):
        for j in range(z.shape[1]):
            v = z[i, j]
            for k in range(i + 1, n):
                v -= m[i, k] * z[k, j]
            z[i, j] = v / m[i, i]
    return True, z


@njit(cache=True, error_model="numpy")
def problem_rows(
    served: np.ndarray, eh: np.ndarray, alpha: np.ndarray, g_min: np.ndarray, eta: np.ndarray, n_p: float, pe: float
) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """``(ok, w, a, b, e, eh)`` of ``dual_barrier.dual_data``: ``w = eta (1 - alpha)``,
    ``a = 1 + 1/g`` and ``b = 1 + n_p/alpha`` (served), ``e = pe / (eta (1 - alpha)) - 1`` (EH
    floors, kept where positive); ``ok`` False when a served split is not in (0, 1), a floor's
    split is 1, or a number is not finite."""
    k = served.size
    w, a, b, e = np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k)
    eh_out = np.zeros(k, dtype=np.bool_)
    pe_eff = pe * (1.0 + 1e-7)
    for i in range(k):
        one_minus = 1.0 - alpha[i]
        w[i] = eta[i] * one_minus
        if served[i]:
            if not (alpha[i] > 0.0 and alpha[i] < 1.0):
                return False, w, a, b, e, eh_out
            a[i] = 1.0 + 1.0 / (g_min[i] * (1.0 + 1e-7))
            b[i] = 1.0 + n_p / alpha[i]
        if eh[i]:
            if alpha[i] >= 1.0:
                return False, w, a, b, e, eh_out
            e[i] = pe_eff / (eta[i] * one_minus) - 1.0
        if not (math.isfinite(a[i]) and math.isfinite(b[i]) and math.isfinite(e[i])):
            return False, w, a, b, e, eh_out
        if eh[i] and e[i] > 0.0:
            eh_out[i] = True
        else:
            e[i] = 0.0
    return True, w, a, b, e, eh_out


@njit(cache=True, error_model="numpy")
def _bmat(c: np.ndarray, d: np.ndarray, mu: float) -> np.ndarray:  # pragma: no cover - compiled
    """``B = mu I + sum_k d_k c_k c_k^T``."""
    cd = c * d.reshape(-1, 1)
    bmat = cd.T @ c
    for i in range(c.shape[1]):
        bmat[i, i] += mu
    return bmat


@njit(cache=True, error_model="numpy")
def _d_coeffs(prob: Problem, x: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``d_k = lambda_k - nu_k - w_k``."""
    w, lam_col, nu_col = prob[1], prob[5], prob[6]
    d = -w.copy()
    for k in range(w.size):
        if lam_col[k] >= 0:
            d[k] += x[lam_col[k]]
        if nu_col[k] >= 0:
            d[k] -= x[nu_col[k]]
    return d


@njit(cache=True, error_model="numpy")
def barrier(prob: Problem, x: np.ndarray, t: float) -> Barrier:  # pragma: no cover - compiled
    """``(ok, f, L, s)``: the barrier objective ``t d(x) - m log det B - sum log s - sum log x``
    at ``x``, the Cholesky factor of ``B`` and ``s_k = 1 - a_k lambda_k c_k^T B^-1 c_k``;
    ``ok`` False outside the domain (then the other values are placeholders)."""
    c, s_idx, a_s, cost, m_det = prob[0], prob[2], prob[3], prob[4], prob[7]
    n_s = s_idx.size
    r = c.shape[1]
    s = np.zeros(n_s)
    for v in x:
        if not v > 0.0:
            return False, math.inf, np.zeros((r, r)), s
    ok, low = _cholesky(_bmat(c, _d_coeffs(prob, x), x[0]))
    if not ok:
        return False, math.inf, low, s
    log_s = 0.0
    if n_s:
        q = _served_q(c, s_idx, low)
        for j in range(n_s):
            s[j] = 1.0 - a_s[j] * x[1 + j] * q[j]
            if not s[j] > 0.0:
                return False, math.inf, low, s
            log_s += math.log(s[j])
    log_det = 0.0
    for i in range(r):
        log_det += math.log(low[i, i])
    log_x = 0.0
    for v in x:
        log_x += math.log(v)
    f = t * (cost @ x) - 2.0 * m_det * log_det - log_s - log_x
    return True, f, low, s


@njit(cache=True, error_model="numpy")
def _inverse(low: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``B^-1`` from its Cholesky factor."""
    linv = _forward(low, np.eye(low.shape[0]))
    return linv.T @ linv


@njit(cache=True, error_model="numpy")
def newton(
    prob: Problem, x: np.ndarray, t: float, low: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Gradient and Hessian of the barrier objective at ``x`` (``dual_barrier._Dual.newton``
    derives them): ``mu I`` as r more rank-one terms, ``Q_x = C_x B^-1 C_x^T`` with
    ``C_x = [C; I]``; the map from x onto the K + r coefficients is applied as indices (each
    channel's coefficient is lambda_k - nu_k, each unit vector's mu), not as a matrix."""
    c, s_idx, a_s, cost, lam_col, nu_col, m_det = prob[0], prob[2], prob[3], prob[4], prob[5], prob[6], prob[7]
    k, r = c.shape
    n_s, n, nz = s_idx.size, x.size, k + r
    minv = _inverse(low)
    cm = c @ minv  # (K, r)
    qx = np.empty((nz, nz))
    qx[:k, :k] = cm @ np.ascontiguousarray(c.T)
    qx[:k, k:] = cm
    qx[k:, :k] = cm.T
    qx[k:, k:] = minv
    # the columns of x each coefficient row feeds, with signs (mu's rows: column 0, +1)
    col1 = np.zeros(nz, dtype=np.int64)
    col2 = np.full(nz, -1, dtype=np.int64)
    sg1 = np.ones(nz)
    for i in range(k):
        if lam_col[i] >= 0:
            col1[i] = lam_col[i]
            col2[i] = nu_col[i]
        elif nu_col[i] >= 0:
            col1[i], sg1[i] = nu_col[i], -1.0
        else:
            col1[i] = -1
    grad = t * cost - 1.0 / x
    for i in range(nz):
        if col1[i] >= 0:
            grad[col1[i]] -= m_det * sg1[i] * qx[i, i]
        if col2[i] >= 0:
            grad[col2[i]] += m_det * qx[i, i]
    inner = m_det * (qx * qx)
    hess = np.zeros((n, n))
    if n_s:
        lam = np.empty(n_s)
        qs = np.empty((n_s, nz))
        for j in range(n_s):
            lam[j] = x[1 + j]
            qs[j] = qx[s_idx[j]]
        coef = a_s * lam / s
        inner += 2.0 * qx * (np.ascontiguousarray(qs.T * coef) @ qs)
        # v_j = grad s_j / s_j with s_j = 1 - a_j lambda_j q_j and grad q_j = -P^T (Q_x)_j.^2
        v = np.zeros((n_s, n))
        for j in range(n_s):
            f = a_s[j] * lam[j] / s[j]
            for i in range(nz):
                g = f * qs[j, i] * qs[j, i]
                if col1[i] >= 0:
                    v[j, col1[i]] += sg1[i] * g
                if col2[i] >= 0:
                    v[j, col2[i]] -= g
            v[j, 1 + j] -= a_s[j] * qs[j, s_idx[j]] / s[j]
        for i in range(n):
            acc = 0.0
            for j in range(n_s):
                acc += v[j, i]
            grad[i] -= acc
        hess += v.T @ v
        # -sum (hess s_k) / s_k's cross terms: rows and columns lambda_k
        for j in range(n_s):
            f = -a_s[j] / s[j]
            for i in range(nz):
                g = f * qs[j, i] * qs[j, i]
                if col1[i] >= 0:
                    hess[1 + j, col1[i]] += sg1[i] * g
                    hess[col1[i], 1 + j] += sg1[i] * g
                if col2[i] >= 0:
                    hess[1 + j, col2[i]] -= g
                    hess[col2[i], 1 + j] -= g
    # P^T inner P
    for i in range(nz):
        a1, a2, sa = col1[i], col2[i], sg1[i]
        for j in range(nz):
            m = inner[i, j]
            b1, b2, sb = col1[j], col2[j], sg1[j]
            if a1 >= 0:
                if b1 >= 0:
                    hess[a1, b1] += sa * sb * m
                if b2 >= 0:
                    hess[a1, b2] -= sa * m
            if a2 >= 0:
                if b1 >= 0:
                    hess[a2, b1] -= sb * m
                if b2 >= 0:
                    hess[a2, b2] += m
    for i in range(n):
        hess[i, i] += 1.0 / (x[i] * x[i])
    return grad, hess


@njit(cache=True, error_model="numpy")
def center(
    prob: Problem,
    x: np.ndarray,
    t: float,
    f: float,
    low: np.ndarray,
    s: np.ndarray,
    tol: float,
    steps: int,
    max_steps: int,
) -> tuple[int, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, int]:  # pragma: no cover - compiled
    """Damped Newton at ``t`` until the squared decrement is at most ``tol``.

    Returns ``(status, x, f, L, s, H_chol, steps)``: :data:`CENTRED` (``H_chol`` the Hessian's
    factor at ``x``, for the predictor), :data:`INFEASIBLE` (a dual-feasible ``x`` with negative
    objective: the primal is infeasible) or :data:`FAILED` (no descent, or ``max_steps``)."""
    cost = prob[4]
    n = x.size
    empty = np.zeros((n, n))
    while steps < max_steps:
        scale = 0.0
        for i in range(n):
            scale += abs(cost[i]) * x[i]
        if cost @ x < -1e-9 * scale:
            return INFEASIBLE, x, f, low, s, empty, steps
        grad, hess = newton(prob, x, t, low, s)
        steps += 1
        ok, hl = _cholesky(hess)
        if not ok:
            return FAILED, x, f, low, s, empty, steps
        step = _chol_solve(hl, -grad)
        for v in step:
            if not math.isfinite(v):
                return FAILED, x, f, low, s, empty, steps
        dec2 = -(grad @ step)
        if dec2 <= tol:
            return CENTRED, x, f, low, s, hl, steps
        # backtracking from the largest step keeping x > 0 (Armijo on the barrier value)
        h_max = math.inf
        for i in range(n):
            if step[i] < 0.0:
                h_max = min(h_max, -x[i] / step[i])
        h_max *= 0.99
        h = min(1.0, h_max)
        accepted = False
        while h >= 1e-12:
            cand = x + h * step
            ok, f_new, low_new, s_new = barrier(prob, cand, t)
            if ok and f_new <= f - 0.25 * h * dec2 + 1e-13 * abs(f):
                accepted = True
                base = x
                x, f, low, s = cand, f_new, low_new, s_new
                if h == 1.0 and dec2 > 1.0:
                    # far from the centre (e.g. along an infeasibility ray) Newton's steps are
                    # too short: double an accepted full step while the barrier keeps falling
                    g = 1.0
                    while 2.0 * g < h_max and g < 1e12:
                        cand = base + 2.0 * g * step
                        ok, f_new, low_new, s_new = barrier(prob, cand, t)
                        if not ok or f_new >= f:
                            break
                        x, f, low, s, g = cand, f_new, low_new, s_new, 2.0 * g
                break
            h *= 0.5
        if not accepted:
            return FAILED, x, f, low, s, empty, steps
    return FAILED, x, f, low, s, empty, steps


@njit(cache=True, error_model="numpy")
def advance(
    prob: Problem, x: np.ndarray, t_old: float, t_new: float, hess_chol: np.ndarray
) -> tuple[bool, np.ndarray, float, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Move to ``t_new`` with the path's tangent in 1/t as predictor (``x(t) ~ x* + a/t``),
    kept where it lowers the barrier at ``t_new``: ``(ok, x, f, L, s)``."""
    cost = prob[4]
    dxdt = _chol_solve(hess_chol, -cost)  # d(grad)/dt = cost
    ok, f, low, s = barrier(prob, x, t_new)
    if not ok:
        return False, x, f, low, s
    pred = t_old * (1.0 - t_old / t_new) * dxdt
    for frac in (1.0, 0.5):
        cand = x + frac * pred
        ok2, f2, low2, s2 = barrier(prob, cand, t_new)
        if ok2 and f2 < f:
            return True, cand, f2, low2, s2
    return True, x, f, low, s


@njit(cache=True, error_model="numpy")
def follow(
    prob: Problem,
    degree: float,
    x: np.ndarray,
    t: float,
    max_steps: int,
    first: int,
    t_factor: float,
    warm_gap: float,
    gap_target: float,
    final_dec: float,
) -> tuple[
    int, np.ndarray, float, float, np.ndarray, np.ndarray, np.ndarray, int, np.ndarray, float
]:  # pragma: no cover
    """Centre at ``t`` (at most ``first`` Newton steps for that first centring), then follow
    the central path to the relative gap ``gap_target``: the step in t grows while a corrector
    needs at most two Newton steps and shrinks past four; the last centring is tightened to
    the squared decrement ``final_dec``.

    Returns ``(status, x, t, f, L, s, H_chol, steps, mid_x, mid_t)``: :data:`CENTRED` (on the
    path at the target), :data:`INFEASIBLE`, :data:`FAILED` or :data:`OUTSIDE` (``x`` is not
    strictly dual feasible); ``mid_x, mid_t`` the first centred point at a relative gap of at
    most ``warm_gap`` (the next solve's warm start; ``mid_t`` 0 when there is none)."""
    cost = prob[4]
    mid_x, mid_t = x.copy(), 0.0
    ok, f, low, s = barrier(prob, x, t)
    if not ok:
        return OUTSIDE, x, t, f, low, s, low, 0, mid_x, mid_t
    status, x, f, low, s, hl, steps = center(prob, x, t, f, low, s, 0.5, 0, min(first, max_steps))
    if status != CENTRED:
        return status, x, t, f, low, s, hl, steps, mid_x, mid_t
    factor = t_factor
    while True:
        d_val = cost @ x
        t_final = 1.01 * degree / (gap_target * max(abs(d_val), 1e-300))
        if mid_t == 0.0 and degree / t <= warm_gap * abs(d_val):
            mid_x, mid_t = x.copy(), t
        if t >= t_final / 1.01 * 0.999:
            status, x, f, low, s, hl, steps = center(prob, x, t, f, low, s, final_dec, steps, max_steps)
            return status, x, t, f, low, s, hl, steps, mid_x, mid_t
        before = steps
        t_new = min(t * factor, t_final)
        ok, x, f, low, s = advance(prob, x, t, t_new, hl)
        t = t_new
        if not ok:
            return FAILED, x, t, f, low, s, hl, steps, mid_x, mid_t
        status, x, f, low, s, hl, steps = center(prob, x, t, f, low, s, 0.5, steps, max_steps)
        if status != CENTRED:
            return status, x, t, f, low, s, hl, steps, mid_x, mid_t
        used = steps - before
        if used <= 2:
            factor = min(factor * 4.0, 1e4)
        elif used > 4:
            factor = max(factor / 4.0, 4.0)


@njit(cache=True, error_model="numpy")
def _uplink_q(prob: Problem, x: np.ndarray) -> tuple[bool, np.ndarray]:  # pragma: no cover - compiled
    """``q_k = c_k^T B(x)^-1 c_k`` of the served UAS (False: B not positive definite)."""
    c, s_idx = prob[0], prob[2]
    ok, low = _cholesky(_bmat(c, _d_coeffs(prob, x), x[0]))
    if not ok:
        return False, np.zeros(s_idx.size)
    return True, _served_q(c, s_idx, low)


@njit(cache=True, error_model="numpy")
def _served_q(c: np.ndarray, s_idx: np.ndarray, low: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``q_j = c_k^T B^-1 c_k = |L^-1 c_k|^2`` of the served UAS ``k = s_idx[j]``."""
    z = _forward(low, np.ascontiguousarray(c[s_idx].T))
    q = np.zeros(s_idx.size)
    for j in range(s_idx.size):
        for i in range(z.shape[0]):
            q[j] += z[i, j] * z[i, j]
    return q


@njit(cache=True, error_model="numpy")
def cold_start(
    prob: Problem, a: np.ndarray, served: np.ndarray, e_idx: np.ndarray, tau: float, iters: int
) -> np.ndarray:  # pragma: no cover - compiled
    """``mu`` above the harvest weights' spectrum, each ``lambda_k`` at a damped uplink fixed
    point ``lambda_k = tau / (a_k q_k(lambda))`` (at most ``iters`` iterations), ``nu_k`` a
    hundredth of it (``dual_barrier._cold_start`` says why)."""
    c, w, s_idx, a_s = prob[0], prob[1], prob[2], prob[3]
    k, r = c.shape
    n_s, n_e = s_idx.size, e_idx.size
    norms2 = np.zeros(k)
    for i in range(k):
        for j in range(r):
            norms2[i] += c[i, j] * c[i, j]
    mu = 2.0 * ((w * norms2).sum() + norms2.max() * 1e-3 + 1e-12)
    _, low = _cholesky(_bmat(c, -w, mu))
    z = _forward(low, np.ascontiguousarray(c.T))
    lam_k = np.empty(k)
    for i in range(k):
        q = 0.0
        for j in range(r):
            q += z[j, i] * z[j, i]
        lam_k[i] = 0.5 / max(a[i] * q, 1e-300)
    x = np.empty(1 + n_s + n_e)
    x[0] = mu
    for j in range(n_s):
        x[1 + j] = lam_k[s_idx[j]]
    for j in range(n_e):
        kk = e_idx[j]
        x[1 + n_s + j] = 0.01 * lam_k[kk] if served[kk] else 0.01 * mu / max(norms2[kk], 1e-300)
    for _ in range(iters if n_s else 0):
        ok, q_s = _uplink_q(prob, x)
        if not ok:
            break
        change = 0.0
        for j in range(n_s):
            new = tau / max(a_s[j] * q_s[j], 1e-300)
            change = max(change, abs(new - x[1 + j]) / new)
            x[1 + j] = new
        if change < 1e-2:
            break
    return x


@njit(cache=True, error_model="numpy")
def feasible(prob: Problem, x0: np.ndarray) -> tuple[bool, np.ndarray]:  # pragma: no cover - compiled
    """``(ok, x)``: ``x0`` made strictly dual feasible with small moves (a row with ``s_k``
    below 0.1 gets the ``lambda_k`` where ``s_k = 0.1``, an indefinite B a larger ``mu``)."""
    a_s = prob[3]
    n_s = a_s.size
    x = x0.copy()
    for _ in range(60):
        ok, _, _, _ = barrier(prob, x, 1.0)
        if ok:
            return True, x
        okq, q = _uplink_q(prob, x)
        if not okq or n_s == 0:
            x[0] *= 1.25
            continue
        for j in range(n_s):
            if 1.0 - a_s[j] * x[1 + j] * q[j] < 0.1:
                x[1 + j] = 0.9 / max(a_s[j] * q[j], 1e-300)
    return False, x


@njit(cache=True, error_model="numpy")
def synchronised_t(prob: Problem, x: np.ndarray) -> float:  # pragma: no cover - compiled
    """The barrier parameter at which ``x`` is most central (least Newton decrement; the
    Hessian does not depend on t, the gradient is ``g0 + t cost``); ``-1`` when there is none."""
    cost = prob[4]
    ok, _, low, s = barrier(prob, x, 0.0)
    if not ok:
        return -1.0
    g0, hess = newton(prob, x, 0.0, low, s)
    ok, hl = _cholesky(hess)
    if not ok:
        return -1.0
    denom = cost @ _chol_solve(hl, cost)
    t = -(cost @ _chol_solve(hl, g0)) / denom if denom > 0.0 else -1.0
    return t if t > 0.0 and math.isfinite(t) else -1.0


@njit(cache=True, error_model="numpy")
def factors(c: np.ndarray, low: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """``B^-1``, ``B^-1 c^T`` and ``c B^-1 c^T`` from the Cholesky factor of B."""
    minv = _inverse(low)
    x_mat = minv @ np.ascontiguousarray(c.T)
    return minv, x_mat, c @ x_mat


@njit(cache=True, error_model="numpy")
def _quad_forms(c: np.ndarray, y: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``out[k, b] = c_k^T y_b c_k``."""
    k, nb = c.shape[0], y.shape[0]
    out = np.zeros((k, nb))
    for b in range(nb):
        cy = c @ y[b]
        for i in range(k):
            acc = 0.0
            for j in range(c.shape[1]):
                acc += cy[i, j] * c[i, j]
            out[i, b] = acc
    return out


@njit(cache=True, error_model="numpy")
def _refine_powers(
    c: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    s_idx: np.ndarray,
    y: np.ndarray,
    t: float,
    mu: float,
    lam_k: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """The beam powers re-solved from the served SINR rows at the central slacks
    ``1 / (t lambda_k)`` along the recovered directions.

    Each row is a difference of terms up to ~1e4 times its right side (NOTES 8), so the powers
    of the dual formula carry the round-off of ``s_k = 1 - a_k lambda_k q_k``; the n_S x n_S
    system with the same directions reproduces the rows to the round-off of the system itself.
    When the new powers overrun the power row's central slack, V is scaled down (it only adds
    interference). ``y`` is returned unchanged when the system is singular or a power is not
    positive."""
    n_s, r = s_idx.size, c.shape[1]
    if n_s == 0:
        return y
    cs = np.ascontiguousarray(c[s_idx])
    dirs = np.empty((n_s, r, r))
    for j in range(n_s):
        pw = np.trace(y[s_idx[j]])
        dirs[j] = y[s_idx[j]] / (pw if pw > 0.0 else 1.0)
    g = _quad_forms(cs, dirs)  # (n_S, n_S) c_k^T D_j c_k
    a_mat = -g
    rhs = np.empty((n_s, 2))
    other = y[y.shape[0] - 1]  # V
    interf = _quad_forms(cs, other.reshape(1, r, r))
    for j in range(n_s):
        a_mat[j, j] += a[s_idx[j]] * g[j, j]
        rhs[j, 0] = b[s_idx[j]] + 1.0 / (t * lam_k[s_idx[j]])
        rhs[j, 1] = interf[j, 0]
    ok, sol = _lu_solve(a_mat, rhs)
    if not ok:
        return y
    p0, p1 = sol[:, 0].copy(), sol[:, 1].copy()
    budget = 1.0 - 1.0 / (t * mu)  # the central slack of the power row
    tr_other = np.trace(other)
    theta = 1.0
    if p0.sum() + p1.sum() + tr_other > budget and tr_other + p1.sum() > 0.0:
        theta = max(0.0, (budget - p0.sum()) / (tr_other + p1.sum()))
    p = p0 + theta * p1
    for v in p:
        if not v > 0.0:
            return y
    out = y.copy()
    for j in range(n_s):
        out[s_idx[j]] = dirs[j] * p[j]
    out[y.shape[0] - 1] = theta * other  # V (the unserved blocks are empty: their share is in V)
    return out


@njit(cache=True, error_model="numpy")
def recover(
    prob: Problem,
    a: np.ndarray,
    b: np.ndarray,
    e: np.ndarray,
    e_idx: np.ndarray,
    x: np.ndarray,
    t: float,
    low: np.ndarray,
    s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, float, float, float, bool]:  # pragma: no cover - compiled
    """The central primal in rank-one form and its certificate numbers, from the blocks alone:
    ``(y, received, gap_rel, residual_rel, primal_value, dual_value, finite)``.

    ``B_k^-1 = B^-1 + s'_k u_k u_k^T`` (``u_k = B^-1 c_k``, Sherman-Morrison): the beam keeps
    its direction ``u_k`` with every row value unchanged and V takes each block's PSD remainder
    (``dual`` module docstring, NOTES 5); the powers are then re-solved (:func:`_refine_powers`)."""
    c, w, s_idx, cost, m_det = prob[0], prob[1], prob[2], prob[4], prob[7]
    k, r = c.shape
    n_s = s_idx.size
    lam_k = np.zeros(k)
    for j in range(n_s):
        lam_k[s_idx[j]] = x[1 + j]
    minv, x_mat, q = factors(c, low)
    y = np.zeros((k + 1, r, r))
    v = m_det * minv
    for j in range(n_s):
        kk = s_idx[j]
        qk = q[kk, kk]
        u = x_mat[:, kk]
        sp = a[kk] * lam_k[kk] / s[j]
        coef = (1.0 + sp * qk) / qk
        for i1 in range(r):
            for i2 in range(r):
                uu = u[i1] * u[i2]
                y[kk, i1, i2] = coef * uu
                v[i1, i2] -= uu / qk
    y[k] = 0.5 * (v + v.T)
    y /= t
    y = _refine_powers(c, a, b, s_idx, y, t, x[0], lam_k)
    received = _quad_forms(c, y)
    total = received.sum(axis=1)
    p_val = w @ total
    d_val = cost @ x
    gap = (d_val - p_val) / max(abs(d_val), abs(p_val), 1e-300)
    tr = 0.0
    for i in range(k + 1):
        tr += np.trace(y[i])
    resid = max(0.0, tr - 1.0)
    for j in range(n_s):
        kk = s_idx[j]
        resid = max(resid, (b[kk] - (a[kk] * received[kk, kk] - total[kk])) / b[kk])
    for kk in e_idx:
        resid = max(resid, (e[kk] - total[kk]) / max(abs(e[kk]), 1.0))
    finite = bool(np.all(np.isfinite(y)))
    return y, received, gap, resid, p_val, d_val, finite
