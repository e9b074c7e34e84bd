"""The barrier of the fixed-alpha beam SDP's dual (``gcs_bs.beamforming.dual``): its data,
its value, gradient and Hessian from one Cholesky of B, and the starting points.

``x = (mu, lambda_S, nu_E)``; ``B = mu I + sum_k d_k c_k c_k^T`` with ``d_k = lambda_k - nu_k - w_k``;
the barrier objective is ``t d(x) - m log det B - sum_S log s_k - sum log x``, with
``s_k = 1 - a_k lambda_k c_k^T B^-1 c_k`` (``log det B_k = log det B + log s_k``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gcs_bs.beamforming import dual_kernels as kernels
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
    or a row's number is not finite (the caller then uses the conic path). The rows carry the
    conic rows' 1e-7 margins on ``g`` and ``pe``; an EH floor ``e_k <= 0`` holds for every S
    (``c_k^T S c_k >= 0``): it is dropped, since its multiplier would only have to travel to
    ~``1/(t |e_k|)`` (the conic path keeps the row; the optimum is the same)."""
    served = np.ascontiguousarray(problem.served, dtype=np.bool_)
    ok, w, a, b, e, eh = kernels.problem_rows(
        served, np.ascontiguousarray(problem.eh_active, dtype=np.bool_), np.ascontiguousarray(alpha, dtype=float),
        np.ascontiguousarray(problem.g_min, dtype=float), np.ascontiguousarray(problem.eta, dtype=float),
        float(problem.n_p), float(problem.pe),
    )  # fmt: skip
    if not ok:
        return None
    return DualData(np.asarray(problem.red.c, dtype=float), w, a, b, e, served, eh)


@dataclass(eq=False)
class _Eval:
    """The barrier's value at one dual point, the Cholesky factor of B and ``s``; the full
    factors (:meth:`_Dual.factors`) only where they are needed."""

    f: float
    chol: np.ndarray
    s: np.ndarray  # (n_S,) 1 - a lambda q
    minv: np.ndarray | None = None  # B^-1
    x_mat: np.ndarray | None = None  # B^-1 c^T (r, K)
    q: np.ndarray | None = None  # (K, K) c B^-1 c^T


