"""The typed records the GCS writes: per-slot decision (with its per-UAS and beamforming
parts), timing, the references, the run's summary and a restart's resume point.

The decision carries the GCS's predictions under the names the vehicle's link draw gives
the truth (``sinr``, ``eps``, ``harvested_power_w``; :mod:`logs.records_uas`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Literal, Self

from logs.record_version import RECORDS_VERSION, upgrade

__all__ = [
    "BeamformingRecord",
    "CertificateRecord",
    "DecisionRecord",
    "EstimateRecord",
    "ReferenceRecord",
    "ResumeRecord",
    "SummaryRecord",
    "TimingRecord",
    "UasDecisionRecord",
]


def _vec2(v: Any) -> tuple[float, float]:
    return (v[0], v[1])


def _matrix(rows: Any) -> tuple[tuple[float, ...], ...]:
    return tuple(map(tuple, rows))


def _ints(d: Mapping[str, Any]) -> dict[int, int]:
    return {int(k): int(v) for k, v in d.items()}


@dataclass(frozen=True, slots=True)
class EstimateRecord:
    """The BS's estimate of a UAS state (paper plane, theta from x counter-clockwise)."""

    TITLE: ClassVar[str] = "lawn_swipt.StateEstimate"
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float

    def to_record(self) -> dict[str, Any]:
        return {"x_m": self.x_m, "y_m": self.y_m, "theta_rad": self.theta_rad, "v_mps": self.v_mps}

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(d["x_m"], d["y_m"], d["theta_rad"], d["v_mps"])


