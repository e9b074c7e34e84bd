"""The dual solver behind the conic interface the AO uses, with the Clarabel path as fallback.

:class:`DualConic` is a :class:`~gcs_bs.beamforming.conic.BeamConic` (``psd``, no fairness)
whose :meth:`~DualConic.solve` first runs :func:`~gcs_bs.beamforming.dual.solve_dual`,
warm-started from its previous solve (the previous slot's or the previous AO iteration's
duals), and returns that solution when its certificate holds (status ``Dual``) or proves the
problem infeasible (``DualInfeasible``); otherwise the inherited Clarabel solve runs and the
fallback is counted. A :class:`CertificateLog` shared by the optimiser's solvers collects
every call of a slot; :meth:`CertificateLog.summary` is what the decision record carries.
The fairness epigraph and the ``mrt`` LP keep the Clarabel path (their duals are other
structures).

Before any fallback the SINR rows alone are decided by the downlink minimum-power test
(:func:`~gcs_bs.beamforming.feasibility.min_power`, the uplink-downlink fixed point): the
fixed-alpha problem's rows ``a_k c_k^T Y_k c_k - c_k^T S c_k >= b_k`` with ``tr S <= 1`` are
exactly that test's at right-hand sides ``b_k``, and the EH floors only remove points, so a
certified lower bound above 1 proves the problem infeasible (status ``MinPowerInfeasible``,
method ``minpower-infeasible``; its dual point ``lam`` is a ray of this problem's dual:
``x = s (1, lam, 0)`` is dual feasible for large s with objective ``s (1 - lam.b) < 0``). No
Clarabel solve runs then. Above :data:`CLARABEL_MAX_K` UAS (33 PSD blocks at K=32 cost
Clarabel 30-60 s) an uncertified problem that is not proved infeasible is not handed to
Clarabel either: the solve returns ``DualUncertified`` (not ok: the AO treats that split as
failed, as a Clarabel failure), counted as a fallback (method ``uncertified``) and logged.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs_bs.beamforming.conic import BeamConic, ConicResult
from gcs_bs.beamforming.decision import SlotCertificate
from gcs_bs.beamforming.dual import DualCertificate, DualData, DualStart, dual_data, solve_dual
from gcs_bs.beamforming.feasibility import MinPower, min_power
from gcs_bs.beamforming.problem import SlotProblem
from gcs_bs.solver_guard import FaultInjector, SolverFailure, solver_call

__all__ = ["BEAM_SOLVERS", "CLARABEL_MAX_K", "CertificateLog", "DualConic", "sinr_min_power"]

#: ``dual``: the structured dual solver with the Clarabel fallback; ``clarabel``: Clarabel only.
BEAM_SOLVERS: tuple[str, ...] = ("dual", "clarabel")

#: Above this many UAS an uncertified dual solve gets no Clarabel fallback (its cost: minutes).
CLARABEL_MAX_K = 16

#: The log's methods that are fallbacks (no certified optimum) and certified infeasibility.
_FALLBACKS = ("clarabel", "uncertified")
_INFEASIBLE = ("dual-infeasible", "minpower-infeasible")

_log = logging.getLogger(__name__)


def sinr_min_power(data: DualData) -> MinPower:
    """The downlink minimum-power test of ``data``'s SINR rows (EH floors dropped; powers in
    Pmax): ``lower > 1`` proves the fixed-alpha problem infeasible. ``g`` is recovered from
    ``a = 1 + 1/g`` so the rows are the dual's own (margins included)."""
    served = np.asarray(data.served, dtype=bool)
    with np.errstate(divide="ignore"):
        g = np.where(served, 1.0 / np.where(served, data.a - 1.0, 1.0), 1.0)
    return min_power(data.c, g, np.where(served, data.b, 1.0), served)


@dataclass(eq=False)
class CertificateLog:
    """Every dual call since :meth:`clear` (a slot), and the run's fallback total."""

    calls: list[tuple[DualCertificate | None, str]] = field(default_factory=list)
    fallbacks_total: int = 0

    def clear(self) -> None:
        self.calls.clear()

    def add(self, cert: DualCertificate | None, method: str) -> None:
        self.calls.append((cert, method))
        if method in _FALLBACKS:
            self.fallbacks_total += 1

    def summary(self) -> SlotCertificate | None:
        """The slot's certificate (None when no dual solver ran this slot)."""
        if not self.calls:
            return None
        certified = [c for c, m in self.calls if c is not None and m == "dual"]
        last_cert, last_method = self.calls[-1]
        lam = last_cert.lam if last_cert is not None else ()
        mu = last_cert.mu if last_cert is not None else None
        return SlotCertificate(
            solves=len(self.calls),
            fallbacks=sum(1 for _, m in self.calls if m in _FALLBACKS),
            infeasible=sum(1 for _, m in self.calls if m in _INFEASIBLE),
            gap_rel=max(c.gap_rel for c in certified) if certified else None,
            residual_rel=max(c.residual_rel for c in certified) if certified else None,
            mu=mu if mu is None or math.isfinite(mu) else None,
            lam=tuple(float(v) for v in lam),
            method=last_method,
        )


