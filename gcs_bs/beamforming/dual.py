"""The fixed-alpha beam SDP solved through its (K+1)-variable Lagrange dual (NOTES 8, issue 17).

The problem :class:`~gcs_bs.beamforming.conic.BeamConic` solves (``psd``, no fairness), in its
reduced normalised units (``c_k`` the reduced channels, ``S = sum_b Y_b``, ``tr S <= 1``):

    maximise sum_k w_k c_k^T S c_k,   w_k = eta_k (1 - alpha_k)
    s.t. a_k c_k^T Y_k c_k - c_k^T S c_k >= b_k   (served k; a_k = 1 + 1/g_k, b_k = 1 + n_p/alpha_k)
         c_k^T S c_k >= e_k                       (EH floor k; e_k = pe / (eta_k (1 - alpha_k)) - 1)
         tr S <= 1,  Y_1..Y_K, Y_V PSD,

with the same 1e-7 margins on ``g`` and ``pe`` as the conic rows. Its dual in ``x = (mu, lambda_S,
nu_E) > 0`` is: minimise ``d(x) = mu - lambda.b - nu.e`` s.t.
``B = mu I + sum_k (lambda_k - nu_k - w_k) c_k c_k^T`` PSD (once for Y_V and once per unserved
block) and ``B_k = B - a_k lambda_k c_k c_k^T`` PSD (served k). Every ``B_k`` is a rank-one
change of ``B``: ``log det B_k = log det B + log s_k`` with ``s_k = 1 - a_k lambda_k c_k^T B^-1 c_k``,
so one Cholesky of ``B`` gives the barrier, its gradient and its Hessian (O(r^3 + K r^2 + K^3)).

A barrier path-following method (damped Newton) minimises ``t d(x) - log-barrier``. Its
stationarity conditions are exactly primal feasibility with slacks ``1/(t x_i)``, the primal
point being ``Y_k = B_k^-1 / t`` and ``Y_V = B^-1 / t``: the same central path an interior-point
SDP solver follows (invariant to how rows are scaled), so the recovered point has the V block
the AO climbs on (DEVELOPERS.md). It is returned rank one: by Sherman-Morrison
``B_k^-1 = B^-1 + s'_k u_k u_k^T`` with ``u_k = B^-1 c_k``, and the exact construction of NOTES 5
keeps the beam ``w_k`` along ``u_k`` (along ``B^-1 h_k``) with every row value unchanged and puts
the PSD remainder ``(B^-1 - u_k u_k^T / q_k) / t`` into V. The powers come from the dual
directly (no ill-conditioned SINR system, NOTES 8).

Convergence. The barrier is self-concordant (log det and log terms), so each damped Newton
step lowers it by at least a constant (~0.09) and a centring costs O(distance in barrier value
to the centre) steps, a few per increase of t along the path once centred. The cold start
(``dual_barrier._cold_start``: mu above the harvest spectrum, lambda at a damped uplink fixed
point) puts the first centre within reach for well-conditioned slots; near the SINR
feasibility edge that distance is large (the centre at a small t lies far along a curved
valley where the multipliers of UAS on nearly collinear channels must grow together: 280 of
332 steps measured at K=32), so after ``budget`` cold steps the primal-dual method of
``dual_pd`` takes over (its iteration count does not depend on that distance) and returns a
near-optimal dual point, from which the barrier's centring at the matching t is short and
ends on the central path, where the primal below is exact. A warm start that does not centre
within 25 steps restarts cold. Whatever fails is reported as ``failed`` (with ``inf``
gap/residual, never nan) and the caller falls back to Clarabel.

Every solve is certified on the returned primal, recomputed from scratch: relative gap
``(d - p) / max(|d|, |p|) <= 1e-6`` and every row's violation <= 1e-9 relative. A dual-feasible
``x`` with ``d(x) < 0`` proves the primal infeasible (weak duality: its optimum is >= 0).

Speed. The Newton loop, the path following, the starting points and the recovery are compiled
(``dual_kernels``, numba): at K=3/Nt=6 the same steps written with numpy spent ~0.1 ms each
on per-call overhead (a warm solve 2.1 ms, compiled 0.16 ms); this module keeps the policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs_bs.beamforming import dual_kernels as kernels
from gcs_bs.beamforming.decision import BeamformingError
from gcs_bs.beamforming.dual_barrier import DualData, _cold_start, _Dual, _Eval, _feasible, _synchronised_t, dual_data
from gcs_bs.beamforming.dual_pd import primal_dual_points

__all__ = ["DualCertificate", "DualData", "DualSolution", "DualStart", "dual_data", "solve_dual", "warm_up"]

#: Certificate thresholds (issue 17): relative duality gap and relative row violation.
GAP_TOL = 1e-6
RESIDUAL_TOL = 1e-9
#: The gap the path is followed to (the certificate then holds with two orders to spare).
_GAP_TARGET = 3e-7
_T_FACTOR = 10.0
# the warm start: the path's point at this relative gap (measured in the K=16 AO: from 1e-3 or
# 1e-4 a third of the warm starts fail and restart cold, from 3e-2 more steps)
_WARM_GAP = 1e-2
_FINAL_DECREMENT = 1e-3
#: the primal-dual method's handovers to the barrier path (relative gaps), tried in turn: the
#: polish from one of them either ends within a few Newton steps or stalls (module docstring)
_PD_GAPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
_MAX_PD = (
    120  # (measured at K=32 cold with EH floors: 58-61 iterations to 1e-7; 86-110 before dual_pd's step fraction 0.9)
)
_MAX_POLISH = 20  # Newton steps of one polish attempt (measured at K=32: 3-16 when it succeeds)
#: the cold start's first centring gets this many Newton steps before the primal-dual method
#: takes over (measured: K <= 16 centres in 7-12, K=32 near its SINR edge needs 250-330)
_MAX_FIRST_CENTRE = 40
# a warm start that needs more Newton steps restarts cold (measured: 40 instead of 25 takes the
# default flight from 30402 to 26634 Newton steps and the K=32 flight's warm solves from 69-71 to
# 27 steps when they were failing at 25; the K=16 AO unchanged)
_MAX_WARM = 40
_MAX_NEWTON = 120  # then the primal-dual method (dual_pd) from the cold start
#: above this many served UAS a warm start the barrier does not centre goes to the
#: primal-dual method from the warm point before the cold start (measured at K=32: 16-60
#: iterations and steps, 20-100 ms, against 120-290 ms cold; at K <= 16 the barrier's cold
#: centring is short, and the default flight's decisions stay those of the barrier)
_WARM_PD_MIN = 16


@dataclass(frozen=True, eq=False)
class DualStart:
    """A warm start: the previous solve's dual point and the barrier parameter it ended at."""

    x: np.ndarray
    t: float