@dataclass(frozen=True, slots=True)
class UasDecisionRecord:
    """The decision for one UAS in one slot, with the link the GCS predicts at its estimate.

    ``sinr``, ``eps``, ``harvested_power_w`` and ``received_power_w`` are predictions (NaN is
    written as null); ``rate_bits_per_use`` is the FBL rate the predicted SINR carries at the
    target error, ``rate_req_bits_per_use`` the rate required of it, ``g_min`` its SINR threshold."""

    TITLE: ClassVar[str] = "lawn_swipt.UasDecision"
    id: int
    estimate: EstimateRecord
    u_mps2: tuple[float, float]
    alpha: float
    sinr: float | None
    g_min: float | None
    rate_bits_per_use: float
    rate_req_bits_per_use: float
    eps: float | None
    harvested_power_w: float | None
    received_power_w: float
    mpc_cost: float | None
    r_st_bits: float
    mpc_status: str
    served: bool
    feasible: bool
    reason: str
    #: decided on an estimate no position report refreshed since this UAS's previous decision
    #: (lockstep went on without its report: the GCS's wait timed out); absent in older logs
    stale_estimate: bool = False

    def to_record(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "estimate": self.estimate.to_record(),
            "u_mps2": [self.u_mps2[0], self.u_mps2[1]],
            "alpha": self.alpha,
            "sinr": self.sinr,
            "g_min": self.g_min,
            "rate_bits_per_use": self.rate_bits_per_use,
            "rate_req_bits_per_use": self.rate_req_bits_per_use,
            "eps": self.eps,
            "harvested_power_w": self.harvested_power_w,
            "received_power_w": self.received_power_w,
            "mpc_cost": self.mpc_cost,
            "r_st_bits": self.r_st_bits,
            "mpc_status": self.mpc_status,
            "served": self.served,
            "feasible": self.feasible,
            "reason": self.reason,
            "stale_estimate": self.stale_estimate,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        d = upgrade(d, cls.TITLE, version)
        return cls(
            d["id"],
            EstimateRecord.from_record(d["estimate"], version),
            _vec2(d["u_mps2"]),
            d["alpha"],
            d["sinr"],
            d["g_min"],
            d["rate_bits_per_use"],
            d["rate_req_bits_per_use"],
            d["eps"],
            d["harvested_power_w"],
            d["received_power_w"],
            d["mpc_cost"],
            d["r_st_bits"],
            d["mpc_status"],
            d["served"],
            d["feasible"],
            d["reason"],
            bool(d.get("stale_estimate", False)),
        )


@dataclass(frozen=True, slots=True)
class CertificateRecord:
    """The slot's fixed-alpha dual solves (``gcs_bs.beamforming.dual``): ``solves`` calls, of
    which ``fallbacks`` were not certified and went to Clarabel and ``infeasible`` were proved
    infeasible; ``gap_rel``/``residual_rel`` the worst relative duality gap and row residual of
    the certified ones (null if none); ``mu``/``lam`` (per UAS, 0 unserved) the duals and
    ``method`` (``dual``, ``dual-infeasible``, ``clarabel``) of the slot's last call."""

    solves: int
    fallbacks: int
    infeasible: int
    fallback: bool
    gap_rel: float | None
    residual_rel: float | None
    mu: float | None
    lam: tuple[float, ...]
    method: str

    def to_record(self) -> dict[str, Any]:
        return {
            "solves": self.solves,
            "fallbacks": self.fallbacks,
            "infeasible": self.infeasible,
            "fallback": self.fallback,
            "gap_rel": self.gap_rel,
            "residual_rel": self.residual_rel,
            "mu": self.mu,
            "lam": list(self.lam),
            "method": self.method,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["solves"],
            d["fallbacks"],
            d["infeasible"],
            d["fallback"],
            d["gap_rel"],
            d["residual_rel"],
            d["mu"],
            tuple(d["lam"]),
            d["method"],
        )


@dataclass(frozen=True, slots=True)
class BeamformingRecord:
    """Beams w_k (rows, K x Nt) and energy covariance V (Nt x Nt), real and imaginary parts.

    ``objective`` is the sum of the predicted harvested powers (W); ``status`` the solver
    statuses joined by commas; ``sdp_rank`` the numerical rank of each W_k before the rank-one
    construction; ``probe_age``/``probe_gained`` the AO's probe state; ``certificate`` the
    slot's dual-solver certificate (written only when a dual solve ran); ``search_solves`` the
    solves of the split search (the last of ``status``).

    When the AO's starts found no feasible point the exact stream test decided whom to serve:
    ``feasibility_method`` says how (``none``: every stream servable, the AO restarted from
    the minimum-power point; ``enumeration``/``greedy``: streams dropped; empty when the test
    did not run), ``min_power_lower_w`` is its certified lower bound on the power serving every
    reachable stream (> Pmax: the proof that they cannot all be served), ``min_power_w`` the
    power of the verified point serving the streams kept, ``floors_dropped`` whether the EH
    floors went too."""

    TITLE: ClassVar[str] = "lawn_swipt.Beamforming"
    status: str
    objective: float | None
    total_power_w: float
    iterations: int
    objective_history: tuple[float, ...]
    sdp_rank: tuple[int, ...]
    probe_age: int
    probe_gained: bool
    w_re: tuple[tuple[float, ...], ...]
    w_im: tuple[tuple[float, ...], ...]
    v_re: tuple[tuple[float, ...], ...]
    v_im: tuple[tuple[float, ...], ...]
    certificate: CertificateRecord | None = None
    search_solves: int = 0
    feasibility_method: str = ""
    min_power_lower_w: float | None = None
    min_power_w: float | None = None
    floors_dropped: bool = False
    #: the slot's compute budget ended its refinement on its best certified point (written only when true)
    cut_short: bool = False
    #: the slot's deadline passed before a certified point: it flew the safe decision (written only when true)
    deadline: bool = False

    def to_record(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": self.status,
            "objective": self.objective,
            "total_power_w": self.total_power_w,
            "iterations": self.iterations,
            "objective_history": list(self.objective_history),
            "sdp_rank": list(self.sdp_rank),
            "probe_age": self.probe_age,
            "probe_gained": self.probe_gained,
            "w_re": list(map(list, self.w_re)),
            "w_im": list(map(list, self.w_im)),
            "v_re": list(map(list, self.v_re)),
            "v_im": list(map(list, self.v_im)),
            "search_solves": self.search_solves,
            "feasibility_method": self.feasibility_method,
            "min_power_lower_w": self.min_power_lower_w,
            "min_power_w": self.min_power_w,
            "floors_dropped": self.floors_dropped,
        }
        if self.certificate is not None:
            out["certificate"] = self.certificate.to_record()
        if self.cut_short:
            out["cut_short"] = True
        if self.deadline:
            out["deadline"] = True
        return out

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        cert = d.get("certificate")
        return cls(
            d["status"],
            d["objective"],
            d["total_power_w"],
            d["iterations"],
            tuple(d["objective_history"]),
            tuple(d["sdp_rank"]),
            d["probe_age"],
            d["probe_gained"],
            _matrix(d["w_re"]),
            _matrix(d["w_im"]),
            _matrix(d["v_re"]),
            _matrix(d["v_im"]),
            None if cert is None else CertificateRecord.from_record(cert, version),
            int(d.get("search_solves", 0)),  # absent before issue 17
            str(d.get("feasibility_method", "")),
            d.get("min_power_lower_w"),
            d.get("min_power_w"),
            bool(d.get("floors_dropped", False)),
            bool(d.get("cut_short", False)),
            bool(d.get("deadline", False)),
        )


@dataclass(frozen=True, slots=True)
class DecisionRecord:
    """The GCS's per-slot decision: estimates, MPC inputs, PS ratios, beams and predictions.

    ``rate_req_bits_per_use`` and ``g_min`` here are the largest of the slot's UAS;
    ``objective`` is the normalised objective sum(ell) / sum(P^e) (1/W, null when no harvest)."""

    TOPIC: ClassVar[str] = "decision"
    TITLE: ClassVar[str] = "lawn_swipt.GcsDecision"
    slot: int
    t_s: float
    fbl_formula: Literal["correct", "paper"]
    rate_req_bits_per_use: float
    g_min: float | None
    frame_bits: int
    scheme: str
    controller: str
    uas: tuple[UasDecisionRecord, ...]
    beamforming: BeamformingRecord
    objective: float | None
    status: str

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "fbl_formula": self.fbl_formula,
            "rate_req_bits_per_use": self.rate_req_bits_per_use,
            "g_min": self.g_min,
            "frame_bits": self.frame_bits,
            "scheme": self.scheme,
            "controller": self.controller,
            "uas": [u.to_record() for u in self.uas],
            "beamforming": self.beamforming.to_record(),
            "objective": self.objective,
            "status": self.status,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        d = upgrade(d, cls.TITLE, version)
        return cls(
            d["slot"],
            d["t_s"],
            d["fbl_formula"],
            d["rate_req_bits_per_use"],
            d["g_min"],
            d["frame_bits"],
            d["scheme"],
            d["controller"],
            tuple(UasDecisionRecord.from_record(u, version) for u in d["uas"]),
            BeamformingRecord.from_record(d["beamforming"], version),
            d["objective"],
            d["status"],
        )

    def with_stale_estimates(self, ids: frozenset[int]) -> DecisionRecord:
        """This record with the decisions of ``ids`` marked as made on a stale estimate."""
        if not ids:
            return self
        uas = tuple(replace(u, stale_estimate=True) if u.id in ids else u for u in self.uas)
        return replace(self, uas=uas)

    def for_uas(self, uas_id: int) -> UasDecisionRecord | None:
        """The decision of UAS ``uas_id`` in this slot (None if it was not commanded)."""
        return next((u for u in self.uas if u.id == uas_id), None)


@dataclass(frozen=True, slots=True)
class TimingRecord:
    """Wall-clock solver timings of one slot (kept apart so decisions stay deterministic)."""

    TOPIC: ClassVar[str] = "timing"
    TITLE: ClassVar[str] = "lawn_swipt.GcsTiming"
    slot: int
    t_s: float
    mpc_s: float
    beamforming_s: float
    total_s: float
    solver_s: float
    #: the station process's CPU seconds over the same span as ``total_s`` (the slot's own
    #: compute, apart from what other processes took of the cores; None in older logs)
    cpu_s: float | None = None
    #: the beamforming solve's CPU seconds by phase (``gcs_bs.beamforming.budget.SlotClock.phase``)
    beamforming_cpu_s: dict[str, float] = field(default_factory=dict)

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "mpc_s": self.mpc_s,
            "beamforming_s": self.beamforming_s,
            "total_s": self.total_s,
            "solver_s": self.solver_s,
            "cpu_s": self.cpu_s,
            "beamforming_cpu_s": dict(self.beamforming_cpu_s),
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["slot"],
            d["t_s"],
            d["mpc_s"],
            d["beamforming_s"],
            d["total_s"],
            d["solver_s"],
            d.get("cpu_s"),  # absent before issue 17 6
            {str(k): float(v) for k, v in d.get("beamforming_cpu_s", {}).items()},
        )


