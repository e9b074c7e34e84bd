"""The barrier of the fixed-alpha beam SDP's dual (``gcs_bs.beamforming.dual``): its data,
its value, gradient and Hessian from one Cholesky of B, and the starting points.

``x = (mu, lambda_S, nu_E)``; ``B = mu I + sum_k d_k c_k c_k^T`` with ``d_k = lambda_k - nu_k - w_k``;
the barrier objective is ``t d(x) - m log det B - sum_S log s_k - sum log x``, with
``s_k = 1 - a_k lambda_k c_k^T B^-1 c_k`` (``log det B_k = log det B + log s_k``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from gcs_bs.beamforming.problem import SlotProblem

__all__ = ["DualData", "dual_data"]

#: The cold start's uplink fixed point: its damping (s_k = 1 - tau at the fixed point) and
#: iteration cap (measured: 100 iterations take K=32 near its feasibility edge from 332 to
#: 84 Newton steps, each iteration a Cholesky, ~1/6 of a Newton step).
_UPLINK_TAU = 0.7
_UPLINK_ITERS = 100


@dataclass(frozen=True, eq=False)
class DualData:
    """One fixed-alpha problem's numbers (reduced normalised units)."""

    c: np.ndarray  # (K, r) reduced channels
    w: np.ndarray  # (K,) harvest weights eta (1 - alpha)
    a: np.ndarray  # (K,) 1 + 1/g (served)
    b: np.ndarray  # (K,) 1 + n_p / alpha (served)
    e: np.ndarray  # (K,) EH floors in received-power units
    served: np.ndarray  # (K,) bool
    eh: np.ndarray  # (K,) bool

    @property
    def shape(self) -> tuple[int, int, int, int]:
        k, r = self.c.shape
        return k, r, int(np.sum(self.served)), int(np.sum(self.eh))


def dual_data(problem: SlotProblem, alpha: np.ndarray) -> DualData | None:
    """The dual's data for ``problem`` at ``alpha``, or None when a served split is not in (0, 1)
    (the caller then uses the conic path)."""
    served = np.asarray(problem.served, dtype=bool)
    eh = np.asarray(problem.eh_active, dtype=bool)
    alpha = np.asarray(alpha, dtype=float)
    if np.any(served & ~((alpha > 0.0) & (alpha < 1.0))) or np.any(eh & (alpha >= 1.0)):
        return None
    g_eff = problem.g_min * (1.0 + 1e-7)  # the conic rows' margins
    one_minus = 1.0 - alpha
    w = problem.eta * one_minus
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(served, 1.0 + 1.0 / g_eff, 0.0)
        b = np.where(served, 1.0 + problem.n_p / np.where(served, alpha, 1.0), 0.0)
        e = np.where(eh, problem.pe * (1.0 + 1e-7) / (problem.eta * one_minus) - 1.0, 0.0)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(e))):
        return None
    # a floor e_k <= 0 holds for every S (c_k^T S c_k >= 0): redundant, and its multiplier would
    # only have to travel to ~1/(t |e_k|) (the conic path keeps the row; the optimum is the same)
    eh = eh & (e > 0.0)
    e = np.where(eh, e, 0.0)
    return DualData(np.asarray(problem.red.c, dtype=float), w, a, b, e, served, eh)


@dataclass(eq=False)
class _Eval:
    """The barrier's value at one dual point, the Cholesky factor of B and ``s``; the full
    factors (:meth:`_Dual.factors`) only where a Newton step is taken."""

    f: float
    chol: np.ndarray
    s: np.ndarray  # (n_S,) 1 - a lambda q
    linv: np.ndarray | None = None  # L^-1
    minv: np.ndarray | None = None  # B^-1
    x_mat: np.ndarray | None = None  # B^-1 c^T (r, K)
    q: np.ndarray | None = None  # (K, K) c B^-1 c^T


