"""The typed records a vehicle writes: its truth each slot, its link draw, its counters at the
end and failsafe events.

The link draw carries the truth under the names the GCS's decision gives its predictions
(``sinr``, ``eps``, ``harvested_power_w``; :mod:`logs.records_gcs`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

from logs.record_version import RECORDS_VERSION

__all__ = [
    "CountersRecord",
    "FailsafeRecord",
    "FenceRecord",
    "LandedRecord",
    "LinkDrawRecord",
    "TruthRecord",
    "parser_dropped",
]


def _vec2(v: Any) -> tuple[float, float]:
    return (v[0], v[1])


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
    #: frames the vehicle refused after the parser, by kind (unsigned under ``required``,
    #: far-future or superseded slot commands, bad side-channel beams, refused PARAM_SET, ...)
    rejected: dict[str, int] = field(default_factory=dict)
    #: datagrams the kernel dropped at the process's socket (receive queue full); 0 where not measured
    kernel_dropped: int = 0
    fence_limited_slots: int = 0
    fence_episodes: int = 0
    fence_breaches: int = 0
    fence_breach_slots: int = 0
    #: HEARTBEATs from peers other than the GCS (tools on an output or the operator port): not dropped
    peer_heartbeats: int = 0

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
            "rejected": dict(self.rejected),
            "kernel_dropped": self.kernel_dropped,
            "fence_limited_slots": self.fence_limited_slots,
            "fence_episodes": self.fence_episodes,
            "fence_breaches": self.fence_breaches,
            "fence_breach_slots": self.fence_breach_slots,
            "peer_heartbeats": self.peer_heartbeats,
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
            dict(d.get("rejected", {})),
            int(d.get("kernel_dropped", 0)),
            d.get("fence_limited_slots", 0),
            d.get("fence_episodes", 0),
            d.get("fence_breaches", 0),
            d.get("fence_breach_slots", 0),
            d.get("peer_heartbeats", 0),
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
        out.update({k: v for k, v in self.rejected.items() if v})
        out.update(parser_dropped(self.parser))
        if self.kernel_dropped:
            out["kernel_dropped"] = self.kernel_dropped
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


@dataclass(frozen=True, slots=True)
class LandedRecord:
    """A vehicle landed and disarmed at the GCS's end of the run (LAWN_END_OF_RUN): the slot its
    flight ended at (its next, never flown, slot), the GCS's end slot and reason, where it landed."""

    TOPIC: ClassVar[str] = "landed"
    TITLE: ClassVar[str] = "lawn_swipt.UasLanded"
    slot: int
    gcs_slot: int
    reason: str
    position_m: tuple[float, float]

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "gcs_slot": self.gcs_slot,
            "reason": self.reason,
            "position_m": [self.position_m[0], self.position_m[1]],
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(d["slot"], d["gcs_slot"], d["reason"], _vec2(d["position_m"]))


#: Parser counters that are totals, not rejections ("ignored": valid frames a process does not apply).
_PARSER_TOTALS = frozenset({"datagrams", "bytes", "frames", "signed_frames", "ignored"})


def parser_dropped(parser: Mapping[str, int]) -> dict[str, int]:
    """The non-zero rejection counts of a parser's counters, as ``parser_<kind>``."""
    return {f"parser_{k}": int(v) for k, v in parser.items() if v and k not in _PARSER_TOTALS}


@dataclass(frozen=True, slots=True)
class FenceRecord:
    """The geofence replaced a command: what was asked, what flew, why (a limited command is
    never silently changed).

    ``source`` is where the requested input came from (``command``, ``held`` (the last decoded
    command under the decode-failure policy), ``setpoint``, ``hold``); ``reason`` ``nfz`` or
    ``airspace``; ``zone`` the NFZ's name (or ``airspace``); ``clearance_m`` the requested
    input's smallest predicted clearance (m, physical radius)."""

    TOPIC: ClassVar[str] = "fence"
    TITLE: ClassVar[str] = "lawn_swipt.UasFence"
    slot: int
    t_s: float
    uas_id: int
    source: str
    u_requested_mps2: tuple[float, float]
    u_applied_mps2: tuple[float, float]
    reason: str
    zone: str
    clearance_m: float

    def to_record(self) -> dict[str, Any]:
        return {
            "slot": self.slot,
            "t_s": self.t_s,
            "uas_id": self.uas_id,
            "source": self.source,
            "u_requested_mps2": [self.u_requested_mps2[0], self.u_requested_mps2[1]],
            "u_applied_mps2": [self.u_applied_mps2[0], self.u_applied_mps2[1]],
            "reason": self.reason,
            "zone": self.zone,
            "clearance_m": self.clearance_m,
        }

    @classmethod
    def from_record(cls, d: Mapping[str, Any], version: int = RECORDS_VERSION) -> Self:
        return cls(
            d["slot"],
            d["t_s"],
            d["uas_id"],
            d["source"],
            _vec2(d["u_requested_mps2"]),
            _vec2(d["u_applied_mps2"]),
            d["reason"],
            d["zone"],
            d["clearance_m"],
        )
