"""Algorithm 2 as the paper writes it: SDR + SCA problem ``p4``, then problem ``p6``, in cvxpy.

The faithful baseline and the speed comparison for the ``exact`` scheme. Each iteration
rebuilds both problems (as the paper's CVX code would) with the SCA local points
``zeta^(l), delta^(l)`` of eqs. ``constr3``-``constr7`` taken from the previous solve, and
solves them with Clarabel. Complex Hermitian W_k, V of full size Nt. Units are
noise-normalised (NOTES 5): ``h~ = h sqrt(Pmax / sigma^2)``, W as fractions of Pmax.
The FBL dispersion term carries ``log2(e)`` unless the link's formula is ``"paper"``.
"""

from __future__ import annotations

import math
import time

import cvxpy as cp
import numpy as np
from scipy.special import ndtri

from protocol.link import LOG2_E
from protocol.scenario import BaseStation, LinkSettings

__all__ = ["paper_ao"]

_OK = ("optimal", "optimal_inaccurate")


def _vub(zeta: cp.Expression | np.ndarray, zeta_l: np.ndarray):
    """Eq. ``constr3``: tangent upper bound of ``sqrt(1 - (1+zeta)^-2)`` at ``zeta_l``."""
    root = np.sqrt(1.0 - (1.0 + zeta_l) ** -2)
    return root + (zeta - zeta_l) / ((1.0 + zeta_l) ** 3 * root)


def _rate_constraint(zeta, zeta_l, rate_req, link: LinkSettings):
    """Eq. ``constr4`` with the link's FBL formula."""
    factor = LOG2_E if link.fbl_formula == "correct" else 1.0
    coef = ndtri(1.0 - link.target_eps) / math.sqrt(link.blocklength) * factor
    return cp.log(1.0 + zeta) / math.log(2.0) - cp.multiply(coef, _vub(zeta, zeta_l)) >= rate_req


def _sca_product(zeta, delta_hat, zeta_l):
    """Right side of eq. ``constr7`` divided by ``delta^(l)``: the Lemma 2 bound of ``zeta delta``.

    With ``delta = delta_hat delta^(l)`` (a rescaling for the solver's sake, the constraint is
    unchanged) ``(1/2)(zeta_l/delta_l delta^2 + delta_l/zeta_l zeta^2) / delta_l
    = (1/2)(zeta_l delta_hat^2 + zeta^2 / zeta_l)``.
    """
    return 0.5 * (cp.multiply(zeta_l, cp.square(delta_hat)) + cp.multiply(1.0 / zeta_l, cp.square(zeta)))


