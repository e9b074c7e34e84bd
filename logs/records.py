"""The typed records of a run's JSON channels: one frozen dataclass per record kind.

Each kind writes itself with ``to_record()`` (plain JSON data, the channel's message) and reads
itself back with ``from_record(data, version)``; its JSON schema is derived from the dataclass
(:func:`logs.schemas.schema_of`), and ``McapLog.write_record`` writes it to
``/<process>/<TOPIC>``. Readers take records through :meth:`logs.reader.RunLog.records`.

One name per quantity: the GCS's decision and the vehicle's link draw carry the same names
(``sinr``, ``eps``, ``harvested_power_w``) for the GCS's prediction (at its estimate) and the
truth (at the true position). ``eps`` is the block error probability of the command frame
(coding rate frame bits / blocklength) at that SINR.

Format version (:data:`RECORDS_VERSION`, in every file's ``run`` metadata as
``records_version``; a file without it is version 1): version 2 renamed the decision's
``predicted_sinr`` to ``sinr`` and ``r_req_bits_per_use`` to ``rate_req_bits_per_use``
(:data:`RENAMES`). ``from_record`` maps older names; a newer version is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol, Self

from logs.errors import LogError

__all__ = [
    "RECORDS_VERSION",
    "RECORDS_VERSION_KEY",
    "RECORD_KINDS",
    "RENAMES",
    "BeamformingRecord",
    "CountersRecord",
    "DecisionRecord",
    "EstimateRecord",
    "FailsafeRecord",
    "JsonRecord",
    "LinkDrawRecord",
    "ReferenceRecord",
    "ResumeRecord",
    "SummaryRecord",
    "TimingRecord",
    "TruthRecord",
    "UasDecisionRecord",
    "check_records_version",
    "file_records_version",
    "parser_dropped",
    "upgrade",
]

RECORDS_VERSION = 2
RECORDS_VERSION_KEY = "records_version"
#: Field renames by the version that made them: version -> schema title -> {old name: new name}.
RENAMES: Mapping[int, Mapping[str, Mapping[str, str]]] = {
    2: {
        "lawn_swipt.GcsDecision": {"r_req_bits_per_use": "rate_req_bits_per_use"},
        "lawn_swipt.UasDecision": {"predicted_sinr": "sinr"},
    },
}


def check_records_version(version: int, where: str = "log") -> int:
    """``version`` if this release reads it, else :class:`LogError` in one line naming it."""
    if not 1 <= version <= RECORDS_VERSION:
        raise LogError(
            f"{where}: records version {version}; this lawn-swipt reads versions 1 to {RECORDS_VERSION}"
            + (" (use a newer lawn-swipt)" if version > RECORDS_VERSION else "")
        )
    return version


def file_records_version(run_metadata: Mapping[str, str], where: str = "log") -> int:
    """The records version of a file from its ``run`` metadata (1 when absent: logs before the key)."""
    text = run_metadata.get(RECORDS_VERSION_KEY, "1")
    try:
        version = int(text)
    except ValueError:
        raise LogError(f"{where}: records version {text!r} is not a number") from None
    return check_records_version(version, where)


def upgrade(record: Mapping[str, Any], title: str, version: int) -> Mapping[str, Any]:
    """``record`` of kind ``title`` written at ``version`` with this release's field names."""
    if version == RECORDS_VERSION:
        return record
    check_records_version(version, title)
    out = dict(record)
    for v in range(version + 1, RECORDS_VERSION + 1):
        for old, new in RENAMES.get(v, {}).get(title, {}).items():
            if old in out and new not in out:
                out[new] = out.pop(old)
    return out


class JsonRecord(Protocol):
    """What ``McapLog.write_record`` writes: a record kind with its topic suffix and title."""

    TOPIC: ClassVar[str]
    TITLE: ClassVar[str]

    def to_record(self) -> dict[str, Any]: ...


def _vec2(v: Any) -> tuple[float, float]:
    return (v[0], v[1])


def _matrix(rows: Any) -> tuple[tuple[float, ...], ...]:
    return tuple(map(tuple, rows))


def _ints(d: Mapping[str, Any]) -> dict[int, int]:
    return {int(k): int(v) for k, v in d.items()}


# ---------------------------------------------------------------------------------- GCS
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
        )