class _Dual:
    """Index bookkeeping of one problem: ``x = (mu, lambda_S, nu_E)`` mapped onto ``(mu, d)``."""

    def __init__(self, data: DualData) -> None:
        self.data = data
        k, r, n_s, n_e = data.shape
        self.k, self.r = k, r
        self.s_idx = np.flatnonzero(data.served)
        self.e_idx = np.flatnonzero(data.eh)
        self.n = 1 + n_s + n_e
        self.cost = np.concatenate([[1.0], -data.b[self.s_idx], -data.e[self.e_idx]])
        # P: dz/dx with z = (mu, d_1..d_K), d_k = lambda_k - nu_k - w_k
        p = np.zeros((1 + k, self.n))
        p[0, 0] = 1.0
        p[1 + self.s_idx, 1 + np.arange(n_s)] = 1.0
        p[1 + self.e_idx, 1 + n_s + np.arange(n_e)] = -1.0
        self.p = p
        self.m_det = (k - n_s + 1) + n_s  # log det B: once for V and per unserved block; B_k share it
        self.degree = float(self.m_det * r + self.n)  # the barrier's degree: the gap is degree / t
        self.a_s = data.a[self.s_idx]
        self.pd = p[1:, :]  # d = pd x - w
        self.ct = np.ascontiguousarray(data.c.T)
        self.cs_t = np.ascontiguousarray(data.c[self.s_idx].T)
        self.ar_s = np.arange(n_s)
        # the K channels and the r unit vectors of mu I, and x's map onto their coefficients
        self.cx = np.vstack([data.c, np.eye(r)])
        self.cx_t = np.ascontiguousarray(self.cx.T)
        self.px = np.vstack([p[1:], np.tile(p[:1], (r, 1))])

    def split(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        n_s = self.s_idx.size
        return float(x[0]), x[1 : 1 + n_s], x[1 + n_s :]

    def d_coeffs(self, x: np.ndarray) -> np.ndarray:
        return self.pd @ x - self.data.w

    def evaluate(self, x: np.ndarray, t: float) -> _Eval | None:
        """The barrier value at ``x``, or None outside the domain (the line search's test)."""
        if x.min() <= 0.0:
            return None
        c = self.data.c
        bmat = (self.ct * (self.pd @ x - self.data.w)) @ c
        bmat.flat[:: self.r + 1] += x[0]
        # LAPACK directly: scipy.linalg's wrappers cost more than these small factorisations
        chol, info = lapack.dpotrf(bmat, lower=1)
        if info != 0:
            return None
        diag = chol.diagonal()
        if diag.min() <= 0.0:
            return None
        n_s = self.s_idx.size
        if n_s:
            # (dtrtri and a product: LAPACK's triangular solve dtrtrs is ~1000x slower here)
            linv, info = lapack.dtrtri(chol, lower=1)
            z = linv @ self.cs_t
            s = 1.0 - self.a_s * x[1 : 1 + n_s] * np.einsum("ij,ij->j", z, z)
            if info != 0 or s.min() <= 0.0:
                return None
            log_s = float(np.log(s).sum())
        else:
            s, log_s = np.zeros(0), 0.0
        f = t * float(self.cost @ x) - 2.0 * self.m_det * float(np.log(diag).sum()) - log_s - float(np.log(x).sum())
        return _Eval(f, chol, s, linv=linv if n_s else None)

    def factors(self, ev: _Eval) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``B^-1``, ``B^-1 c^T`` and ``c B^-1 c^T`` from the Cholesky factor (kept on ``ev``)."""
        if ev.minv is None or ev.x_mat is None or ev.q is None:
            linv = ev.linv if ev.linv is not None else lapack.dtrtri(ev.chol, lower=1)[0]
            ev.minv = linv.T @ linv
            ev.x_mat = ev.minv @ self.ct
            ev.q = self.data.c @ ev.x_mat
        return ev.minv, ev.x_mat, ev.q

    def newton(self, x: np.ndarray, t: float, ev: _Eval) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Hessian of the barrier objective at ``x`` (see the module docstring).

        ``mu I`` is treated as r more rank-one terms ``e_i e_i^T`` sharing one coefficient:
        with ``C_x = [C; I]`` and ``Q_x = C_x B^-1 C_x^T``, the log det B part is
        ``P_x^T diag(Q_x)`` and ``P_x^T (Q_x o Q_x) P_x`` (``P_x`` maps x onto the K + r
        coefficients), and each ``q_k = (Q_x)_kk`` has gradient ``-(Q_x)_k.^2`` and Hessian
        ``2 (Q_x)_k. (Q_x)_.k o Q_x``: a handful of array operations whatever K."""
        minv = ev.minv
        if minv is None:
            linv = ev.linv if ev.linv is not None else lapack.dtrtri(ev.chol, lower=1)[0]
            minv = ev.minv = linv.T @ linv
        qx = self.cx @ (minv @ self.cx_t)  # (K + r, K + r)
        px = self.px
        grad = t * self.cost - self.m_det * (px.T @ np.diagonal(qx)) - 1.0 / x
        inner = self.m_det * (qx * qx)
        n_s = self.s_idx.size
        if n_s:
            a, s, lam = self.a_s, ev.s, x[1 : 1 + n_s]
            qs = qx[self.s_idx]  # (n_S, K + r)
            coef = a * lam / s
            inner += 2.0 * qx * ((qs.T * coef) @ qs)
            gqx = -(qs * qs) @ px  # (n_S, n): x-gradient of each q_k
            # s_k = 1 - a_k lambda_k q_k:  grad s_k = -a_k (q_k e_lambda_k + lambda_k grad q_k)
            gs = -(a * lam)[:, None] * gqx
            gs[self.ar_s, 1 + self.ar_s] -= a * qs[self.ar_s, self.s_idx]
            v = gs / s[:, None]
            grad -= v.sum(axis=0)
            hess = px.T @ inner @ px + v.T @ v
            cross = (a / s)[:, None] * gqx  # rows lambda_k of -sum (hess s_k) / s_k's cross terms
            hess[1 : 1 + n_s, :] += cross
            hess[:, 1 : 1 + n_s] += cross.T
        else:
            hess = px.T @ inner @ px
        hess[np.diag_indices_from(hess)] += 1.0 / (x * x)
        return grad, hess


def _cold_start(dual: _Dual) -> np.ndarray:
    """``mu`` above the harvest weights' spectrum (B > 0 at lambda = nu = 0), each ``lambda_k``
    at a damped uplink fixed point ``lambda_k = tau / (a_k q_k(lambda))`` there (at most
    :data:`_UPLINK_ITERS` iterations), ``nu_k`` a hundredth of it.

    Why the fixed point: ``s_k = 1 - a_k lambda_k q_k`` couples the multipliers of UAS whose
    channels are nearly collinear (a ULA's users at close angles, cos > 0.999 at K=32): a
    ``lambda_k`` can only grow with its neighbours' (they raise B along ``c_k``). From the
    independent guess ``1 / (2 a_k q_k)`` at lambda = 0 the barrier's first centring has to
    walk that curved valley a few per cent per Newton step (280 of 332 steps measured near the
    SINR feasibility edge at K=32); the standard-interference-function iteration (Yates 1995)
    walks it at one Cholesky a step and lands within a few Newton steps of the valley floor."""
    data = dual.data
    c, w = data.c, data.w
    norms2 = np.sum(c * c, axis=1)
    mu = 2.0 * (float(np.sum(w * norms2)) + float(np.max(norms2)) * 1e-3 + 1e-12)
    bmat = mu * np.eye(dual.r) - (c.T * w) @ c
    q = np.einsum("kr,rs,ks->k", c, np.linalg.inv(bmat), c)
    lam_k = 0.5 / np.maximum(data.a * q, 1e-300)
    nu = 0.01 * lam_k[dual.e_idx]
    nu = np.where(data.served[dual.e_idx], nu, 0.01 * mu / np.maximum(norms2[dual.e_idx], 1e-300))
    x = np.concatenate([[mu], lam_k[dual.s_idx], nu])
    n_s = dual.s_idx.size
    for _ in range(_UPLINK_ITERS if n_s else 0):
        bmat = (dual.ct * dual.d_coeffs(x)) @ c
        bmat.flat[:: dual.r + 1] += mu
        chol, info = lapack.dpotrf(bmat, lower=1)
        if info != 0:
            break
        linv, info = lapack.dtrtri(chol, lower=1)
        z = linv @ dual.cs_t
        new = _UPLINK_TAU / np.maximum(dual.a_s * np.einsum("ij,ij->j", z, z), 1e-300)
        change = float(np.max(np.abs(new - x[1 : 1 + n_s]) / new))
        x[1 : 1 + n_s] = new
        if info != 0 or change < 1e-2:
            break
    return x


def _feasible(dual: _Dual, x: np.ndarray) -> np.ndarray | None:
    """``x`` made strictly dual feasible with small moves: a row with ``s_k <= 0`` gets a
    smaller ``lambda_k`` (s_k grows as lambda_k falls), an indefinite B a larger ``mu``."""
    x = x.copy()
    n_s = dual.s_idx.size
    c = dual.data.c
    for _ in range(60):
        if dual.evaluate(x, 1.0) is not None:
            return x
        bmat = (c.T * dual.d_coeffs(x)) @ c
        bmat[np.diag_indices(dual.r)] += x[0]
        chol, info = lapack.dpotrf(bmat, lower=1)
        if info != 0 or n_s == 0:
            x[0] *= 1.25
            continue
        linv, _ = lapack.dtrtri(chol, lower=1)
        z = linv @ c[dual.s_idx].T
        q = np.sum(z * z, axis=0)
        lam = x[1 : 1 + n_s]
        s_k = 1.0 - dual.a_s * lam * q
        # lambda_k to where s_k = 0.1 (where it is below), then the loop rechecks B
        x[1 : 1 + n_s] = np.where(s_k < 0.1, 0.9 / np.maximum(dual.a_s * q, 1e-300), lam)
    return None


def _synchronised_t(dual: _Dual, x: np.ndarray) -> float | None:
    """The barrier parameter at which ``x`` is most central (least Newton decrement): the
    Hessian does not depend on t, the gradient is affine in it (``g0 + t cost``)."""
    ev = dual.evaluate(x, 0.0)
    if ev is None:
        return None
    g0, hess = dual.newton(x, 0.0, ev)
    chol, info = lapack.dpotrf(hess, lower=1)
    if info != 0:
        return None
    sol, info = lapack.dpotrs(chol, np.column_stack([dual.cost, g0]), lower=1)
    if info != 0:
        return None
    denom = float(dual.cost @ sol[:, 0])
    t = -float(dual.cost @ sol[:, 1]) / denom if denom > 0 else -1.0
    return t if t > 0 and math.isfinite(t) else None
