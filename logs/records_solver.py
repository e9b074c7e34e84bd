"""The record of a failed solver call: enough of the slot's input to replay it.

A slot whose beamforming solver raised or panicked flies a safe fallback decision; the GCS
logs this record on ``/gcs/solver_failure`` beside the slot's decision: the solver and its
message, which fallback flew, the slot request (positions, altitudes, rate requirements,
MPC costs, EH efficiencies, UAS ids) and the warm start the optimiser had (the previous
slot's split, who it served and its probe state), so ``lawn-swipt slot --replay RUN --slot N``
runs the same solve again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from logs.record_version import RECORDS_VERSION

__all__ = ["SolverFailureRecord"]


@dataclass(frozen=True, slots=True)
class SolverFailureRecord:
    """One slot's solver failure, its fallback and the solver's input (``/gcs/solver_failure``)."""

    TOPIC: ClassVar[str] = "solver_failure"
    TITLE: ClassVar[str] = "lawn_swipt.GcsSolverFailure"
    slot: int
    t_s: float
    scheme: str
    solver: str
    error: str
    injected: bool
    fallback: str
    uas_ids: tuple[int, ...]
    position_m: tuple[tuple[float, ...], ...]
    altitude_m: tuple[float, ...]
    rate_req_bits_per_use: tuple[float, ...]
    mpc_cost: tuple[float, ...]
    eh_efficiency: tuple[float, ...]
    previous_alpha: tuple[float, ...] | None
    previous_served: tuple[bool, ...] | None
    previous_probe_age: int
    previous_probe_gained: bool

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "scheme": self.scheme,
            "solver": self.solver,
            "error": self.error,
            "injected": self.injected,
            "fallback": self.fallback,
            "uas_ids": list(self.uas_ids),
            "position_m": [list(p) for p in self.position_m],
            "altitude_m": list(self.altitude_m),
            "rate_req_bits_per_use": list(self.rate_req_bits_per_use),
            "mpc_cost": list(self.mpc_cost),
            "eh_efficiency": list(self.eh_efficiency),
            "previous_alpha": None if self.previous_alpha is None else list(self.previous_alpha),
            "previous_served": None if self.previous_served is None else list(self.previous_served),
            "previous_probe_age": self.previous_probe_age,
            "previous_probe_gained": self.previous_probe_gained,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        prev_a, prev_s = d["previous_alpha"], d["previous_served"]
        return cls(
            d["slot"],
            d["t_s"],
            d["scheme"],
            d["solver"],
            d["error"],
            d["injected"],
            d["fallback"],
            tuple(d["uas_ids"]),
            tuple(tuple(p) for p in d["position_m"]),
            tuple(d["altitude_m"]),
            tuple(d["rate_req_bits_per_use"]),
            tuple(d["mpc_cost"]),
            tuple(d["eh_efficiency"]),
            None if prev_a is None else tuple(prev_a),
            None if prev_s is None else tuple(prev_s),
            d["previous_probe_age"],
            d["previous_probe_gained"],
        )