@dataclass(frozen=True, slots=True)
class BeamformingRecord:
    """Beams w_k (rows, K x Nt) and energy covariance V (Nt x Nt), real and imaginary parts.

    ``objective`` is the sum of the predicted harvested powers (W); ``status`` the solver
    statuses joined by commas; ``sdp_rank`` the numerical rank of each W_k before the rank-one
    construction; ``probe_age``/``probe_gained`` the AO's probe state."""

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

    def to_record(self) -> dict[str, Any]:
        return {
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
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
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

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "mpc_s": self.mpc_s,
            "beamforming_s": self.beamforming_s,
            "total_s": self.total_s,
            "solver_s": self.solver_s,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(d["slot"], d["t_s"], d["mpc_s"], d["beamforming_s"], d["total_s"], d["solver_s"])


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


# ---------------------------------------------------------------------------------- UAS
@dataclass(frozen=True, slots=True)
class TruthRecord:
    """A vehicle's true state at the start of a slot (paper plane), what it flew and its battery.

    The last record of a flight (``final``, the state after the last slot flown) has no wind;
    ``wind_mps`` and ``final`` are written only when set."""

    TOPIC: ClassVar[str] = "truth"
    TITLE: ClassVar[str] = "lawn_swipt.UasTruth"
    slot: int
    t_s: float
    uas_id: int
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    u_applied_mps2: tuple[float, float]
    battery_energy_j: float
    battery_soc: float
    harvested_energy_j: float
    wind_mps: tuple[float, float] | None = None
    final: bool = False

    def to_record(self) -> dict[str, Any]:
        out = {
            "slot": self.slot,
            "t_s": self.t_s,
            "uas_id": self.uas_id,
            "x_m": self.x_m,
            "y_m": self.y_m,
            "theta_rad": self.theta_rad,
            "v_mps": self.v_mps,
            "u_applied_mps2": [self.u_applied_mps2[0], self.u_applied_mps2[1]],
            "battery_energy_j": self.battery_energy_j,
            "battery_soc": self.battery_soc,
            "harvested_energy_j": self.harvested_energy_j,
        }
        if self.wind_mps is not None:
            out["wind_mps"] = [self.wind_mps[0], self.wind_mps[1]]
        if self.final:
            out["final"] = True
        return out

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        wind = d.get("wind_mps")
        return cls(
            d["slot"],
            d["t_s"],
            d["uas_id"],
            d["x_m"],
            d["y_m"],
            d["theta_rad"],
            d["v_mps"],
            _vec2(d["u_applied_mps2"]),
            d["battery_energy_j"],
            d["battery_soc"],
            d["harvested_energy_j"],
            None if wind is None else _vec2(wind),
            bool(d.get("final", False)),
        )


@dataclass(frozen=True, slots=True)
class LinkDrawRecord:
    """A vehicle's link draw for one slot: true SINR, eps at it, the uniform drawn, the outcome.

    ``rate_bits_per_use`` and ``blocklength`` are the command frame's code; the powers are
    the true received signal, interference and harvested power (W)."""

    TOPIC: ClassVar[str] = "link"
    TITLE: ClassVar[str] = "lawn_swipt.LinkDraw"
    slot: int
    t_s: float
    uas_id: int
    decoded: bool
    sinr: float
    eps: float
    uniform: float
    rate_bits_per_use: float
    blocklength: int
    signal_power_w: float
    interference_power_w: float
    harvested_power_w: float
    tx_config_missing: bool

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "uas_id": self.uas_id,
            "decoded": self.decoded,
            "sinr": self.sinr,
            "eps": self.eps,
            "uniform": self.uniform,
            "rate_bits_per_use": self.rate_bits_per_use,
            "blocklength": self.blocklength,
            "signal_power_w": self.signal_power_w,
            "interference_power_w": self.interference_power_w,
            "harvested_power_w": self.harvested_power_w,
            "tx_config_missing": self.tx_config_missing,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["slot"],
            d["t_s"],
            d["uas_id"],
            d["decoded"],
            d["sinr"],
            d["eps"],
            d["uniform"],
            d["rate_bits_per_use"],
            d["blocklength"],
            d["signal_power_w"],
            d["interference_power_w"],
            d["harvested_power_w"],
            d["tx_config_missing"],
        )