@dataclass(frozen=True)
class DualCertificate:
    """What one dual solve proves. ``status``: ``optimal`` (gap and residual within the
    thresholds), ``infeasible`` (a dual-feasible point with negative objective) or ``failed``."""

    status: str
    gap_rel: float
    residual_rel: float
    dual_objective: float
    primal_objective: float
    mu: float
    lam: tuple[float, ...]  # per UAS (0 unserved)
    nu: tuple[float, ...]  # per UAS (0 without an EH floor)
    newton_steps: int

    @property
    def ok(self) -> bool:
        return self.status == "optimal"


@dataclass(frozen=True, eq=False)
class DualSolution:
    """A solve's primal blocks ``y`` ((K+1, r, r): rank-one beams, then V), the received powers
    ``received[k, b] = c_k^T y_b c_k``, its certificate and the point to warm-start from."""

    y: np.ndarray
    received: np.ndarray
    certificate: DualCertificate
    start: DualStart | None


@dataclass(eq=False)
class _Path:
    """A path-following run: the iterate, its barrier parameter and evaluation, Newton steps
    (``steps`` counts Hessian factorisations), and the centred point kept for warm starts."""

    dual: _Dual
    x: np.ndarray
    t: float
    ev: _Eval
    steps: int = 0
    status: str = "running"  # running | infeasible | failed
    chol: np.ndarray | None = None  # the Hessian factor at x (after a centring that succeeded)
    mid: tuple[np.ndarray, float] | None = None
    max_steps: int = _MAX_NEWTON

    def dual_value(self) -> float:
        return float(self.dual.cost @ self.x)

    def t_final(self) -> float:
        return 1.01 * self.dual.degree / (_GAP_TARGET * max(abs(self.dual_value()), 1e-300))

    def center(self, tol: float) -> bool:
        """Damped Newton at ``t`` until the squared decrement is below ``tol`` (False: stopped;
        the compiled loop: ``dual_kernels.center``, with its line search and step doubling)."""
        status, x, f, chol, s, hchol, steps = kernels.center(
            self.dual.prob, self.x, self.t, self.ev.f, self.ev.chol, self.ev.s, tol, self.steps, self.max_steps
        )
        self.x, self.ev, self.steps = x, _Eval(f, chol, s), steps
        if status == kernels.CENTRED:
            self.chol = hchol
            return True
        self.status = "infeasible" if status == kernels.INFEASIBLE else "failed"
        return False

    def advance(self, t_new: float) -> bool:
        """Move to ``t_new`` with the path's tangent in 1/t as predictor (x(t) ~ x* + a/t),
        kept only where it lowers the barrier at ``t_new``."""
        if self.chol is None:
            self.status = "failed"
            return False
        ok, x, f, chol, s = kernels.advance(self.dual.prob, self.x, self.t, float(t_new), self.chol)
        self.t, self.chol = float(t_new), None
        if not ok:
            self.status = "failed"
            return False
        self.x, self.ev = x, _Eval(f, chol, s)
        return True


