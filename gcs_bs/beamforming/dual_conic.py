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
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from gcs_bs.beamforming.conic import BeamConic, ConicResult
from gcs_bs.beamforming.decision import SlotCertificate
from gcs_bs.beamforming.dual import DualCertificate, DualStart, dual_data, solve_dual
from gcs_bs.beamforming.problem import SlotProblem
from gcs_bs.solver_guard import FaultInjector, SolverFailure, solver_call

__all__ = ["BEAM_SOLVERS", "CertificateLog", "DualConic"]

#: ``dual``: the structured dual solver with the Clarabel fallback; ``clarabel``: Clarabel only.
BEAM_SOLVERS: tuple[str, ...] = ("dual", "clarabel")

_log = logging.getLogger(__name__)


@dataclass(eq=False)
class CertificateLog:
    """Every dual call since :meth:`clear` (a slot), and the run's fallback total."""

    calls: list[tuple[DualCertificate | None, str]] = field(default_factory=list)
    fallbacks_total: int = 0

    def clear(self) -> None:
        self.calls.clear()

    def add(self, cert: DualCertificate | None, method: str) -> None:
        self.calls.append((cert, method))
        if method == "clarabel":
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
            fallbacks=sum(1 for _, m in self.calls if m == "clarabel"),
            infeasible=sum(1 for _, m in self.calls if m == "dual-infeasible"),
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
        if data is not None:
            try:  # a numerical error inside the dual solver: the Clarabel path below, as uncertified
                with solver_call("dual", self.faults):
                    sol = (
                        solve_dual(data, self._start)
                        if self.budget is None
                        else solve_dual(data, self._start, self.budget)
                    )
            except SolverFailure as exc:
                if exc.injected:  # a test's injected failure is the slot's: the station's fallback
                    raise
                _log.warning("dual beam solver failed (%s): Clarabel fallback", exc)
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
            self._start = None
            _log.warning(
                "dual beam solver not certified (gap %.3g, residual %.3g, %d Newton steps): Clarabel fallback",
                cert.gap_rel,
                cert.residual_rel,
                cert.newton_steps,
            )
        else:
            cert = None
        res = super().solve(problem, alpha, directions)
        self.log.add(cert, "clarabel")
        return res