class DualConic(BeamConic):
    """The ``psd`` beam problem (no fairness) by its dual, falling back to Clarabel."""

    def __init__(
        self, n_uas: int, r: int, log: CertificateLog, faults: FaultInjector | None = None, budget: int | None = None
    ) -> None:
        super().__init__("psd", n_uas, r, False, faults)
        self.log = log
        self.budget = budget  # the dual's Newton-step budget from a cold start (None: its default)
        self._start: DualStart | None = None

    def solve(self, problem: SlotProblem, alpha: np.ndarray, directions: np.ndarray | None = None) -> ConicResult:
        """The dual solve if certified (or certified infeasible), else Clarabel's."""
        t0 = time.perf_counter()
        data = dual_data(problem, np.asarray(alpha, dtype=float))
        sol = None
        tested: list[MinPower | None] = []
        if data is not None:
            proof = None if int(np.sum(data.served)) <= CLARABEL_MAX_K else self._prover(data, tested)
            try:  # a numerical error inside the dual solver: the Clarabel path below, as uncertified
                with solver_call("dual", self.faults):
                    sol = (
                        solve_dual(data, self._start, proved_infeasible=proof)
                        if self.budget is None
                        else solve_dual(data, self._start, self.budget, proof)
                    )
            except SolverFailure as exc:
                if exc.injected:  # a test's injected failure is the slot's: the station's fallback
                    raise
                _log.warning("dual beam solver failed (%s): fallback", exc)
                self._start = None
        if data is not None and sol is not None:
            cert = sol.certificate
            wall = time.perf_counter() - t0
            if cert.ok:
                self._start = sol.start
                self.log.add(cert, "dual")
                # its multipliers are the split search's (same rows and objective units)
                lam, nu = np.array(cert.lam, dtype=float), np.array(cert.nu, dtype=float)
                return ConicResult(True, "Dual", sol.y, sol.received, 0.0, wall, wall, lam=lam, nu=nu)
            if cert.status == "infeasible":
                self.log.add(cert, "dual-infeasible")
                return ConicResult(False, "DualInfeasible", sol.y, sol.received, 0.0, wall, wall)
            proved = bool(tested) and tested[0] is not None and tested[0].lower > 1.0
            if int(np.sum(data.served)) <= CLARABEL_MAX_K:
                # (above, the last certified point stays the warm start: the PD method from
                # it is cheaper than from the cold start, measured at K=32)
                self._start = None
            if not proved:
                _log.warning(
                    "dual beam solver not certified (gap %.3g, residual %.3g, %d Newton steps): fallback",
                    cert.gap_rel,
                    cert.residual_rel,
                    cert.newton_steps,
                )
        else:
            cert = None
        if data is not None and np.any(data.served):
            early = self._decide_without_clarabel(data, cert, t0, tested)
            if early is not None:
                return early
        res = super().solve(problem, alpha, directions)
        self.log.add(cert, "clarabel")
        return res

    def _min_power(self, data: DualData) -> MinPower | None:
        """:func:`sinr_min_power`, guarded (None: it failed)."""
        try:
            with solver_call("min-power", self.faults):
                return sinr_min_power(data)
        except SolverFailure as exc:
            if exc.injected:
                raise
            _log.warning("min-power test failed (%s)", exc)
            return None

    def _prover(self, data: DualData, tested: list[MinPower | None]) -> Callable[[], bool]:
        """The dual solver's early infeasibility question (large K): the min-power test, run
        once and kept in ``tested`` for :meth:`_decide_without_clarabel`'s proof record."""

        def proved() -> bool:
            tested.append(self._min_power(data))
            return tested[0] is not None and tested[0].lower > 1.0

        return proved

    def _decide_without_clarabel(
        self, data: DualData, cert: DualCertificate | None, t0: float, tested: list[MinPower | None] | None = None
    ) -> ConicResult | None:
        """The min-power test's infeasibility proof (``tested``: already run this solve), or
        above :data:`CLARABEL_MAX_K` the uncertified result; None: the Clarabel fallback runs."""
        test = tested[0] if tested else self._min_power(data)
        k, r = data.c.shape
        empty_y, empty_rec = np.zeros((k + 1, r, r)), np.zeros((k, k + 1))
        if test is not None and test.lower > 1.0:
            lam = np.asarray(test.lam, dtype=float)
            steps = (0 if cert is None else cert.newton_steps) + test.iterations
            proof = DualCertificate(
                "infeasible", math.inf, math.inf, 1.0 - test.lower, -math.inf, math.nan, tuple(lam.tolist()),
                (0.0,) * k, steps,
            )  # fmt: skip
            self.log.add(proof, "minpower-infeasible")
            wall = time.perf_counter() - t0
            return ConicResult(False, "MinPowerInfeasible", empty_y, empty_rec, 0.0, wall, wall)
        if int(np.sum(data.served)) <= CLARABEL_MAX_K:
            return None
        _log.warning(
            "dual beam solver not certified at K=%d (min power in [%.9g, %.9g] Pmax): no Clarabel fallback above K=%d",
            int(np.sum(data.served)),
            math.nan if test is None else test.lower,
            math.nan if test is None else test.upper,
            CLARABEL_MAX_K,
        )
        self.log.add(cert, "uncertified")
        wall = time.perf_counter() - t0
        return ConicResult(False, "DualUncertified", empty_y, empty_rec, 0.0, wall, wall)