def _follow(
    dual: _Dual, x: np.ndarray, t: float, max_steps: int = _MAX_NEWTON, first: int | None = None
) -> _Path | None:
    """Center at ``t`` and follow the path to the target gap; None if ``x`` is not feasible.
    The step in t grows while the corrector needs at most two Newton steps, shrinks past four
    (the loop is compiled: ``dual_kernels.follow``). ``first``: at most this many Newton
    steps for the first centring (a stall there is the curved valley of the module
    docstring: the primal-dual method is cheaper from there)."""
    status, x, t, f, chol, s, hchol, steps, mid_x, mid_t = kernels.follow(
        dual.prob, dual.degree, np.ascontiguousarray(x, dtype=float), float(t), max_steps,
        max_steps if first is None else first,
        _T_FACTOR, _WARM_GAP, _GAP_TARGET, _FINAL_DECREMENT,
    )  # fmt: skip
    if status == kernels.OUTSIDE:
        return None
    path = _Path(dual, x, t, _Eval(f, chol, s), steps=steps, max_steps=max_steps)
    path.mid = (mid_x, mid_t) if mid_t > 0 else None
    if status == kernels.CENTRED:
        path.chol = hchol
    else:
        path.status = "infeasible" if status == kernels.INFEASIBLE else "failed"
    return path