def paper_ao(
    h: np.ndarray,
    bs: BaseStation,
    alpha0: np.ndarray,
    g_min: np.ndarray,
    eta: np.ndarray,
    n_p: float,
    pe: float,
    served: np.ndarray,
    eh_active: np.ndarray,
    rate_req: np.ndarray,
    link: LinkSettings,
    max_iterations: int,
    tolerance: float,
    start_received: np.ndarray,
):
    """Run Algorithm 2's AO loop; returns the optimiser's internal ``_AoResult``.

    ``start_received[k, b]`` (normalised ``h~_k^H W_b h~_k`` of a feasible start, b = K is V)
    gives the first SCA local points: ``delta^(0) = alpha (I + 1) + n_p`` and ``zeta^(0)``
    the SINR there.
    """
    from gcs_bs.beamforming.optimiser import _AoResult

    k, nt = h.shape
    ht = h * math.sqrt(bs.pmax_w / bs.noise_w)
    hmat = np.einsum("ki,kj->kij", ht, np.conj(ht))
    srv = np.flatnonzero(served)
    alpha = np.where(served, alpha0, 0.0)
    s0 = start_received[np.arange(k), np.arange(k)]
    i0 = start_received.sum(axis=1) - s0
    delta_l = alpha * (i0 + 1.0) + n_p
    zeta_l = np.maximum(np.where(served, alpha * s0 / delta_l, g_min), 1e-6)
    scale = float(np.sum(eta * np.sum(np.abs(ht) ** 2, axis=1)))
    objective, harvest, statuses = [], [], []
    solver_time = 0.0
    best = None
    reference = None
    for _ in range(max_iterations):
        # ---- p4: beams for fixed alpha --------------------------------------------------
        w_vars = [cp.Variable((nt, nt), hermitian=True) for _ in range(k + 1)]
        rec = [[cp.real(cp.trace(hmat[j] @ w_vars[b])) for b in range(k + 1)] for j in range(k)]
        p_r = [cp.sum(cp.hstack(rec[j])) + 1.0 for j in range(k)]
        cons = [wv >> 0 for wv in w_vars]
        cons.append(cp.sum(cp.hstack([cp.real(cp.trace(wv)) for wv in w_vars])) <= 1.0)
        cons += [eta[j] * (1.0 - alpha[j]) * p_r[j] >= pe for j in range(k) if eh_active[j]]
        if len(srv):
            zeta, delta = cp.Variable(len(srv)), cp.Variable(len(srv))
            cons.append(_rate_constraint(zeta, zeta_l[srv], rate_req[srv], link))
            for n, j in enumerate(srv):
                others = cp.sum(cp.hstack([rec[j][b] for b in range(k + 1) if b != j]))
                cons.append((alpha[j] * (others + 1.0) + n_p) / delta_l[j] <= delta[n])
                cons.append(alpha[j] * rec[j][j] / delta_l[j] >= _sca_product(zeta[n], delta[n], zeta_l[j]))
            for j in range(k):
                if not served[j]:
                    cons.append(w_vars[j] == 0)
        else:
            cons += [w_vars[j] == 0 for j in range(k)]
        obj = cp.sum(cp.hstack([eta[j] * (1.0 - alpha[j]) * p_r[j] for j in range(k)])) / scale
        prob = cp.Problem(cp.Maximize(obj), cons)
        t = time.perf_counter()
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            statuses.append("solver_error")
            break
        solver_time += time.perf_counter() - t
        statuses.append(f"p4:{prob.status}")
        if prob.status not in _OK:
            break
        wv = np.array([v.value for v in w_vars])
        recv = np.real(np.einsum("kij,bji->kb", hmat, wv))
        if len(srv):
            zeta_l = zeta_l.copy()
            delta_l = delta_l.copy()
            zeta_l[srv], delta_l[srv] = np.maximum(zeta.value, 1e-9), np.maximum(delta.value * delta_l[srv], 1e-12)
        own = recv[np.arange(k), np.arange(k)]
        p_rv = recv.sum(axis=1) + 1.0
        if reference is None:
            reference = float(np.sum(eta * (1.0 - alpha) * p_rv))
        # ---- p6: PS ratios for fixed beams ----------------------------------------------
        new_alpha = alpha.copy()
        if len(srv):
            a = cp.Variable(len(srv))
            zeta, delta = cp.Variable(len(srv)), cp.Variable(len(srv))
            cons = [
                a >= 0,
                a <= 1,
                _rate_constraint(zeta, zeta_l[srv], rate_req[srv], link),
                cp.multiply(a, (p_rv[srv] - own[srv]) / delta_l[srv]) + n_p / delta_l[srv] <= delta,
                cp.multiply(a, own[srv] / delta_l[srv]) >= _sca_product(zeta, delta, zeta_l[srv]),
            ]
            cons += [eta[j] * (1.0 - a[n]) * p_rv[j] >= pe for n, j in enumerate(srv) if eh_active[j]]
            prob6 = cp.Problem(cp.Maximize(cp.sum(cp.multiply(eta[srv] * p_rv[srv], 1.0 - a)) / scale), cons)
            t = time.perf_counter()
            try:
                prob6.solve(solver=cp.CLARABEL)
            except cp.SolverError:
                prob6 = None
            solver_time += time.perf_counter() - t
            statuses.append(f"p6:{prob6.status if prob6 is not None else 'solver_error'}")
            if prob6 is not None and prob6.status in _OK:
                new_alpha[srv] = np.clip(a.value, 0.0, 1.0)
                zeta_l[srv] = np.maximum(zeta.value, 1e-9)
                delta_l[srv] = np.maximum(delta.value * delta_l[srv], 1e-12)
        value = float(np.sum(eta * (1.0 - new_alpha) * p_rv))
        objective.append(value * bs.noise_w)
        harvest.append(value * bs.noise_w)
        best = (wv, new_alpha)
        converged = abs(value - reference) <= tolerance * abs(value)
        reference = value
        alpha = new_alpha
        if converged:
            break
    if best is None:
        return _AoResult(False, np.zeros(0), alpha0, 0, (), (), tuple(statuses), solver_time)
    wv, alpha = best
    wv = 0.5 * (wv + np.conj(np.transpose(wv, (0, 2, 1))))
    return _AoResult(
        True, bs.pmax_w * wv, alpha, len(objective), tuple(objective), tuple(harvest), tuple(statuses), solver_time
    )