@dataclass(frozen=True, slots=True)
class CountersRecord:
    """A vehicle's drop and decode counters plus its parser's totals (written once, at the end).

    ``unapplicable`` counts well-formed frames the vehicle could not apply, by reason."""

    TOPIC: ClassVar[str] = "counters"
    TITLE: ClassVar[str] = "lawn_swipt.UasCounters"
    uas_id: int
    slots: int
    decoded: int
    failed_decodes: int
    stale_commands: int
    out_of_range_commands: int
    foreign_commands: int
    skipped_slots: int
    rejected_setpoints: int
    failsafe_events: int
    failsafe_resumes: int
    hold_slots: int
    unlogged_rejected_datagrams: int
    unapplicable: dict[str, int]
    signing: str
    tx_chunks_bad: int
    tx_slots_dropped: int
    parser: dict[str, int]

    def to_record(self) -> dict[str, Any]:
        return {
            "uas_id": self.uas_id,
            "slots": self.slots,
            "decoded": self.decoded,
            "failed_decodes": self.failed_decodes,
            "stale_commands": self.stale_commands,
            "out_of_range_commands": self.out_of_range_commands,
            "foreign_commands": self.foreign_commands,
            "skipped_slots": self.skipped_slots,
            "rejected_setpoints": self.rejected_setpoints,
            "failsafe_events": self.failsafe_events,
            "failsafe_resumes": self.failsafe_resumes,
            "hold_slots": self.hold_slots,
            "unlogged_rejected_datagrams": self.unlogged_rejected_datagrams,
            "unapplicable": dict(self.unapplicable),
            "signing": self.signing,
            "tx_chunks_bad": self.tx_chunks_bad,
            "tx_slots_dropped": self.tx_slots_dropped,
            "parser": dict(self.parser),
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["uas_id"],
            d["slots"],
            d["decoded"],
            d["failed_decodes"],
            d["stale_commands"],
            d["out_of_range_commands"],
            d["foreign_commands"],
            d["skipped_slots"],
            d["rejected_setpoints"],
            d["failsafe_events"],
            d["failsafe_resumes"],
            d["hold_slots"],
            d["unlogged_rejected_datagrams"],
            dict(d["unapplicable"]),
            d["signing"],
            d["tx_chunks_bad"],
            d["tx_slots_dropped"],
            dict(d["parser"]),
        )

    def dropped(self) -> dict[str, int]:
        """Every non-zero count of dropped input, by kind: the vehicle's own checks and its parser's."""
        own = {
            "stale_commands": self.stale_commands,
            "out_of_range_commands": self.out_of_range_commands,
            "foreign_commands": self.foreign_commands,
            "rejected_setpoints": self.rejected_setpoints,
        }
        out = {k: v for k, v in own.items() if v}
        out.update({f"unapplicable_{k}": v for k, v in self.unapplicable.items() if v})
        out.update(parser_dropped(self.parser))
        return out


@dataclass(frozen=True, slots=True)
class FailsafeRecord:
    """A vehicle entered failsafe hold: the slot, the centre it circles, how long the GCS was silent."""

    TOPIC: ClassVar[str] = "failsafe"
    TITLE: ClassVar[str] = "lawn_swipt.UasFailsafe"
    event: str
    slot: int
    centre_m: tuple[float, float]
    silence_s: float

    def to_record(self) -> dict[str, Any]:
        return {
            "event": self.event,
            "slot": self.slot,
            "centre_m": [self.centre_m[0], self.centre_m[1]],
            "silence_s": self.silence_s,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(d["event"], d["slot"], _vec2(d["centre_m"]), d["silence_s"])


#: Parser counters that are totals, not rejections ("ignored": valid frames a process does not apply).
_PARSER_TOTALS = frozenset({"datagrams", "bytes", "frames", "signed_frames", "ignored"})


def parser_dropped(parser: Mapping[str, int]) -> dict[str, int]:
    """The non-zero rejection counts of a parser's counters, as ``parser_<kind>``."""
    return {f"parser_{k}": int(v) for k, v in parser.items() if v and k not in _PARSER_TOTALS}


#: Every record kind, by schema title.
RECORD_KINDS: Mapping[str, type] = {
    k.TITLE: k
    for k in (
        DecisionRecord,
        TimingRecord,
        ReferenceRecord,
        SummaryRecord,
        ResumeRecord,
        TruthRecord,
        LinkDrawRecord,
        CountersRecord,
        FailsafeRecord,
    )
}