def solve_dual(
    data: DualData,
    start: DualStart | None = None,
    budget: int = _MAX_NEWTON,
    proved_infeasible: Callable[[], bool] | None = None,
) -> DualSolution:
    """Follow the dual's central path to the target gap, recover and certify the primal
    (warm from ``start``: the previous solve's centred point at a moderate gap, when it is
    feasible here; the path from there on costs a few Newton steps). From the cold start the
    barrier path gets ``budget`` Newton steps; if it stalls (near the feasibility edge), the
    primal-dual method (``dual_pd``, at most ``budget`` iterations) takes over from the cold
    start and hands its point back to the barrier path for the certified polish.
    ``proved_infeasible``: a cheaper infeasibility proof the caller holds (the SINR rows'
    minimum-power test), asked before the first primal-dual run; True ends the solve as
    ``failed`` (the caller logs its own proof). Measured at K=32: the PD method proves the
    splits that are infeasible by the SINR rows alone in 55-95 iterations (100-290 ms), the
    minimum-power test in 5-10 ms."""
    dual = _Dual(data)
    asked = False

    def infeasible() -> bool:
        nonlocal asked
        if proved_infeasible is None or asked:
            return False
        asked = True
        return proved_infeasible()

    path = None
    steps = 0
    if start is not None and start.x.shape == (dual.n,) and np.all(start.x > 0):
        x = _feasible(dual, start.x)
        t = None if x is None else _synchronised_t(dual, x)
        if t is None and x is not None and dual.s_idx.size > _WARM_PD_MIN:
            t = start.t  # (no synchronised t: measured at K=32, the start's own t centres in 20-26 steps)
        if x is not None and t is not None:
            t = max(t, start.t)  # measured: the later of the two needs the fewest steps
            path = _follow(dual, x, t, _MAX_WARM)
            if path is not None and path.status == "failed":
                steps, path = path.steps, None
                if dual.s_idx.size > _WARM_PD_MIN:
                    if infeasible():
                        return _failed(dual, x, steps)
                    path, pd_steps = _primal_dual(dual, x, budget)
                    steps += pd_steps
                    if path is not None:
                        path.steps = 0
    if path is None:
        x = _feasible(dual, _cold_start(dual))
        if x is None:
            return _failed(dual, _cold_start(dual), steps)
        t = _synchronised_t(dual, x) or dual.degree / max(abs(float(dual.cost @ x)), 1e-300)
        path = _follow(dual, x, t, budget, _MAX_FIRST_CENTRE)
        if path is None or path.status == "failed":  # the barrier cannot follow the path
            steps += 0 if path is None else path.steps
            if infeasible():
                return _failed(dual, x, steps)
            path, pd_steps = _primal_dual(dual, x, budget)
            steps += pd_steps
            if path is None:
                return _failed(dual, x, steps)
            path.steps = 0
    path.steps += steps
    if path.status == "infeasible":
        return _infeasible(dual, path.x, path.steps)
    if path.status == "failed":
        return _failed(dual, path.x, path.steps)
    sol = _recover(dual, path, path.steps)
    for _ in range(2):  # not certified: further along the path, centred tighter, and again
        if sol.certificate.ok or path.status != "running":
            break
        path.chol, path.max_steps = None, path.steps + 20
        path.ev = dual.evaluate(path.x, path.t * 10.0) or path.ev
        path.t *= 10.0
        if not path.center(1e-8):
            break
        sol = _recover(dual, path, path.steps)
    return sol


def _primal_dual(dual: _Dual, x0: np.ndarray, budget: int) -> tuple[_Path | None, int]:
    """The primal-dual method (``dual_pd``) from ``x0`` to a moderate gap, then the barrier
    path from its point (near the optimum the barrier's centring is quick, and its central
    primal is what :func:`_recover` builds and certifies). The polish either ends within a
    few Newton steps or stalls, erratically in the handover gap and its t (the point's
    synchronised t or the final one), so each handover of :data:`_PD_GAPS` tries both, with
    :data:`_MAX_POLISH` steps each, until one certifies. Returns the path (None: nothing
    certified) and the Newton steps taken (the method's iterations and the paths')."""
    steps, iterations = 0, 0
    for res in primal_dual_points(dual, x0, _PD_GAPS, min(budget, _MAX_PD)):
        iterations = res.iterations
        ev = dual.evaluate(res.x, 1.0) if res.status != "failed" else None
        if ev is None:
            break
        if res.status == "infeasible":
            return _Path(dual, res.x, 1.0, ev, status="infeasible"), iterations + steps
        t_sync = _synchronised_t(dual, res.x) or 1.0 / res.mu
        t_end = 1.01 * dual.degree / (_GAP_TARGET * max(abs(float(dual.cost @ res.x)), 1e-300))
        for t in (t_sync, t_end):
            path = _follow(dual, res.x, t, _MAX_POLISH)
            steps += 0 if path is None else path.steps
            if path is not None and path.status == "infeasible":
                return path, iterations + steps
            if path is not None and path.status == "running" and _recover(dual, path, 0).certificate.ok:
                return path, iterations + steps
    return None, iterations + steps