class _Dual:
    """Index bookkeeping of one problem: ``x = (mu, lambda_S, nu_E)`` mapped onto ``(mu, d)``;
    :attr:`prob` is the same problem as the compiled kernels (``dual_kernels``) take it."""

    def __init__(self, data: DualData) -> None:
        self.data = data
        k, r, n_s, n_e = data.shape
        self.k, self.r = k, r
        self.s_idx = np.flatnonzero(data.served)
        self.e_idx = np.flatnonzero(data.eh)
        self.n = 1 + n_s + n_e
        self.cost = np.concatenate(([1.0], -data.b[self.s_idx], -data.e[self.e_idx]))
        self.m_det = (k - n_s + 1) + n_s  # log det B: once for V and per unserved block; B_k share it
        self.degree = float(self.m_det * r + self.n)  # the barrier's degree: the gap is degree / t
        self.a_s = np.ascontiguousarray(data.a[self.s_idx])
        # P (dz/dx, z = (mu, d_1..d_K), d_k = lambda_k - nu_k - w_k) as the kernels take it:
        # x's entry of lambda_k and of nu_k, or -1
        lam_col, nu_col = np.full(k, -1, dtype=np.int64), np.full(k, -1, dtype=np.int64)
        lam_col[self.s_idx] = np.arange(1, 1 + n_s)
        nu_col[self.e_idx] = np.arange(1 + n_s, 1 + n_s + n_e)
        c = np.ascontiguousarray(data.c, dtype=float)
        w = np.ascontiguousarray(data.w, dtype=float)
        self.prob = (c, w, self.s_idx, self.a_s, self.cost, lam_col, nu_col, float(self.m_det))

    @cached_property
    def p(self) -> np.ndarray:
        """P as a matrix (1 + K, n): dz/dx."""
        k, n_s, n_e = self.k, self.s_idx.size, self.e_idx.size
        p = np.zeros((1 + k, self.n))
        p[0, 0] = 1.0
        p[1 + self.s_idx, 1 + np.arange(n_s)] = 1.0
        p[1 + self.e_idx, 1 + n_s + np.arange(n_e)] = -1.0
        return p

    @cached_property
    def pd(self) -> np.ndarray:
        """The rows of P that give ``d = pd x - w``."""
        return np.ascontiguousarray(self.p[1:, :])

    @cached_property
    def ct(self) -> np.ndarray:
        return np.ascontiguousarray(self.data.c.T)

    @cached_property
    def cs_t(self) -> np.ndarray:
        return np.ascontiguousarray(self.data.c[self.s_idx].T)

    def split(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        n_s = self.s_idx.size
        return float(x[0]), x[1 : 1 + n_s], x[1 + n_s :]

    def d_coeffs(self, x: np.ndarray) -> np.ndarray:
        return self.pd @ x - self.data.w

    def evaluate(self, x: np.ndarray, t: float) -> _Eval | None:
        """The barrier value at ``x``, or None outside the domain (the line search's test)."""
        ok, f, chol, s = kernels.barrier(self.prob, np.ascontiguousarray(x, dtype=float), float(t))
        return _Eval(f, chol, s) if ok else None

    def factors(self, ev: _Eval) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``B^-1``, ``B^-1 c^T`` and ``c B^-1 c^T`` from the Cholesky factor (kept on ``ev``)."""
        if ev.minv is None or ev.x_mat is None or ev.q is None:
            ev.minv, ev.x_mat, ev.q = kernels.factors(self.prob[0], ev.chol)
        return ev.minv, ev.x_mat, ev.q

    def newton(self, x: np.ndarray, t: float, ev: _Eval) -> tuple[np.ndarray, np.ndarray]:
        """Gradient and Hessian of the barrier objective at ``x`` (see the module docstring).

        ``mu I`` is treated as r more rank-one terms ``e_i e_i^T`` sharing one coefficient:
        with ``C_x = [C; I]`` and ``Q_x = C_x B^-1 C_x^T``, the log det B part is
        ``P_x^T diag(Q_x)`` and ``P_x^T (Q_x o Q_x) P_x`` (``P_x`` maps x onto the K + r
        coefficients), and each ``q_k = (Q_x)_kk`` has gradient ``-(Q_x)_k.^2`` and Hessian
        ``2 (Q_x)_k. (Q_x)_.k o Q_x``: a handful of array operations whatever K."""
        grad, hess = kernels.newton(self.prob, np.ascontiguousarray(x, dtype=float), float(t), ev.chol, ev.s)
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
    return kernels.cold_start(
        dual.prob, np.ascontiguousarray(data.a, dtype=float), np.asarray(data.served, dtype=np.bool_),
        dual.e_idx, _UPLINK_TAU, _UPLINK_ITERS,
    )  # fmt: skip


def _feasible(dual: _Dual, x: np.ndarray) -> np.ndarray | None:
    """``x`` made strictly dual feasible with small moves: a row with ``s_k <= 0`` gets a
    smaller ``lambda_k`` (s_k grows as lambda_k falls), an indefinite B a larger ``mu``."""
    ok, out = kernels.feasible(dual.prob, np.ascontiguousarray(x, dtype=float))
    return out if ok else None


def _synchronised_t(dual: _Dual, x: np.ndarray) -> float | None:
    """The barrier parameter at which ``x`` is most central (least Newton decrement): the
    Hessian does not depend on t, the gradient is affine in it (``g0 + t cost``)."""
    t = float(kernels.synchronised_t(dual.prob, np.ascontiguousarray(x, dtype=float)))
    return t if t > 0 else None
