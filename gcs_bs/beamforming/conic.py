"""The fixed-alpha beamforming problem as a conic program, solved by Clarabel directly.

For fixed PS ratios the SINR constraint ``SINR_k >= g_min`` is linear in (W, V) (NOTES 5),
so the beamforming step is a linear SDP (``psd`` blocks: reduced real ``Y_k`` per UAS plus
``Y_V``) or, with MRT directions fixed, an LP in the beam powers (``mrt``). The problem is
built once per shape; each slot only rewrites the numbers (``DefaultSolver.update``).

``Y_V`` stays although V = 0 loses nothing at fixed alpha (power-splitting receivers need no
dedicated energy beam: move V into a served UAS's W_k and its interference becomes signal;
Shi, Liu, Xu, Zhang, IEEE TSP 2014) and dropping it makes the solve faster. Without
it the SDP optimum makes every SINR row exactly tight, so the closed-form split returns the
same alpha and a warm-started AO stops at once wherever it starts (``test_sweep_trends``
catches the harvest a strided warm sweep then loses). The interior-point solution with a V
block leaves the slack the AO climbs on.

Variables ``x`` stack the blocks (svec of each ``Y``, Clarabel's upper-triangle column-major
order with off-diagonals scaled by sqrt 2, so ``svec(M) . svec(Y) = tr(MY)``), then the
fairness epigraph variable ``tau`` if asked. Constraint rows (``A x + s = b``):

* SINR_k:  ``-a_k(Y_k) + g sum_{b != k} a_k(Y_b) <= -g (n + n_p / alpha_k)`` (scaled to b = -1),
* power:   ``sum_b tr(Y_b) <= 1``,
* EH_k:    ``-a_k(sum_b Y_b) <= n - pe / (eta (1 - alpha_k))``,
* fairness: ``ell_k tau - eta (1-alpha_k) a_k(sum_b Y_b) <= eta (1-alpha_k) n``,
* cones:   ``-svec(Y_b) in PSD`` (or ``-p_k <= 0``),

with ``a_k(Y) = c_k^T Y c_k``, each UAS row divided by ``|c_k|^2`` for conditioning. An
inactive row (unserved UAS, unreachable EH floor) is zeroed with ``b = 1``.

Clarabel's set-up, update and solve run under :func:`~gcs_bs.solver_guard.solver_call`:
an exception or panic there (``Eigval error`` on some 20-UAS slots) is a
:class:`~gcs_bs.solver_guard.SolverFailure`, and the solver object is rebuilt next time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Literal

import clarabel
import numpy as np
import scipy.sparse as sp

from gcs_bs.beamforming.decision import BeamformingError
from gcs_bs.beamforming.problem import SlotProblem
from gcs_bs.solver_guard import FaultInjector, solver_call

__all__ = ["BeamConic", "BlockKind", "ConicResult", "smat", "svec", "svec_index"]

BlockKind = Literal["psd", "mrt"]


def svec_index(r: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each svec entry (upper triangle, column-major)."""
    rows, cols = [], []
    for j in range(r):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    return np.array(rows), np.array(cols)


def svec(mats: np.ndarray) -> np.ndarray:
    """svec of symmetric matrices ``(..., r, r)`` -> ``(..., r(r+1)/2)``."""
    r = mats.shape[-1]
    i, j = svec_index(r)
    weight = np.where(i == j, 1.0, math.sqrt(2.0))
    return mats[..., i, j] * weight