def _lam_nu(dual: _Dual, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    mu, lam, nu = dual.split(x)
    lam_k, nu_k = np.zeros(dual.k), np.zeros(dual.k)
    lam_k[dual.s_idx] = lam
    nu_k[dual.e_idx] = nu
    return mu, lam_k, nu_k


def _certificate(
    dual: _Dual, x: np.ndarray, status: str, gap: float, resid: float, d_val: float, p_val: float, steps: int
) -> DualCertificate:
    mu, lam_k, nu_k = _lam_nu(dual, x)
    return DualCertificate(status, gap, resid, d_val, p_val, mu, tuple(lam_k.tolist()), tuple(nu_k.tolist()), steps)


def _empty(dual: _Dual) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((dual.k + 1, dual.r, dual.r)), np.zeros((dual.k, dual.k + 1))


def _finite_or_inf(v: float) -> float:
    return v if math.isfinite(v) else math.inf


def _failed(dual: _Dual, x: np.ndarray, steps: int) -> DualSolution:
    """No primal point: gap and residual are ``inf`` (never nan: a certificate that fails says
    so with numbers that compare as failing), the dual objective that of ``x``."""
    y, rec = _empty(dual)
    d_val = _finite_or_inf(float(dual.cost @ x))
    return DualSolution(y, rec, _certificate(dual, x, "failed", math.inf, math.inf, d_val, -math.inf, steps), None)


def _infeasible(dual: _Dual, x: np.ndarray, steps: int) -> DualSolution:
    """The proof is ``x`` (dual feasible, ``d(x) < 0``); no primal point: gap and residual
    ``inf``, the primal objective ``-inf`` (the supremum over an empty set)."""
    y, rec = _empty(dual)
    d_val = float(dual.cost @ x)
    cert = _certificate(dual, x, "infeasible", math.inf, math.inf, d_val, -math.inf, steps)
    return DualSolution(y, rec, cert, None)


def _recover(dual: _Dual, path: _Path, steps: int) -> DualSolution:
    """The central primal in rank-one form, and its certificate recomputed from the blocks
    (``dual_kernels.recover``: the beams along ``B^-1 h_k``, V the PSD remainder, the powers
    re-solved from the SINR rows at the central slacks, then every row checked)."""
    data, x, t = dual.data, path.x, path.t
    y, received, gap, resid, p_val, d_val, finite = kernels.recover(
        dual.prob, data.a, data.b, data.e, dual.e_idx, x, t, path.ev.chol, path.ev.s
    )
    gap, resid = _finite_or_inf(float(gap)), _finite_or_inf(float(resid))  # nan rows fail as inf
    if not math.isfinite(p_val):
        gap = math.inf
    ok = abs(gap) <= GAP_TOL and resid <= RESIDUAL_TOL and bool(finite)
    cert = _certificate(dual, x, "optimal" if ok else "failed", gap, resid, float(d_val), float(p_val), steps)
    mid = path.mid if path.mid is not None else (x.copy(), t)
    return DualSolution(y, received, cert, DualStart(mid[0], mid[1]) if ok else None)


def warm_up() -> None:
    """Compile (or load from numba's cache) the solver's kernels on a two-UAS problem, so that
    a process's first real solve costs what the later ones do (a real-time loop calls this
    before its first slot; measured: ~20 s of compilation once per installation, then ~0.5 s
    a process to load)."""
    c = np.array([[10.0, 2.0], [1.0, 9.0]])  # well inside the feasible set: certified
    one, served = np.ones(2), np.array([True, True])
    kernels.problem_rows(served, served, 0.5 * one, 0.5 * one, one, 0.5, 0.1)  # dual_data's
    data = DualData(c, 0.5 * one, 3.0 * one, 1.5 * one, 0.1 * one, served, served)
    sol = solve_dual(data)
    if not sol.certificate.ok:  # the tiny problem is certified by construction: a broken build
        raise BeamformingError(f"the dual solver's warm-up problem is not certified: {sol.certificate}")
    dual = _Dual(data)
    x = sol.start.x if sol.start is not None else _cold_start(dual)
    ev = dual.evaluate(x, 1.0)
    if ev is not None:
        path = _Path(dual, x, 1.0, ev)
        if path.center(0.5):
            path.advance(10.0)
        dual.newton(x, 1.0, ev)
        dual.factors(ev)
