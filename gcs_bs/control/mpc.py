"""The augmented-state MPC of Section V-A, solved with OSQP called directly.

One :class:`MpcController` per UAS: the OSQP solver is set up at the first step with a
fixed sparsity pattern (dense upper-triangular Hessian, fixed constraint rows) and updated
every slot (``q, l, u, Px, Ax``), warm-started from the previous solution shifted by one.

Choices (documented, see also :mod:`gcs_bs.control.prediction`):

* Linearisation point: by default the reference at EACH horizon step (time-varying
  prediction, ``A_j`` at ``(x_ref[n+j], u_ref[n+j])``), which predicts turns correctly;
  ``time_varying=False`` gives the paper's single ``A_k`` per slot (at ``n``).
* ``u~ = u - u_ref``; the memory ``u~_prev = u_prev - u_ref[n]``, so ``Delta u~_0`` is the
  applied increment. Bounds are on the APPLIED increments and inputs:
  ``du_min <= u_j - u_{j-1} <= du_max`` and ``u_min <= u_ref[n+j] + u~_j <= u_max``, the
  latter through a cumulative-sum matrix; both boxes thus move with ``u_ref``.
* Keep-out rows (:mod:`gcs_bs.control.keep_out`) on the exact ground-frame positions,
  tightened by a wind/model tube and looking past the horizon, with one slack per NFZ and
  an L1 penalty, so the QP is feasible whenever ``0`` lies in the increment box. When even
  the least-violating plan would enter an NFZ itself, that plan is not flown: the command
  brakes and turns away from the nearest zone (status ``fallback (keep-out infeasible)``).
* A reference the vehicle cannot follow is not chased: a time-warp governor holds the
  reference clock and tracks with the exact ground-frame model while the error is large
  (:meth:`MpcController._reference_slot`).
* A failed solve (OSQP not solved, or an exception inside OSQP, caught by
  :func:`gcs_bs.solver_guard.solver_call`) never stops the station: away from the zones the
  step applies the previous plan shifted by one slot (its next increment, inside the box; none
  on the first slot: the input is held), near one it brakes and turns away as above; status
  ``fallback (...)``, which the station counts. ``MpcOptions.inject_failure_every`` (tests
  only) fails every N-th step's solve on purpose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike

from gcs_bs.control.base import Command, ControlError, InputLimits, check_estimate, state_error, wrap_pi
from gcs_bs.control.horizon import GroundFrameModels, HorizonModel, HorizonModels
from gcs_bs.control.keep_out import KeepOutZones, double_integrator_matrix
from gcs_bs.control.linearise import ReferenceRates
from gcs_bs.control.prediction import cumulative_sum_matrix, stacked_weights
from gcs_bs.planner.reference import Reference
from gcs_bs.solver_guard import FaultInjector, SolverFailure, solver_call
from protocol.scenario import Scenario

__all__ = ["MpcController", "MpcOptions", "SlotQp"]


@dataclass(frozen=True)
class MpcOptions:
    """Solver and formulation options of the MPC (the weights and bounds come from the scenario)."""

    horizon: int = 10
    keep_out: bool = True
    time_varying: bool = True
    slack_penalty: float = 1.0e3
    #: a small quadratic slack weight on top of the L1 penalty: the exact-penalty property
    #: is kept (the L1 term dominates for violations below penalty / weight = 1000 m) and the
    #: QP becomes strongly convex in the slacks, which ADMM needs to converge quickly
    slack_quadratic: float = 1.0
    max_keep_out_zones: int = 2
    #: keep-out rows also this many slots past the horizon, with the plan's last input held
    #: (a backup manoeuvre): the rows then look 2 s ahead at Nc = 10, about the time needed to
    #: turn away from a zone at cruise speed under the increment box, where 1 s sees a zone
    #: only when braking no longer suffices (keep_out module)
    keep_out_extra_steps: int = 10
    #: OSQP's rho adaptation interval in iterations. 0 (OSQP's default) adapts on a share of
    #: the setup *time*, which makes the iterates depend on machine load (closed loops then
    #: agree only to ~1e-8); a fixed interval keeps lockstep runs bit-for-bit reproducible,
    #: as the SITL promises. 25 is at least as fast as the time-based default along the
    #: default flight (``lawn-swipt bench mpc`` measures it)
    adaptive_rho_interval: int = 25
    #: 1e-8, not 1e-7: when a shared keep-out slack is active, OSQP's polish can fail (the
    #: active set is degenerate) and 1e-7 then leaves ~2e-5 in the plan; 1e-8 keeps it ~1e-6
    #: at the same median of 50 iterations
    eps_abs: float = 1.0e-8
    eps_rel: float = 1.0e-8
    max_iter: int = 20000
    polishing: bool = True
    #: time-warp governor (see MpcController._reference_slot): the reference clock stops
    #: following the slot clock while the tracking error exceeds this (m). The default flight's
    #: largest error is 5.6 m (UAS 3), so 8 m leaves its run untouched; the corpus' unreachable
    #: references (35-67 m/s^2 of reference acceleration at a reversal) drive it past 8 m
    warp_error_m: float = 8.0
    #: tests only: every N-th step's OSQP solve fails on purpose (0: never)
    inject_failure_every: int = 0


@dataclass(frozen=True, eq=False)
class SlotQp:
    """One slot's QP in its paper ingredients, for inspection and independent re-solves.

    Variables ``z = [dU~ (2 Nc), slack (n_slack)]``. Cost ``ell = |S x^ + T dU~|^2_Q^ +
    |dU~|^2_R^`` plus ``slack_penalty * sum(slack) + slack_quadratic * |slack|^2``; constraints ``du_lo <= dU~ <= du_hi``,
    ``cu_lo <= C dU~ <= cu_hi``, ``ko_a dU~ + slack[ko_slack] >= ko_lo`` (rows with
    ``ko_lo = -inf`` are off), ``slack >= 0``. Keep-out slot i holds NFZ ``ko_zone[i]`` (-1: unused).
    """

    x_hat: np.ndarray
    s: np.ndarray
    t: np.ndarray
    q_hat: np.ndarray
    r_hat: np.ndarray
    c: np.ndarray
    du_lo: np.ndarray
    du_hi: np.ndarray
    cu_lo: np.ndarray
    cu_hi: np.ndarray
    ko_a: np.ndarray
    ko_lo: np.ndarray
    ko_slack: np.ndarray
    ko_zone: np.ndarray
    n_slack: int
    slack_penalty: float
    slack_quadratic: float
    u_ref: np.ndarray
    u_tilde_prev: np.ndarray


def _flush(v: np.ndarray) -> np.ndarray:
    """``v`` with magnitudes below 1e-20 set to 0 (far below any tolerance, far above subnormals)."""
    return np.where(np.abs(v) < 1e-20, 0.0, v)


class _Pattern:
    """A fixed CSC sparsity pattern: dense matrices in, CSC data in pattern order out."""

    def __init__(self, mask: np.ndarray) -> None:
        cols, rows = np.nonzero(mask.T)
        self.rows, self.cols = rows, cols
        self.shape = mask.shape
        self.indptr = np.concatenate(([0], np.cumsum(np.bincount(cols, minlength=mask.shape[1])))).astype(np.int64)

    def data(self, dense: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(dense[self.rows, self.cols])

    def csc(self, dense: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((self.data(dense), self.rows.astype(np.int64), self.indptr), shape=self.shape)


class _Osqp:
    """One OSQP instance with its polishing setting and the duals of its last solve."""

    def __init__(self) -> None:
        self.solver: osqp.OSQP | None = None
        self.polishing = False
        self.y_prev: np.ndarray | None = None


class MpcController:
    """MPC for one UAS: ``step(estimate_state, slot_index, reference) -> Command``."""

    def __init__(self, scenario: Scenario, options: MpcOptions | None = None) -> None:
        opts = options or MpcOptions(horizon=scenario.control.horizon, keep_out=scenario.control.keep_out)
        if opts.horizon < 1:
            raise ControlError(f"MPC horizon must be >= 1, got {opts.horizon}")
        c = scenario.control
        self.options = opts
        self.dt_s = float(c.dt_s)
        self.horizon = int(opts.horizon)
        self.limits = InputLimits.from_control(c)
        self._q_hat, self._r_hat = stacked_weights(np.array(c.q), np.array(c.r), np.array(c.qf), self.horizon)
        self._nk = self.horizon + max(0, int(opts.keep_out_extra_steps))  # keep-out steps
        self._zones = KeepOutZones.from_nfz(
            scenario.nfz if opts.keep_out else (), scenario.wind, self.dt_s, self._nk, self.limits.min_speed_mps
        )
        self._reach_m = self.limits.max_speed_mps * self.dt_s * self.horizon
        self._c = cumulative_sum_matrix(self.horizon)
        # the keep-out rows' exact position prediction (keep_out module): p = base + D u, u = .. + C dU~
        self._d_pos = double_integrator_matrix(self._nk, self.dt_s, self.horizon)
        self._dc_pos = self._d_pos @ self._c
        self._rates = ReferenceRates(self.dt_s, self.limits.min_speed_mps)
        self._models = HorizonModels(
            self.horizon, self.dt_s, self.limits.min_speed_mps, self._q_hat, self._r_hat, opts.time_varying
        )
        self._ground = GroundFrameModels(self.horizon, self.dt_s, self._q_hat, self._r_hat)
        nc, m = self.horizon, min(len(self._zones), max(0, opts.max_keep_out_zones))
        self._n_ko = m
        self._n_var = 2 * nc + m
        p_mask = np.triu(np.pad(np.ones((2 * nc, 2 * nc), bool), ((0, m), (0, m))))
        p_mask[2 * nc + np.arange(m), 2 * nc + np.arange(m)] = True
        a_mask = self._constraint_mask()
        self._p_pattern = _Pattern(p_mask)
        self._a_pattern = _Pattern(a_mask)
        # the relaxed QP (see step) has neither keep-out rows nor slacks: 2 Nc variables and the
        # 4 Nc input rows, which leave out most of A's nonzeros (the keep-out rows are dense)
        self._relaxed_patterns = (_Pattern(p_mask[: 2 * nc, : 2 * nc]), _Pattern(a_mask[: 4 * nc, : 2 * nc]))
        self._ko_rows = np.zeros(self._a_pattern.shape[0], bool)  # the keep-out rows of A (see _dense)
        nk = self._nk
        self._ko_rows[4 * nc : 4 * nc + m * nk] = True
        # the slot-independent parts of P and A (see _dense): the slacks' block, the increment
        # identity, the cumulative sums and each keep-out row's slack column
        self._p_fixed = np.zeros((self._n_var, self._n_var))
        self._p_fixed[2 * nc + np.arange(m), 2 * nc + np.arange(m)] = 2.0 * opts.slack_quadratic
        self._a_fixed = np.zeros(self._a_pattern.shape)
        self._a_fixed[: 2 * nc, : 2 * nc] = np.eye(2 * nc)
        self._a_fixed[2 * nc : 4 * nc, : 2 * nc] = self._c
        self._a_fixed[4 * nc + np.arange(m * nk), 2 * nc + np.repeat(np.arange(m), nk)] = 1.0
        self._a_fixed[4 * nc + m * nk + np.arange(m), 2 * nc + np.arange(m)] = 1.0
        self._hi_fixed = np.full(m * nk + m, np.inf)
        #: one OSQP instance per problem variant: "relaxed" (keep-out rows off), "full"
        self._solvers: dict[str, _Osqp] = {}
        every = self.options.inject_failure_every
        self._faults = FaultInjector(every) if every else None
        self._u_prev: np.ndarray | None = None
        self._z_prev: np.ndarray | None = None
        self._warp_ref: Reference | None = None  # the reference the warp below belongs to
        self._warp_slot = -1  # the reference slot tracked at the previous step
        self._warp_clock = -1  # the slot index of the previous step
        self._recovering = False  # tracking with the ground-frame model (see _reference_slot)
        self.last_reference_slot = 0
        self.last_qp: SlotQp | None = None
        self.last_solution: np.ndarray | None = None
        self.last_iterations = 0
        self.last_osqp_run_time_s = 0.0

    # -- memory ------------------------------------------------------------------------

    def prime(self, reference: Reference) -> None:
        """The reference's R_st table now (a batched eigenvalue pass over the whole reference,
        ~8 ms a UAS), not in the first slot."""
        self._rates.table(reference)

    def reset(self, u_prev: ArrayLike | None = None) -> None:
        """Forget the previous input and warm start; seed ``u_prev`` (None: the reference input)."""
        self._u_prev = (
            None
            if u_prev is None
            else np.clip(np.asarray(u_prev, float), self.limits.u_min_mps2, self.limits.u_max_mps2)
        )
        self._z_prev = None
        for solver in self._solvers.values():
            solver.y_prev = None

    @property
    def u_prev(self) -> np.ndarray | None:
        """The input applied at the previous slot (the augmented state's memory)."""
        return None if self._u_prev is None else self._u_prev.copy()

    # -- structure ---------------------------------------------------------------------

    def _constraint_mask(self) -> np.ndarray:
        nc, m = self.horizon, self._n_ko
        nk = self._nk
        rows = 4 * nc + m * nk + m
        mask = np.zeros((rows, self._n_var), bool)
        mask[: 2 * nc, : 2 * nc] = np.eye(2 * nc, dtype=bool)
        mask[2 * nc : 4 * nc, : 2 * nc] = self._c != 0.0
        for mi in range(m):
            for j in range(1, nk + 1):
                r = 4 * nc + mi * nk + (j - 1)
                mask[r, : 2 * min(j, nc)] = True
                mask[r, 2 * nc + mi] = True
            mask[4 * nc + m * nk + mi, 2 * nc + mi] = True
        return mask

    # -- the slot ----------------------------------------------------------------------

    def build(self, estimate_state: ArrayLike, slot_index: int, reference: Reference) -> SlotQp:
        """This slot's QP for the given estimate (uses, but does not change, the memory)."""
        return self._build(
            estimate_state, slot_index, self._models.model(reference, slot_index), self._shifted_warm_start()
        )

    def _build(self, estimate_state: ArrayLike, slot_index: int, model: HorizonModel, warm: np.ndarray) -> SlotQp:
        x = check_estimate(estimate_state)
        nc, dt = self.horizon, self.dt_s
        states, u_ref = model.states, model.u_ref
        u_prev = (
            self._u_prev
            if self._u_prev is not None
            else np.clip(u_ref[0], self.limits.u_min_mps2, self.limits.u_max_mps2)
        )
        s, t = model.s, model.t
        u_tilde_prev = u_prev - u_ref[0]
        if model.ground_frame:  # [p - p_ref, v_ground - v_ref] as vectors (GroundFrameModels)
            course, ref_heading = (
                np.array([np.cos(x[2]), np.sin(x[2])]),
                np.array([np.cos(states[0, 2]), np.sin(states[0, 2])]),
            )
            err = np.concatenate([x[:2] - states[0, :2], x[3] * course - states[0, 3] * ref_heading])
        else:
            err = state_error(x, states[0])
        x_hat = np.concatenate([err, u_tilde_prev])
        dref = np.zeros((nc, 2))
        dref[1:] = u_ref[1:nc] - u_ref[: nc - 1]
        lim = self.limits
        du_lo, du_hi = (lim.du_min_mps2 - dref).ravel(), (lim.du_max_mps2 - dref).ravel()
        cu_lo = (lim.u_min_mps2 - u_ref[:nc] - u_tilde_prev).ravel()
        cu_hi = (lim.u_max_mps2 - u_ref[:nc] - u_tilde_prev).ravel()
        m = self._n_ko
        ko_zone = np.full(m, -1)
        if m:
            # exact ground-frame prediction (keep_out module): from the reported position and
            # ground velocity, with the inputs u_j = u_ref_j + u~_prev + (C dU~)_j held a slot each
            # (and past the horizon with the last input held: keep_out_extra_steps)
            nk = self._nk
            v0 = x[3] * np.array([np.cos(x[2]), np.sin(x[2])])
            steps = np.arange(1, nk + 1)[:, None] * dt
            base = (
                x[:2][None, :]
                + steps * v0[None, :]
                + (self._d_pos @ (u_ref[:nc] + u_tilde_prev).ravel()).reshape(nk, 2)
            )
            pred = base + (self._dc_pos @ warm[: 2 * nc]).reshape(nk, 2)
            t_s = (slot_index + np.arange(1, nk + 1)) * dt
            hp = self._zones.half_planes(pred, t_s, self._reach_m)
            reachable = np.flatnonzero(hp.active)
            chosen = reachable[np.argsort(hp.gap_m[reachable], kind="stable")][:m]
            ko_zone[: chosen.size] = chosen
            normal = np.zeros((m, nk, 2))
            offset = np.zeros((m, nk))
            normal[: chosen.size], offset[: chosen.size] = hp.normal[chosen], hp.offset_m[chosen]
            ko_a = np.einsum("mjk,jkc->mjc", normal, self._dc_pos.reshape(nk, 2, 2 * nc)).reshape(m * nk, 2 * nc)
            ko_lo = offset - np.einsum("mjk,jk->mj", normal, base)
            ko_lo = np.where((ko_zone >= 0)[:, None], ko_lo, -np.inf).ravel()
            ko_slack = np.repeat(np.arange(m), nk)
        else:
            ko_a, ko_lo, ko_slack = np.zeros((0, 2 * nc)), np.zeros(0), np.zeros(0, int)
        return SlotQp(
            x_hat,
            s,
            t,
            self._q_hat,
            self._r_hat,
            self._c,
            du_lo,
            du_hi,
            cu_lo,
            cu_hi,
            ko_a,
            ko_lo,
            ko_slack,
            ko_zone,
            m,
            self.options.slack_penalty,
            self.options.slack_quadratic,
            u_ref[:nc].copy(),
            u_tilde_prev,
        )

    def _shifted_warm_start(self) -> np.ndarray:
        nc, z = self.horizon, np.zeros(self._n_var)
        if self._z_prev is not None:
            z[: 2 * nc - 2] = self._z_prev[2 : 2 * nc]
            z[2 * nc :] = self._z_prev[2 * nc :]
        return z

    def _dense(
        self, qp: SlotQp, model: HorizonModel
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """``P, q, A, lo, hi`` and the cost constant (the quadratic_cost of ``qp``, from ``model``)."""
        nc, m = self.horizon, qp.n_slack
        q_du, const = model.g @ qp.x_hat, float(qp.x_hat @ model.h @ qp.x_hat)
        p = self._p_fixed.copy()
        p[: 2 * nc, : 2 * nc] = model.p
        q = np.concatenate([q_du, np.full(m, qp.slack_penalty)])
        a = self._a_fixed.copy()
        if m:
            a[4 * nc : 4 * nc + m * self._nk, : 2 * nc] = qp.ko_a
        lo = np.concatenate([qp.du_lo, qp.cu_lo, qp.ko_lo, np.zeros(m)])
        hi = np.concatenate([qp.du_hi, qp.cu_hi, self._hi_fixed])
        return p, q, a, lo, hi, const

    def _unconstrained_feasible(
        self, free_minimiser: np.ndarray, a: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> bool:
        """Whether the unconstrained minimiser (``dU``; slacks at 0) meets every row (to 1e-9)."""
        az = a[:, : 2 * self.horizon] @ free_minimiser
        return bool(np.all(az >= lo - 1e-9) and np.all(az <= hi + 1e-9))

    def _solve(
        self,
        name: str,
        p: np.ndarray,
        q: np.ndarray,
        a: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        warm: np.ndarray,
        free_minimiser: np.ndarray,
        patterns: tuple[_Pattern, _Pattern] | None = None,
    ) -> Any:
        """Solve ``min 1/2 z'Pz + q'z, lo <= Az <= hi`` on the OSQP instance ``name``, warm-started
        (``patterns``: the sparsity of P and A, if not the full QP's)."""
        p_pattern, a_pattern = patterns if patterns is not None else (self._p_pattern, self._a_pattern)
        entry = self._solvers.setdefault(name, _Osqp())
        # Polish only when some constraint binds. OSQP 1.x prints "Polishing not needed"
        # to stdout, even with verbose off, whenever the optimum has no active constraint
        # (osqp/osqp#785); the unconstrained minimiser tells beforehand: if it is feasible
        # it is the optimum and nothing binds, otherwise some constraint must be active.
        want_polish = self.options.polishing and not self._unconstrained_feasible(free_minimiser, a, lo, hi)
        with solver_call("osqp", self._faults):
            try:
                return self._osqp_solve(entry, p, q, a, lo, hi, warm, want_polish, p_pattern, a_pattern)
            except BaseException:
                del self._solvers[name]  # its state is unknown: set up afresh next time
                raise

    def _osqp_solve(
        self,
        entry: _Osqp,
        p: np.ndarray,
        q: np.ndarray,
        a: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        warm: np.ndarray,
        want_polish: bool,
        p_pattern: _Pattern,
        a_pattern: _Pattern,
    ) -> Any:
        """The OSQP calls of :meth:`_solve` (set up or update, warm start, solve)."""
        if entry.solver is None:
            entry.solver = osqp.OSQP()
            entry.solver.setup(
                p_pattern.csc(p),
                q,
                a_pattern.csc(a),
                lo,
                hi,
                verbose=False,
                eps_abs=self.options.eps_abs,
                eps_rel=self.options.eps_rel,
                max_iter=self.options.max_iter,
                polishing=want_polish,
                warm_starting=True,
                adaptive_rho_interval=self.options.adaptive_rho_interval,
            )
            entry.polishing = want_polish
        else:
            entry.solver.update(q=q, l=lo, u=hi, Px=p_pattern.data(p), Ax=a_pattern.data(a))
        if want_polish != entry.polishing:
            entry.solver.update_settings(polishing=want_polish)
            entry.polishing = want_polish
        # Warm start x from the shifted plan and y from the last duals, tiny values flushed
        # to zero: unused slacks and loose rows' duals decay geometrically across
        # warm-started solves into subnormal floats, which slow every ADMM iteration ~5x.
        if entry.y_prev is None:
            entry.solver.warm_start(x=_flush(warm))
        else:
            entry.solver.warm_start(x=_flush(warm), y=_flush(entry.y_prev))
        res = entry.solver.solve(raise_error=False)
        entry.y_prev = np.array(res.y) if np.all(np.isfinite(res.y)) else None
        return res

    def _plan_enters(self, qp: SlotQp, du: np.ndarray) -> bool:
        """Whether the plan ``du`` crosses a keep-out row by more than its tube within the horizon
        (past it the held input is only a look-ahead): then it may enter the NFZ itself."""
        nc, nk = self.horizon, self._nk
        used = np.flatnonzero(qp.ko_zone >= 0)
        if not used.size:
            return False
        rows = (used[:, None] * nk + np.arange(nc)[None, :]).ravel()
        tube = self._zones.tube_m[qp.ko_zone[used], :nc].ravel()
        return bool(np.any(qp.ko_lo[rows] - qp.ko_a[rows] @ du > tube))

    def _escape(self, estimate_state: ArrayLike, slot_index: int, u_prev: np.ndarray) -> np.ndarray:
        """The brake-and-turn-away input: full acceleration (within the actuator box) along the
        outward normal of the most threatening NFZ, limited to the increment box around ``u_prev``."""
        x = check_estimate(estimate_state)
        v0 = x[3] * np.array([np.cos(x[2]), np.sin(x[2])])
        n = self._zones.escape_direction(x[:2], v0, slot_index * self.dt_s)
        lim = self.limits
        with np.errstate(divide="ignore", invalid="ignore"):
            reach = np.where(n > 0, lim.u_max_mps2 / n, np.where(n < 0, lim.u_min_mps2 / n, np.inf))
        target = n * float(np.min(reach)) if np.any(n != 0) else u_prev
        return lim.saturate(target, u_prev)

    def _reference_slot(self, x: np.ndarray, slot_index: int, reference: Reference) -> int:
        """The reference slot to track at ``slot_index``: a time-warp governor with a recovery mode.

        Normally the slot itself, with the paper's model. A reference the vehicle cannot follow
        (a reversal sharper than the actuator box allows: the corpus' repaired references reach
        35-67 m/s^2) would otherwise run away from it, and the MPC, linearised along a
        reference tens of metres off and a heading error near pi, saturates and diverges (the
        issue saw 20 -> 80 m). So when the position error exceeds ``options.warp_error_m`` the
        controller enters recovery: the tracked slot advances by 0, 1 or 2 from the previous
        one, whichever reference point is nearest the vehicle (a monotone projection onto the
        path, never ahead of ``slot_index``), so the reference waits for the vehicle; and the
        cost uses the exact ground-frame model (:class:`GroundFrameModels`). Recovery ends once
        the error is under half that and the course within pi/4 of the reference heading; a lag
        left then shrinks when the vehicle runs ahead along the path (the nearer of the next
        two slots). The lag and the mode live in the controller (they survive ``reset``, which
        is about the input memory) and restart with a new reference or a slot index that does
        not advance. Keep-out rows, rates and the moving NFZs stay on the slot clock.
        """
        n = int(slot_index)
        clock, prev = self._warp_clock, self._warp_slot
        self._warp_clock = n
        if reference is not self._warp_ref or n <= clock or prev < 0:
            self._warp_ref, self._warp_slot, self._recovering = reference, n, False
            return n
        last = len(reference) - 1
        steps = n - clock  # slots since the previous step (1 unless a slot was skipped)
        limit = self.options.warp_error_m

        def error_m(k: int) -> float:
            p = reference.state[min(k, last), :2]
            return float(np.hypot(x[0] - p[0], x[1] - p[1]))

        if not self._recovering and prev + steps == n and error_m(n) <= limit:
            self._warp_slot = n
            return n
        if not self._recovering and error_m(min(prev + steps, n)) > limit:
            self._recovering = True
        low = prev if self._recovering else prev + 1
        candidates = np.arange(min(low, n), min(prev + 2 * steps, n) + 1)
        pts = reference.state[np.minimum(candidates, last), :2]
        dist = np.hypot(pts[:, 0] - x[0], pts[:, 1] - x[1])
        # ties (past the end all points are one) go to the later slot: the clock is not held for nothing
        pick = int(candidates[len(dist) - 1 - int(np.argmin(dist[::-1]))])
        if self._recovering:
            heading = reference.state[min(pick, last), 2]
            off_course = abs(float(wrap_pi(x[2] - heading))) > 0.25 * np.pi
            self._recovering = bool(dist.min() > 0.5 * limit or off_course)
        self._warp_slot = pick
        return pick

    def step(self, estimate_state: ArrayLike, slot_index: int, reference: Reference) -> Command:
        """Solve this slot's QP, apply the first increment, remember the input."""
        tracked = self._reference_slot(check_estimate(estimate_state), slot_index, reference)
        self.last_reference_slot = tracked
        model = (self._ground if self._recovering else self._models).model(reference, tracked)
        warm = self._shifted_warm_start()
        qp = self._build(estimate_state, slot_index, model, warm)
        p, q, a, lo, hi, const = self._dense(qp, model)
        free_minimiser = model.k_free @ qp.x_hat
        lim = self.limits
        u_prev = qp.u_ref[0] + qp.u_tilde_prev
        t0 = time.perf_counter()
        # The keep-out rows rarely bind, yet they slow ADMM several-fold (623 vs ~100 iterations
        # on average along the default flight). So solve without them first (and without the
        # slacks, which are 0 at its optimum): if that optimum meets every keep-out row it is
        # the optimum of the full QP too (a feasible point of a subset of its constraints, with
        # the slack penalties at their minimum 0); otherwise solve the full QP.
        nu, nr = 2 * self.horizon, 4 * self.horizon
        active_ko = self._ko_rows & np.isfinite(lo)
        if self._faults is not None:
            self._faults.arm(slot_index)
        iterations, run_time, relaxed = 0, 0.0, True
        res: Any = None
        try:
            res = self._solve(
                "relaxed",
                p[:nu, :nu],
                q[:nu],
                a[:nr, :nu],
                lo[:nr],
                hi[:nr],
                warm[:nu],
                free_minimiser,
                self._relaxed_patterns,
            )
            iterations, run_time = int(res.info.iter), float(res.info.run_time)
            if active_ko.any() and not (
                str(res.info.status) in ("solved", "solved inaccurate")
                and np.isfinite(res.x).all()
                and (a[active_ko, :nu] @ res.x >= lo[active_ko] - 1e-9).all()
            ):
                res = self._solve("full", p, q, a, lo, hi, warm, free_minimiser)
                iterations, run_time = iterations + int(res.info.iter), run_time + float(res.info.run_time)
                relaxed = False
            status = str(res.info.status)
        except SolverFailure as exc:  # an exception or panic inside OSQP: the fallback below
            res, status = None, f"solver failure: {exc}"
        solve_time = time.perf_counter() - t0
        self.last_iterations = iterations
        self.last_osqp_run_time_s = run_time
        nc = self.horizon
        solved = res is not None and status in ("solved", "solved inaccurate") and np.all(np.isfinite(res.x))
        if solved:
            z = np.concatenate([res.x, np.zeros(self._n_var - nu)]) if relaxed else np.array(res.x)  # slacks 0
            du = z[:2]
            cost = float(0.5 * z[: 2 * nc] @ p[: 2 * nc, : 2 * nc] @ z[: 2 * nc] + q[: 2 * nc] @ z[: 2 * nc] + const)
        else:  # the previous plan shifted by one slot (zeros on the first slot: the input is held)
            z = warm.copy()
            du = np.clip(z[:2], lim.du_min_mps2, lim.du_max_mps2)
            cost = float(const)
        # Keep-out infeasible: the least-violating plan still may enter an NFZ itself (it crosses
        # a row of its first Nc steps by more than that row's tube; keep_out module). Then that
        # plan is not flown: brake and turn away from the most threatening zone instead. A
        # failed solve near a zone too.
        used = qp.ko_zone >= 0
        entering = solved and not relaxed and self._plan_enters(qp, z[:nu])
        if entering or (not solved and used.any()):
            du = self._escape(estimate_state, slot_index, u_prev) - u_prev
            status = "fallback (keep-out infeasible)" if solved else f"fallback ({status}, escape)"
        elif not solved:
            status = f"fallback ({status})"
        u = lim.saturate(u_prev + du, u_prev)
        self._u_prev = u
        self._z_prev = z
        self.last_qp = qp
        self.last_solution = z
        r_st = self._rates(reference, slot_index)
        return Command(slot_index, u.copy(), u - u_prev, r_st, cost, solve_time, status)
