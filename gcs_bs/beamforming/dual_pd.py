"""A primal-dual interior-point method (Mehrotra predictor-corrector, HKM direction) on the
fixed-alpha beam SDP's dual, for the instances the barrier path of ``dual`` cannot follow.

The SDP in the dual's form (``gcs_bs.beamforming.dual``): minimise ``cost . x`` over
``x = (mu, lambda_S, nu_E) >= 0`` with the slack blocks ``Z_0 = B(x)`` (the V block and the
unserved blocks, which share it: weight ``m_0 = K - n_S + 1``) and ``Z_j = B(x) - a_j lambda_j
c_j c_j^T`` (served j) PSD. Its primal has one PSD block ``X_b`` per slack block and a slack
``p_i >= 0`` per row; every constraint matrix is ``I`` or a rank-one ``c_k c_k^T``, so the
Schur complement ``M_il = sum_b tr(F_i X_b F_l Z_b^-1)`` is assembled from the (K, K) products
``C X_b C^T`` and ``C Z_b^-1 C^T`` (``O(n_b (K r^2 + K^2 r))``), and ``Z_b^-1`` from one Cholesky
of ``B`` by Sherman-Morrison.

Why it converges where the barrier method stalls: near the SINR feasibility edge (clusters of
nearly collinear channels, K=32) the dual barrier's minimiser at a small barrier parameter is
far from any starting point along a curved valley (``s_k = 1 - a_k lambda_k q_k`` couples the
multipliers of a cluster), and damped Newton on a fixed barrier walks it a few per cent a step.
The primal-dual method never minimises a fixed barrier: the dual iterate stays strictly
feasible (``Z`` is computed from ``x``), the primal moves with it (the HKM step removes the
primal residual at a full step), and Mehrotra's centring ``sigma = (mu_aff / mu)^3`` chooses
per iteration how far to go; the iteration count is that of a generic SDP interior-point
method (measured: 8-12 on ordinary slots, up to ~60 at 95 % of the SINR edge at K=32), set by
the duality measure's geometric decrease, not by the barrier's level-set distance. It returns
the dual point at a moderate duality measure; the caller (``dual._primal_dual``) continues the
barrier path from there, and that path's central primal is what is recovered and certified.
Limitation: without a homogeneous embedding, a problem that is infeasible or feasible only in
a sliver makes the primal steps stall (~1e-3); the iteration cap then reports ``failed``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import numpy as np
from scipy.linalg import lapack

from gcs_bs.beamforming.dual_barrier import _Dual

__all__ = ["PdResult", "primal_dual", "primal_dual_points"]

_MAX_ITER = 80
# the fraction of the step to the boundary taken (measured at K=32: 0.98 lets the primal blocks
# reach eigenvalues ~1e-9 while the primal residual is still large, and the primal steps then
# stall at ~1e-3 for 60-70 iterations; 0.9 takes the EH-floor slots from 86-110 iterations to
# 58-61, the others from 27-38 to 18, the infeasible ones from 32-89 to 20-37)
_STEP_FRACTION = 0.9
# the step lengths' bisection after the halving (2^-refine of an octave; predictor,
# corrector): each probe is a Cholesky of every block (at K=50 half the method's time);
# measured at K=32, (1, 2) take the same iterations as (3, 5), 0.9 of the step being taken
# anyway. Above _COARSE_MIN served UAS only: below, the default flight's decisions stay
_REFINE = (3, 5)
_REFINE_COARSE = (1, 2)
_COARSE_MIN = 16


class PdResult:
    """The last dual iterate, its duality measure (the gap is ``degree * mu``), the iteration
    count and ``status``: ``converged`` (measure below the target), ``infeasible`` (a strictly
    dual-feasible x with negative objective) or ``failed``."""

    __slots__ = ("iterations", "mu", "status", "x")

    def __init__(self, x: np.ndarray, mu: float, iterations: int, status: str) -> None:
        self.x, self.mu, self.iterations, self.status = x, mu, iterations, status


class _Blocks:
    """The slack blocks at one dual point: ``Z_b`` and ``Z_b^-1`` stacked (n_b, r, r)."""

    def __init__(self, dual: _Dual, x: np.ndarray) -> None:
        data = dual.data
        c = data.c
        n_s = dual.s_idx.size
        bmat = (dual.ct * dual.d_coeffs(x)) @ c
        bmat.flat[:: dual.r + 1] += x[0]
        chol, info = lapack.dpotrf(bmat, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError("B not positive definite")
        linv, _ = lapack.dtrtri(chol, lower=1)
        minv = linv.T @ linv
        u = minv @ dual.cs_t  # (r, n_S) B^-1 c_j
        q = np.einsum("ij,ij->j", dual.cs_t, u)
        al = dual.a_s * x[1 : 1 + n_s]
        s = 1.0 - al * q
        if n_s and s.min() <= 0.0:
            raise np.linalg.LinAlgError("B_k not positive definite")
        cs = c[dual.s_idx]
        z = np.empty((1 + n_s, dual.r, dual.r))
        z[0] = bmat
        z[1:] = bmat[None] - al[:, None, None] * cs[:, :, None] * cs[:, None, :]
        zi = np.empty_like(z)
        zi[0] = minv
        zi[1:] = minv[None] + (al / s)[:, None, None] * (u.T[:, :, None] * u.T[:, None, :])
        self.z, self.zi = z, zi


def _apply(dual: _Dual, y: np.ndarray) -> np.ndarray:
    """``A(Y)_i = sum_b <F_i^b, Y_b>`` for a stack of (possibly non-symmetric) blocks."""
    c = dual.data.c
    total = y.sum(axis=0)
    quad = np.sum((c @ total) * c, axis=1)  # sum_b c_k^T Y_b c_k
    out = dual.p.T @ np.concatenate([[np.trace(total)], quad])
    if dual.s_idx.size:
        cs = dual.cs_t.T
        own = np.sum(np.matmul(y[1:], cs[:, :, None])[:, :, 0] * cs, axis=1)  # c_j^T Y_{b(j)} c_j
        out[1 : 1 + dual.s_idx.size] -= dual.a_s * own
    return out


def _dz(dual: _Dual, dx: np.ndarray) -> np.ndarray:
    """``dZ_b = sum_i dx_i F_i^b`` stacked."""
    c = dual.data.c
    n_s = dual.s_idx.size
    dd = dual.pd @ dx
    db = (dual.ct * dd) @ c
    db.flat[:: dual.r + 1] += dx[0]
    out = np.empty((1 + n_s, dual.r, dual.r))
    out[0] = db
    if n_s:
        cs = c[dual.s_idx]
        out[1:] = db[None] - (dual.a_s * dx[1 : 1 + n_s])[:, None, None] * cs[:, :, None] * cs[:, None, :]
    return out


def _schur(dual: _Dual, x_blocks: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """``M_il = sum_b tr(F_i^b X_b F_l^b Z_b^-1)`` (symmetric; see the module docstring)."""
    c = dual.data.c
    k = dual.k
    n_s = dual.s_idx.size
    cx = c @ x_blocks  # (n_b, K, r)
    cz = c @ zi
    cxc = cx @ dual.ct  # (n_b, K, K) c_k^T X c_l
    czc = cz @ dual.ct
    g = np.empty((x_blocks.shape[0], 1 + k, 1 + k))
    g[:, 0, 0] = np.einsum("brs,brs->b", x_blocks, zi)
    g[:, 0, 1:] = g[:, 1:, 0] = np.einsum("bkr,bkr->bk", cz, cx)
    g[:, 1:, 1:] = cxc * czc
    p = dual.p
    m = p.T @ g.sum(axis=0) @ p
    if n_s:
        j = np.arange(n_s)
        rows = g[1 + j, 1 + dual.s_idx, :] @ p  # (n_S, n): G^b[k_b, :] P
        corr = -dual.a_s[:, None] * rows
        m[1 + j, :] += corr
        m[:, 1 + j] += corr.T
        m[1 + j, 1 + j] += dual.a_s**2 * g[1 + j, 1 + dual.s_idx, 1 + dual.s_idx]
    return m


def _step(ok: Callable[[float], bool], cap: float, refine: int) -> float:
    """The largest step in ``(0, cap]`` that ``ok`` accepts, to a factor ``2^-refine``
    (halving from ``cap`` to a feasible step, then bisection in that octave; 0 if none)."""
    if ok(cap):
        return cap
    hi, lo = cap, 0.5 * cap
    while not ok(lo):
        hi, lo = lo, 0.5 * lo
        if lo < 1e-12:
            return 0.0
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _psd_ok(mat: np.ndarray, dmat: np.ndarray) -> Callable[[float], bool]:
    """Is every block of ``mat + alpha dmat`` positive definite (one batched Cholesky)."""

    def ok(alpha: float) -> bool:
        try:
            np.linalg.cholesky(mat + alpha * dmat)
        except np.linalg.LinAlgError:
            return False
        return True

    return ok


def _dual_ok(dual: _Dual, x: np.ndarray, dx: np.ndarray) -> Callable[[float], bool]:
    """Is ``x + alpha dx`` strictly dual feasible (one Cholesky of B and the ``s_k`` test)."""

    def ok(alpha: float) -> bool:
        return dual.evaluate(x + alpha * dx, 0.0) is not None

    return ok


def _max_vec(v: np.ndarray, dv: np.ndarray) -> float:
    neg = dv < 0
    return min(1.0, float(np.min(-v[neg] / dv[neg]))) if np.any(neg) else 1.0


def primal_dual(dual: _Dual, x: np.ndarray, gap_target: float, max_iter: int = _MAX_ITER) -> PdResult:
    """Mehrotra predictor-corrector from the strictly dual-feasible ``x`` (the primal starts
    perfectly centred, ``X_b = mu m_b Z_b^-1``, ``p = mu / x``) until ``degree * mu`` is below
    ``gap_target`` relative to the dual objective."""
    return next(primal_dual_points(dual, x, (gap_target,), max_iter))


def primal_dual_points(
    dual: _Dual, x: np.ndarray, gap_targets: Sequence[float], max_iter: int = _MAX_ITER
) -> Iterator[PdResult]:
    """:func:`primal_dual` yielding a ``converged`` point at each of the decreasing
    ``gap_targets`` in turn (one run: the iteration goes on from where it was when the caller
    asks for the next), and a final ``failed``/``infeasible`` point if it ends otherwise.
    Why: the barrier polish from a point of the primal-dual method succeeds or stalls
    erratically with the handover gap (measured at K=32: from 1e-3 a third stall, from any
    one of 1e-4..1e-7 some stall, but nearly never all), so the caller tries the next."""
    targets = list(gap_targets)
    refine_p, refine_c = _REFINE_COARSE if dual.s_idx.size > _COARSE_MIN else _REFINE
    n_s = dual.s_idx.size
    mult = np.ones(1 + n_s)
    mult[0] = dual.m_det - n_s
    degree = dual.degree
    cost = dual.cost
    try:
        blocks = _Blocks(dual, x)
    except np.linalg.LinAlgError:
        yield PdResult(x, np.inf, 0, "failed")
        return
    grad = _apply(dual, mult[:, None, None] * blocks.zi) + 1.0 / x  # the barrier's -gradient
    mu = float(cost @ grad) / float(grad @ grad)
    if not mu > 0:
        mu = float(cost @ x) / degree
    xb = mu * mult[:, None, None] * blocks.zi
    p = mu / x
    for it in range(1, max_iter + 1):
        try:
            m = _schur(dual, xb, blocks.zi)
            m[np.diag_indices_from(m)] += p / x
            chol, info = lapack.dpotrf(m, lower=1)
            if info != 0:
                yield PdResult(x, mu, it, "failed")
                return
            # predictor (sigma = 0)
            dx_a, _ = lapack.dpotrs(chol, -cost, lower=1)
            dz_a = _dz(dual, dx_a)
            dxb_a = -xb - xb @ dz_a @ blocks.zi
            dxb_a = 0.5 * (dxb_a + np.swapaxes(dxb_a, 1, 2))
            dp_a = -p - p * dx_a / x
            a_p = _step(_psd_ok(xb, dxb_a), _max_vec(p, dp_a), refine_p)
            a_d = _step(_dual_ok(dual, x, dx_a), _max_vec(x, dx_a) * 0.999, refine_p)
            mu_a = (
                float(np.einsum("brs,brs->", xb + a_p * dxb_a, blocks.z + a_d * dz_a))
                + float((p + a_p * dp_a) @ (x + a_d * dx_a))
            ) / degree
            sigma = min(1.0, (mu_a / mu) ** 3)
            # corrector
            corr_x = dxb_a @ dz_a @ blocks.zi
            corr_p = dp_a * dx_a / x
            target = sigma * mu * mult[:, None, None] * blocks.zi
            rhs = sigma * mu * (_apply(dual, mult[:, None, None] * blocks.zi) + 1.0 / x) - cost
            rhs -= _apply(dual, corr_x) + corr_p
            dx, _ = lapack.dpotrs(chol, rhs, lower=1)
            dz = _dz(dual, dx)
            dxb = target - xb - xb @ dz @ blocks.zi - corr_x
            dxb = 0.5 * (dxb + np.swapaxes(dxb, 1, 2))
            dp = sigma * mu / x - p - p * dx / x - corr_p
            a_p = _STEP_FRACTION * _step(_psd_ok(xb, dxb), _max_vec(p, dp), refine_c)
            a_d = _STEP_FRACTION * _step(_dual_ok(dual, x, dx), _max_vec(x, dx) * 0.999, refine_c)
        except np.linalg.LinAlgError:
            yield PdResult(x, mu, it, "failed")
            return
        xb, p = xb + a_p * dxb, p + a_p * dp
        x_new = x + a_d * dx
        for _ in range(30):  # the dual step must stay strictly feasible (round-off at the edge)
            try:
                blocks = _Blocks(dual, x_new)
                break
            except np.linalg.LinAlgError:
                a_d *= 0.5
                x_new = x + a_d * dx
        else:
            yield PdResult(x, mu, it, "failed")
            return
        x = x_new
        mu = (float(np.einsum("brs,brs->", xb, blocks.z)) + float(p @ x)) / degree
        d_val = float(cost @ x)
        if d_val < -1e-9 * float(np.abs(cost) @ x):
            yield PdResult(x, mu, it, "infeasible")
            return
        if not np.isfinite(mu):
            yield PdResult(x, mu, it, "failed")
            return
        while targets and degree * mu <= targets[0] * abs(d_val):
            targets.pop(0)
            yield PdResult(x.copy(), mu, it, "converged")
        if not targets:
            return
    yield PdResult(x, mu, max_iter, "failed")