@dataclass(frozen=True, slots=True)
class ReferenceRecord:
    """One UAS's planned reference: state and input per reference step (paper plane, dt_s apart)."""

    TOPIC: ClassVar[str] = "reference"
    TITLE: ClassVar[str] = "lawn_swipt.GcsReference"
    uas_id: int
    dt_s: float
    arrived: bool
    t_s: tuple[float, ...]
    x_m: tuple[float, ...]
    y_m: tuple[float, ...]
    theta_rad: tuple[float, ...]
    v_mps: tuple[float, ...]
    u1_mps2: tuple[float, ...]
    u2_mps2: tuple[float, ...]

    def to_record(self) -> dict[str, Any]:
        return {
            "uas_id": self.uas_id,
            "dt_s": self.dt_s,
            "arrived": self.arrived,
            "t_s": list(self.t_s),
            "x_m": list(self.x_m),
            "y_m": list(self.y_m),
            "theta_rad": list(self.theta_rad),
            "v_mps": list(self.v_mps),
            "u1_mps2": list(self.u1_mps2),
            "u2_mps2": list(self.u2_mps2),
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["uas_id"],
            d["dt_s"],
            d["arrived"],
            *(tuple(d[k]) for k in ("t_s", "x_m", "y_m", "theta_rad", "v_mps", "u1_mps2", "u2_mps2")),
        )


