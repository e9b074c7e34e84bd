"""The MPC slot QP built in cvxpy with parameters (DPP), for comparison with the direct OSQP path.

Same problem as :class:`gcs_bs.control.mpc.SlotQp`: ``min |W_q (S x^ + T dU)|^2 +
|W_r dU|^2 + rho sum(slack)`` under the increment, input and keep-out rows, with ``W_q``,
``W_r`` the symmetric square roots of ``Q^`` and ``R^`` (constant per controller). Built
once, solved every slot after setting the parameter values, so cvxpy's canonicalisation is
cached; rows that are off get a finite lower bound of -1e6 (parameters must be finite).
"""

from __future__ import annotations

import time

import numpy as np

from gcs_bs.control.mpc import SlotQp

__all__ = ["CvxpySlotQp"]

_OFF = -1.0e6


def _sqrtm_psd(m: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(m)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


class CvxpySlotQp:
    """A parametrised cvxpy problem for slot QPs of one shape (horizon, keep-out slots)."""

    def __init__(self, template: SlotQp, solver: str = "CLARABEL") -> None:
        import cvxpy as cp

        nd = template.t.shape[1]
        ny = template.t.shape[0]
        nk = template.ko_a.shape[0]
        self.solver = solver
        self.du = cp.Variable(nd)
        self.slack = cp.Variable(template.n_slack) if template.n_slack else None
        self.e = cp.Parameter(ny)
        self.t = cp.Parameter((ny, nd))
        self.du_lo, self.du_hi = cp.Parameter(nd), cp.Parameter(nd)
        self.cu_lo, self.cu_hi = cp.Parameter(nd), cp.Parameter(nd)
        wq, wr = _sqrtm_psd(template.q_hat), _sqrtm_psd(template.r_hat)
        objective = cp.sum_squares(wq @ (self.e + self.t @ self.du)) + cp.sum_squares(wr @ self.du)
        cons = [
            self.du >= self.du_lo,
            self.du <= self.du_hi,
            template.c @ self.du >= self.cu_lo,
            template.c @ self.du <= self.cu_hi,
        ]
        if nk and self.slack is not None:
            slack = self.slack
            self.ko_a, self.ko_lo = cp.Parameter((nk, nd)), cp.Parameter(nk)
            pick = np.zeros((nk, template.n_slack))
            pick[np.arange(nk), template.ko_slack] = 1.0
            cons += [self.ko_a @ self.du + pick @ slack >= self.ko_lo, slack >= 0]
            objective = (
                objective + template.slack_penalty * cp.sum(slack) + template.slack_quadratic * cp.sum_squares(slack)
            )
        self.problem = cp.Problem(cp.Minimize(objective), cons)

    def solve(self, qp: SlotQp) -> tuple[np.ndarray, float, str]:
        """Set the parameters from ``qp``, solve; returns ``(z, wall time s, status)``."""
        self.e.value = qp.s @ qp.x_hat
        self.t.value = qp.t
        self.du_lo.value, self.du_hi.value = qp.du_lo, qp.du_hi
        self.cu_lo.value, self.cu_hi.value = qp.cu_lo, qp.cu_hi
        if self.slack is not None:
            self.ko_a.value = qp.ko_a
            self.ko_lo.value = np.where(np.isfinite(qp.ko_lo), qp.ko_lo, _OFF)
        t0 = time.perf_counter()
        self.problem.solve(solver=self.solver)
        elapsed = time.perf_counter() - t0
        z = self.du.value if self.slack is None else np.concatenate([self.du.value, self.slack.value])
        return np.asarray(z), elapsed, str(self.problem.status)
