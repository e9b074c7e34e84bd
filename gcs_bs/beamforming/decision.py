"""Inputs and outputs of the per-slot beamforming / power-splitting optimiser (Section V-B)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from gcs_bs.errors import GcsError
from protocol.scenario import Scenario

__all__ = [
    "SCHEMES",
    "BeamformingDecision",
    "BeamformingError",
    "FeasibilityCertificate",
    "Scheme",
    "SlotCertificate",
    "SlotRequest",
]

Scheme = Literal["exact", "paper", "fairness", "mrt", "random-ps"]
SCHEMES: tuple[str, ...] = ("exact", "paper", "fairness", "mrt", "random-ps")


class BeamformingError(GcsError):
    """An invalid request to the beamforming optimiser (shapes, unknown scheme)."""


@dataclass(frozen=True, eq=False)
class SlotRequest:
    """What the BS knows at the start of a slot, per UAS (arrays of shape ``(K,)`` / ``(K, 2)``).

    ``mpc_cost`` is ell_k of eq. ``lqr``: the weights of the fairness scheme and the
    numerator of the normalised objective ``sum(ell) / sum(P^e)`` (eq. ``obj1p``).
    """

    position_m: np.ndarray
    altitude_m: np.ndarray
    rate_req: np.ndarray
    mpc_cost: np.ndarray
    eh_efficiency: np.ndarray

    @classmethod
    def build(
        cls, position_m: Any, altitude_m: Any, rate_req: Any, mpc_cost: Any = 1.0, eh_efficiency: Any = 0.8
    ) -> SlotRequest:
        """Broadcast and check the per-UAS inputs."""
        pos = np.array(position_m, dtype=float, ndmin=2)  # a copy: the request is a value
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1:
            raise BeamformingError(f"positions must be (K, 2), got shape {pos.shape}")
        k = pos.shape[0]
        values = np.empty((4, k))  # altitude, rate_req, mpc_cost, eh_efficiency (broadcast)
        for row, v in enumerate((altitude_m, rate_req, mpc_cost, eh_efficiency)):
            try:
                values[row] = v
            except ValueError:
                raise BeamformingError(f"per-UAS inputs must be scalars or have {k} entries") from None
        if not (np.isfinite(pos).all() and np.isfinite(values).all()):
            raise BeamformingError("slot inputs must be finite")
        alt, rate, cost, eta = values
        if (rate < 0).any() or (cost <= 0).any() or ((eta <= 0) | (eta > 1)).any():
            raise BeamformingError("need rate_req >= 0, mpc_cost > 0 and 0 < eh_efficiency <= 1")
        return cls(pos, alt, rate, cost, eta)

    @classmethod
    def for_scenario(
        cls,
        scenario: Scenario,
        position_m: Any,
        rate_req: Any,
        mpc_cost: Any = 1.0,
        uas_ids: Sequence[int] | None = None,
    ) -> SlotRequest:
        """The request of ``scenario``'s UAS ``uas_ids`` (all, in file order, by default; an id
        may repeat, e.g. for a bench's larger fleet of copies) at ``position_m``: each UAS's
        altitude and EH efficiency from the scenario."""
        fleet = scenario.uas if uas_ids is None else tuple(scenario.uas_by_id(k) for k in uas_ids)
        return cls.build(
            position_m, [u.altitude_m for u in fleet], rate_req, mpc_cost, [u.eh_efficiency for u in fleet]
        )

    @property
    def n_uas(self) -> int:
        return int(self.position_m.shape[0])


@dataclass(frozen=True)
class FeasibilityCertificate:
    """Why a slot's streams were (or were not) all served, when the AO's own starts failed.

    ``method``: ``none`` (every reachable stream is servable: the AO restarted from the
    minimum-power point), ``enumeration`` (every subset tested, largest first) or ``greedy``.
    ``full_lower_w`` is a certified lower bound on the power that serves every reachable
    stream (> Pmax proves it cannot be done), ``full_upper_w`` the power of the best point
    found for them (inf if none); ``kept_power_w`` the power of a verified point serving the
    streams kept; ``tests`` the minimum-power tests run; ``floors_dropped`` whether the EH
    floors had to go to serve the kept streams (:mod:`gcs_bs.beamforming.feasibility`)."""

    method: str
    full_lower_w: float
    full_upper_w: float
    kept_power_w: float
    tests: int
    floors_dropped: bool
    #: the dual point of the whole set's test (per UAS): the next slot's test starts from it
    full_lam: tuple[float, ...] = ()


@dataclass(frozen=True)
class SlotCertificate:
    """A slot's fixed-alpha dual solves (``gcs_bs.beamforming.dual``): how many ran, how many
    fell back to Clarabel (certificate not met) or proved their problem infeasible, the worst
    relative gap and row residual of the certified ones, and the duals (``mu``; ``lam`` per
    UAS, 0 unserved) and method (``dual``, ``dual-infeasible``, ``clarabel``) of the last."""

    solves: int
    fallbacks: int
    infeasible: int
    gap_rel: float | None
    residual_rel: float | None
    mu: float | None
    lam: tuple[float, ...]
    method: str

    @property
    def fallback(self) -> bool:
        return self.fallbacks > 0


def _complex_json(a: np.ndarray) -> Any:
    return np.stack([a.real, a.imag], axis=-1).tolist()


@dataclass(frozen=True, eq=False)
class BeamformingDecision:
    """One slot's radiated configuration and its predicted per-UAS link (SI units).

    ``w`` is ``(K, Nt)`` complex (``|w_k|^2`` in W), ``cov_w`` the energy covariance V
    (``(Nt, Nt)``, PSD, W), ``alpha`` the PS ratios. Per UAS: predicted SINR, its threshold
    ``g_min``, FBL rate (bit/use), block error at ``rate_req``, received and harvested power,
    whether it is ``served`` (has a data stream), ``feasible`` (every constraint of its own
    holds) and a ``reason`` when not. ``objective_history`` is the scheme's own objective after
    every AO iteration (sum P^e in W; min_k P^e_k/ell_k for ``fairness``) and
    ``harvest_history_w`` the sum of P^e after every iteration. ``sdp_rank`` is the numerical
    rank of each W_k returned by the solver, before the rank-one construction.
    ``probe_age`` counts the slots since the AO last probed other splits (0: this slot) and
    ``probe_gained`` says whether this slot's probes improved the objective. ``certificate``
    summarises the slot's dual solves (None when no dual solver ran). ``search_solves`` says
    how many of ``solver_status`` (the last ones) the split search made (``search_curvature``:
    its inverse Hessian's diagonal, the next slot's first step); ``feasibility`` is the
    exact stream test's certificate when the AO's starts failed (None otherwise);
    ``cut_short``: the slot's budget ended its refinement early, on its best certified point
    (:mod:`~gcs_bs.beamforming.budget`); ``deadline``: its hard limit passed before one, and
    the slot flew the safe decision (``gcs_bs.beamforming.fallback.deadline_decision``).
    ``cpu_s``: CPU seconds by phase of the solve (a timing, like ``wall_time_s``).
    """

    scheme: str
    fbl_formula: str
    w: np.ndarray
    cov_w: np.ndarray
    alpha: np.ndarray
    sinr: np.ndarray
    g_min: np.ndarray
    rate_bits: np.ndarray
    rate_req: np.ndarray
    block_error: np.ndarray
    received_w: np.ndarray
    harvested_w: np.ndarray
    served: np.ndarray
    feasible: np.ndarray
    reason: tuple[str, ...]
    mpc_cost: np.ndarray
    iterations: int
    objective_history: tuple[float, ...]
    harvest_history_w: tuple[float, ...]
    solver_time_s: float
    wall_time_s: float
    solver_status: tuple[str, ...]
    sdp_rank: np.ndarray
    probe_age: int = 0
    probe_gained: bool = False
    certificate: SlotCertificate | None = None
    search_solves: int = 0
    search_curvature: np.ndarray | None = None
    feasibility: FeasibilityCertificate | None = None
    cut_short: bool = False
    deadline: bool = False
    cpu_s: Mapping[str, float] = field(default_factory=dict)

    @property
    def sum_harvested_w(self) -> float:
        return float(np.sum(self.harvested_w))

    @property
    def normalised_objective(self) -> float:
        """``sum(ell) / sum(P^e)`` of eq. ``obj1p`` (1/W)."""
        return float(np.sum(self.mpc_cost) / self.sum_harvested_w) if self.sum_harvested_w > 0 else float("inf")

    @property
    def total_power_w(self) -> float:
        return float(np.sum(np.abs(self.w) ** 2) + np.real(np.trace(self.cov_w)))

    @property
    def all_feasible(self) -> bool:
        return bool(np.all(self.feasible))

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready data; complex numbers as ``[re, im]``."""
        return {
            "scheme": self.scheme,
            "fbl_formula": self.fbl_formula,
            "w": _complex_json(self.w),
            "cov_w": _complex_json(self.cov_w),
            "alpha": self.alpha.tolist(),
            "sum_harvested_w": self.sum_harvested_w,
            "normalised_objective": self.normalised_objective,
            "total_power_w": self.total_power_w,
            "iterations": self.iterations,
            "objective_history": list(self.objective_history),
            "harvest_history_w": list(self.harvest_history_w),
            "solver_time_s": self.solver_time_s,
            "wall_time_s": self.wall_time_s,
            "solver_status": list(self.solver_status),
            "sdp_rank": self.sdp_rank.tolist(),
            "uas": [
                {
                    "index": k,
                    "sinr": float(self.sinr[k]),
                    "g_min": float(self.g_min[k]),
                    "rate_bits": float(self.rate_bits[k]),
                    "rate_req": float(self.rate_req[k]),
                    "block_error": float(self.block_error[k]),
                    "received_w": float(self.received_w[k]),
                    "harvested_w": float(self.harvested_w[k]),
                    "alpha": float(self.alpha[k]),
                    "served": bool(self.served[k]),
                    "feasible": bool(self.feasible[k]),
                    "reason": self.reason[k],
                    "mpc_cost": float(self.mpc_cost[k]),
                }
                for k in range(self.alpha.shape[0])
            ],
        }