def smat(vecs: np.ndarray, r: int, index: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Inverse of :func:`svec` (``index``: :func:`svec_index` of ``r``, if the caller keeps it)."""
    i, j = svec_index(r) if index is None else index
    v = vecs / np.where(i == j, 1.0, math.sqrt(2.0))  # undoes svec's weights exactly where it can
    out = np.zeros(vecs.shape[:-1] + (r, r))
    out[..., i, j] = v
    out[..., j, i] = v
    return out


@dataclass(frozen=True, eq=False)
class ConicResult:
    """Solution of one fixed-alpha beamforming problem in reduced normalised units."""

    ok: bool
    status: str
    y: np.ndarray  # (n_blocks, r, r) for psd, (K, 1, 1) powers for mrt
    received: np.ndarray  # (K, n_blocks): a_k(Y_b), normalised SNR units
    tau: float
    solve_time_s: float
    wall_time_s: float
    #: Multipliers in harvest units (normalised, objective ``sum_k eta_k (1 - alpha_k) a_k(S)``),
    #: NaN where the solver gives none: ``lam[k]`` of the SINR row
    #: ``(1 + 1/g_k) a_k(W_k) - a_k(S) >= 1 + n_p / alpha_k`` and ``nu[k]`` of the EH row
    #: ``a_k(S) + 1 >= pe / (eta_k (1 - alpha_k))`` (0 where inactive). The split's sensitivities
    #: follow from them (:func:`gcs_bs.beamforming.alpha_search.harvest_gradient`).
    lam: np.ndarray | None = None
    nu: np.ndarray | None = None


class BeamConic:
    """A Clarabel problem for one shape ``(kind, K, r, fairness)``, updated in place per slot."""

    def __init__(
        self, kind: BlockKind, n_uas: int, r: int, fairness: bool, faults: FaultInjector | None = None
    ) -> None:
        self.kind, self.k, self.r, self.fairness = kind, n_uas, r, fairness
        self.faults = faults  # the test-only fault injection (guard module), or None
        self.n_blocks = n_uas + 1 if kind == "psd" else n_uas
        self.m = r * (r + 1) // 2 if kind == "psd" else 1
        self.n = self.n_blocks * self.m + (1 if fairness else 0)
        self.n_top = 2 * n_uas + 1 + (n_uas if fairness else 0)
        self.n_cone = self.n_blocks * self.m
        diag = svec(np.eye(r)) if kind == "psd" else np.ones(1)
        self._si, self._sj = svec_index(r)
        self._sw = np.where(self._si == self._sj, 1.0, math.sqrt(2.0))
        self._trace = np.tile(diag, self.n_blocks)
        # CSC pattern: each column holds every top row (dense) and its own cone row.
        n_rows = self.n_top + self.n_cone
        col_rows = []
        for col in range(self.n):
            rows = list(range(self.n_top))
            if col < self.n_cone:
                rows.append(self.n_top + col)
            col_rows.append(rows)
        self._indptr = np.cumsum([0] + [len(rr) for rr in col_rows])
        self._indices = np.concatenate([np.array(rr) for rr in col_rows])
        self._shape = (n_rows, self.n)
        self._cones = [clarabel.NonnegativeConeT(self.n_top)]
        if kind == "psd":
            self._cones += [clarabel.PSDTriangleConeT(r) for _ in range(self.n_blocks)]
        else:
            self._cones += [clarabel.NonnegativeConeT(self.n_cone)]
        self._p = sp.csc_matrix((self.n, self.n))
        self._solver: clarabel.DefaultSolver | None = None
        #: a real-time slot's deadline (``SlotClock.past_deadline``), asked at every Clarabel
        #: iteration: True ends the solve (status CallbackTerminated, not ok); None: never.
        #: ``hold`` (``SlotClock.held``): while Clarabel runs, the slot's timer signal
        #: (``budget.preempting``) only marks the deadline, raised once the solve returned, so
        #: its handler never raises inside the callback (called from Rust)
        self.stop: Callable[[], bool] | None = None
        self.hold: Callable[[], AbstractContextManager[None]] | None = None
        self._stop_set = False
        # The CSC values (pattern order: per cone column its top rows then its cone row, then
        # the columns without a cone row) and b, kept between slots: the constant entries
        # (power row, cone rows) are written once, each solve rewrites the others in place.
        self._data = np.zeros(self._indices.shape[0])
        n_col = self.n_top + 1
        self._cols = self._data[: self.n_cone * n_col].reshape(self.n_blocks, self.m, n_col)  # a view
        self._cols[:, :, n_uas] = self._trace.reshape(self.n_blocks, self.m)
        self._cols[:, :, self.n_top] = -1.0
        self._tau = self._data[self.n_cone * n_col :]  # the tau column's top rows (fairness), a view
        self._b = np.zeros(n_rows)
        self._b[n_uas] = 1.0
        #: the last :meth:`_write`'s row scales: the objective's, the SINR and EH rows'
        self._scales: tuple[float, np.ndarray, np.ndarray] = (1.0, np.ones(n_uas), np.ones(n_uas))

    def _functionals(self, c: np.ndarray, directions: np.ndarray | None) -> np.ndarray:
        """``F[k, b, :]``: coefficients of ``a_k(Y_b)`` on block b's variables."""
        if self.kind == "psd":
            f = c[:, self._si] * c[:, self._sj] * self._sw  # svec(c_k c_k^T), (K, m)
            return np.broadcast_to(f[:, None, :], (self.k, self.n_blocks, self.m))
        if directions is None:
            raise BeamformingError("the mrt problem needs the beam directions")
        proj = (c @ directions.T) ** 2  # (K users, K beams)
        return proj[:, :, None]

    def solve(self, problem: SlotProblem, alpha: np.ndarray, directions: np.ndarray | None = None) -> ConicResult:
        """Solve ``problem`` (normalised units: sigma_k^2 = 1) for fixed ``alpha``;
        ``directions``: the unit MRT beam directions ``(K, r)`` of an ``mrt`` problem."""
        t0 = time.perf_counter()
        c = problem.red.c
        f = self._functionals(c, directions)  # (K, nb, m)
        q, t_scale = self._write(problem, np.asarray(alpha), f)
        solver, self._solver = self._solver, None  # kept only once this solve returned normally
        with solver_call("clarabel", self.faults):
            if solver is None:
                settings = clarabel.DefaultSettings()
                settings.verbose = False
                settings.presolve_enable = False
                settings.input_sparse_dropzeros = False
                a_mat = sp.csc_matrix((self._data.copy(), self._indices, self._indptr), shape=self._shape)
                solver = clarabel.DefaultSolver(self._p, q, a_mat, self._b.copy(), self._cones, settings)
                self._stop_set = False
            else:
                solver.update(q=q, A=self._data, b=self._b)  # same pattern: the values only
            self._set_stop(solver)
            if self.hold is None:
                sol = solver.solve()
            else:  # the slot's deadline signal waits until Clarabel returns (its callback stops it)
                with self.hold():
                    sol = solver.solve()
        self._solver = solver
        t_end = time.perf_counter()
        return self._result(sol, f, t_scale, float(sol.solve_time), t_end - t0)

    def _set_stop(self, solver: clarabel.DefaultSolver) -> None:
        """Install :attr:`stop` as Clarabel's termination callback (or remove a previous one)."""
        stop = self.stop
        if stop is None:
            if self._stop_set:
                solver.unset_termination_callback()
                self._stop_set = False
            return

        def callback(_info: object) -> bool:
            return stop()

        solver.set_termination_callback(callback)
        self._stop_set = True

    def _write(self, problem: SlotProblem, alpha: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, float]:
        """Rewrite the constraint values and ``b`` in place for this slot; returns the cost ``q``
        and the fairness epigraph's scale (0 without fairness)."""
        k = self.k
        noise = 1.0  # normalised units
        served = np.asarray(problem.served, dtype=bool)
        eh_active = np.asarray(problem.eh_active, dtype=bool)
        eta, c = problem.eta, problem.red.c
        ft = f.transpose(1, 2, 0)  # (nb, m, K): the layout of the CSC values
        norm2 = np.maximum(np.sum(c**2, axis=1), 1e-300)
        cols, b_top = self._cols, self._b
        owner = np.arange(k)
        # SINR rows scaled so that b = -1 (solver tolerances then act relative to the target);
        # the target carries a 1e-7 relative margin against that tolerance.
        g_eff = problem.g_min * (1.0 + 1e-7)
        one_minus = 1.0 - alpha
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(served, g_eff * (noise + problem.n_p / alpha), 1.0)
            b_eh = noise - problem.pe * (1.0 + 1e-7) / (eta * one_minus)
        sinr = cols[:, :, :k]
        np.multiply(g_eff / need, ft, out=sinr)
        sinr[owner, :, owner] = -f[owner, owner] / need[:, None]
        sinr[:, :, ~served] = 0.0
        b_top[:k] = np.where(served, -1.0, 1.0)
        # A split of 1 gives b_eh = -inf: the scaled row's limit is 0 <= -1 (no harvest can meet
        # the floor: infeasible, as it is), written without forming inf x 0.
        b_eh = np.where(eh_active, b_eh, 0.0)
        eh_scale = np.where(eh_active, 1.0 / np.maximum(np.abs(b_eh), 1.0), 0.0)
        np.negative(ft * eh_scale, out=cols[:, :, k + 1 : 2 * k + 1])
        b_eh_scaled = np.where(np.isinf(b_eh), np.sign(b_eh), np.nan_to_num(b_eh) * eh_scale)
        b_top[k + 1 : 2 * k + 1] = np.where(eh_active, b_eh_scaled, 1.0)
        q = np.zeros(self.n)
        weights = eta * one_minus  # harvest per unit received power
        z_scale = float(np.sum(weights * norm2))
        with np.errstate(divide="ignore", invalid="ignore"):
            self._scales = (z_scale, np.where(served, 1.0 / (noise + problem.n_p / alpha), 0.0), eh_scale)
        if not self.fairness:
            obj = np.einsum("k,kbm->bm", weights, f) / z_scale
            q[: self.n_cone] = -obj.reshape(-1)
            return q, 0.0
        ell = problem.ell / np.mean(problem.ell)
        # tau is min_k P^e_k / ell_k in units of t_scale (normalised SNR units).
        t_scale = float(np.mean(weights * norm2))
        np.negative(ft / norm2, out=cols[:, :, 2 * k + 1 : 3 * k + 1])
        self._tau[2 * k + 1 : 3 * k + 1] = ell * t_scale / (weights * norm2)
        b_top[2 * k + 1 : 3 * k + 1] = noise / norm2
        q[self.n_cone] = -1.0
        return q, t_scale

    def _result(self, sol: Any, f: np.ndarray, t_scale: float, solve_s: float, wall_s: float) -> ConicResult:
        """The blocks ``Y`` and received powers of Clarabel's solution."""
        nb, m = self.n_blocks, self.m
        status = str(sol.status)
        ok = status in ("Solved", "AlmostSolved")
        x = np.asarray(sol.x)
        if self.kind == "psd":
            y = smat(x[: self.n_cone].reshape(nb, m), self.r, (self._si, self._sj))
        else:
            y = np.maximum(x[: self.n_cone], 0.0).reshape(nb, 1, 1)
        received = np.einsum("kbm,bm->kb", f, x[: self.n_cone].reshape(nb, m)) if ok else np.zeros((self.k, nb))
        tau = float(x[self.n_cone] * t_scale) if self.fairness and ok else 0.0
        lam = nu = None
        if ok and not self.fairness:  # Clarabel's z: the objective's sensitivity to each row's b
            z_scale, sinr_scale, eh_scale = self._scales
            z = np.asarray(sol.z)
            lam = z_scale * z[: self.k] * sinr_scale
            nu = z_scale * z[self.k + 1 : 2 * self.k + 1] * eh_scale
        return ConicResult(
            ok=ok,
            status=status,
            y=y,
            received=received,
            tau=tau,
            solve_time_s=solve_s,
            wall_time_s=wall_s,
            lam=lam,
            nu=nu,
        )