@dataclass(frozen=True, slots=True)
class SummaryRecord:
    """The run's outcome as the station saw it (written once, at the end).

    Per UAS (JSON keys are the ids as strings): the slot it was done, its first arrival, the
    commands sent. ``slot_time_s`` holds the slot-time percentiles (``p50``, ``p90``, ``p99``,
    ``max``), ``parser`` the codec's counters."""

    TOPIC: ClassVar[str] = "summary"
    TITLE: ClassVar[str] = "lawn_swipt.GcsSummary"
    slots: int
    end_reason: str
    done_slot: dict[int, int]
    first_arrival_slot: dict[int, int]
    commands_sent: dict[int, int]
    lost: tuple[int, ...]
    missed_deadlines: int
    lockstep: bool
    scheme: str
    controller: str
    slot_time_s: dict[str, float]
    unknown_systems: int
    parser: dict[str, int]
    start_slot: int
    reacquired: tuple[int, ...]
    signing: str
    frame_bits: int
    unlogged_rejected_datagrams: int
    #: the UAS that acknowledged LAWN_END_OF_RUN (landed); absent in logs from before it existed
    end_acknowledged: tuple[int, ...] = ()
    #: frames the station refused after the parser, by kind (unsigned under ``required``, range checks)
    rejected: dict[str, int] = field(default_factory=dict)
    #: datagrams the kernel dropped at the process's socket (receive queue full); 0 where not measured
    kernel_dropped: int = 0
    #: per UAS, the slots decided on a stale estimate (see ``UasDecisionRecord.stale_estimate``)
    stale_estimate_slots: dict[int, int] = field(default_factory=dict)
    #: solver failures the station survived, by kind (``beamforming``: slots that flew the fallback
    #: decision, of them ``beamforming_injected`` injected; ``mpc``: controller steps on their fallback)
    solver_failures: dict[str, int] = field(default_factory=dict)
    #: the slots' beamforming by outcome (``gcs_bs.slot_decision.SlotDecider.beamforming_slots``):
    #: ``certified`` (every fixed-alpha solve certified by the dual solver), ``fallback`` (some
    #: solve fell back to Clarabel), ``uncertified`` (a scheme without the dual solver), and of
    #: all of them ``dropped`` (streams dropped by the exact test) and ``cut_short`` (ended by the budget);
    #: ``deadline``: the slot's hard limit passed before a certified point (it flew the safe decision)
    beamforming_slots: dict[str, int] = field(default_factory=dict)
    #: the station's CPU seconds per slot (``TimingRecord.cpu_s``): p50, p90, p99, max; empty in
    #: older logs. In real time the wall ``slot_time_s`` adds what other processes took of the
    #: cores; ``cpu_over_dt`` counts the slots whose own CPU exceeded dt (those no idle machine saves)
    slot_cpu_s: dict[str, float] = field(default_factory=dict)
    cpu_over_dt: int = 0
    #: real time: slots skipped after a stall of a whole slot or more (in ``missed_deadlines`` too)
    skipped_slots: int = 0

    def to_record(self) -> dict[str, Any]:
        return {
            "slots": self.slots,
            "end_reason": self.end_reason,
            "done_slot": {str(k): v for k, v in self.done_slot.items()},
            "first_arrival_slot": {str(k): v for k, v in self.first_arrival_slot.items()},
            "commands_sent": {str(k): v for k, v in self.commands_sent.items()},
            "lost": list(self.lost),
            "missed_deadlines": self.missed_deadlines,
            "lockstep": self.lockstep,
            "scheme": self.scheme,
            "controller": self.controller,
            "slot_time_s": dict(self.slot_time_s),
            "unknown_systems": self.unknown_systems,
            "parser": dict(self.parser),
            "start_slot": self.start_slot,
            "reacquired": list(self.reacquired),
            "signing": self.signing,
            "frame_bits": self.frame_bits,
            "unlogged_rejected_datagrams": self.unlogged_rejected_datagrams,
            "end_acknowledged": list(self.end_acknowledged),
            "rejected": dict(self.rejected),
            "kernel_dropped": self.kernel_dropped,
            "stale_estimate_slots": {str(k): v for k, v in self.stale_estimate_slots.items()},
            "solver_failures": dict(self.solver_failures),
            "beamforming_slots": dict(self.beamforming_slots),
            "slot_cpu_s": dict(self.slot_cpu_s),
            "cpu_over_dt": self.cpu_over_dt,
            "skipped_slots": self.skipped_slots,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["slots"],
            d["end_reason"],
            _ints(d["done_slot"]),
            _ints(d["first_arrival_slot"]),
            _ints(d["commands_sent"]),
            tuple(d["lost"]),
            d["missed_deadlines"],
            d["lockstep"],
            d["scheme"],
            d["controller"],
            dict(d["slot_time_s"]),
            d["unknown_systems"],
            dict(d["parser"]),
            d["start_slot"],
            tuple(d["reacquired"]),
            d["signing"],
            d["frame_bits"],
            d["unlogged_rejected_datagrams"],
            tuple(d.get("end_acknowledged", ())),
            dict(d.get("rejected", {})),
            int(d.get("kernel_dropped", 0)),
            _ints(d.get("stale_estimate_slots", {})),
            {str(k): int(v) for k, v in d.get("solver_failures", {}).items()},
            {str(k): int(v) for k, v in d.get("beamforming_slots", {}).items()},  # absent before issue 17 6
            {str(k): float(v) for k, v in d.get("slot_cpu_s", {}).items()},
            int(d.get("cpu_over_dt", 0)),
            int(d.get("skipped_slots", 0)),
        )


@dataclass(frozen=True, slots=True)
class ResumeRecord:
    """A restarted GCS joined a run in progress: the first slot it decides."""

    TOPIC: ClassVar[str] = "resume"
    TITLE: ClassVar[str] = "lawn_swipt.GcsResume"
    start_slot: int

    def to_record(self) -> dict[str, Any]:
        return {"start_slot": self.start_slot}

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(d["start_slot"])
