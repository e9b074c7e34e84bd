"""The summary of a recorded run, computed from its MCAP files alone.

Per UAS: RMSE and maximum of the position error to the reference (flown position at the
start of slot n against the reference at slot n, over the slots of its flight
(:func:`flight_records`: up to the end of its last commanded slot, the in-process ``track``
rule), minimum clearance to every NFZ (distance to the NFZ's centre at that time minus its
radius), arrival, commands sent and decoded, mean harvested power, harvested energy and
final state of charge, the geofence's counters and limits; and the GCS's slot-time percentiles.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from logs.errors import LogUserError
from logs.reader import open_run
from logs.records import (
    CountersRecord,
    FenceRecord,
    LinkDrawRecord,
    ReferenceRecord,
    SummaryRecord,
    TimingRecord,
    TruthRecord,
    parser_dropped,
)
from protocol.scenario_load import parse_scenario

__all__ = [
    "RunSummary",
    "UasSummary",
    "fence_counts",
    "flight_records",
    "format_fence",
    "format_summary",
    "summarise_run",
]


@dataclass(frozen=True)
class UasSummary:
    """One UAS's outcome."""

    uas_id: int
    slots: int
    rmse_m: float
    max_error_m: float
    min_clearance_m: float
    clearance_m: dict[str, float]
    arrived: bool
    arrival_time_s: float
    lost: bool
    commands_sent: int
    commands_decoded: int
    decode_failures: int
    mean_eps: float
    mean_harvested_power_w: float
    harvested_energy_j: float
    battery_soc: float
    dropped: dict[str, int]
    #: the vehicle's geofence: its counters (``limited_slots``, ``episodes``, ``breaches``,
    #: ``breach_slots``) and its logged limits (FenceRecord) by source and by zone (``source_*``, ``zone_*``)
    fence: dict[str, int] = field(default_factory=dict)
    #: HEARTBEATs the vehicle heard from tools (an output's or the operator port's peers): not dropped input
    peer_heartbeats: int = 0


def fence_counts(counters: CountersRecord | None, limits: Sequence[FenceRecord]) -> dict[str, int]:
    """One vehicle's geofence figures: its counters and its logged limits by source and by zone."""
    out: dict[str, int] = {}
    if counters is not None:
        out.update(
            limited_slots=counters.fence_limited_slots,
            episodes=counters.fence_episodes,
            breaches=counters.fence_breaches,
            breach_slots=counters.fence_breach_slots,
        )
    out["records"] = len(limits)
    for r in limits:
        out[f"source_{r.source}"] = out.get(f"source_{r.source}", 0) + 1
        out[f"zone_{r.zone}"] = out.get(f"zone_{r.zone}", 0) + 1
    return out


def format_fence(uas_id: int, fence: Mapping[str, int]) -> str:
    """One line: what the vehicle's geofence did."""
    if not fence:
        return f"UAS {uas_id} fence: no counters logged"
    line = (
        f"UAS {uas_id} fence: {fence.get('limited_slots', 0)} limited slots in {fence.get('episodes', 0)} episodes, "
        f"{fence.get('breaches', 0)} breaches ({fence.get('breach_slots', 0)} slots)"
    )
    sources = [f"{k[7:]} {v}" for k, v in sorted(fence.items()) if k.startswith("source_")]
    zones = [f"{k[5:]} {v}" for k, v in sorted(fence.items()) if k.startswith("zone_")]
    if sources:
        line += "; limited " + ", ".join(sources) + "; near " + ", ".join(zones)
    return line


@dataclass(frozen=True)
class RunSummary:
    """The whole run."""

    run_dir: str
    finished: bool
    end_reason: str
    slots: int
    uas: tuple[UasSummary, ...]
    slot_time_s: dict[str, float]
    files: dict[str, dict[str, Any]] = field(default_factory=dict)
    missed_deadlines: int = 0
    lockstep: bool = True
    gcs_dropped: dict[str, int] = field(default_factory=dict)
    #: per UAS, the slots the GCS decided on a stale estimate (no fresh position report)
    stale_estimates: dict[int, int] = field(default_factory=dict)
    solver_failures: dict[str, int] = field(default_factory=dict)
    #: the GCS's slots by beamforming outcome (``SummaryRecord.beamforming_slots``; empty in old logs)
    beamforming_slots: dict[str, int] = field(default_factory=dict)
    #: the GCS's own CPU seconds per slot (``SummaryRecord.slot_cpu_s``) and the slots over dt
    slot_cpu_s: dict[str, float] = field(default_factory=dict)
    cpu_over_dt: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "run_dir": self.run_dir,
            "finished": self.finished,
            "end_reason": self.end_reason,
            "slots": self.slots,
            "slot_time_s": self.slot_time_s,
            "files": self.files,
            "lockstep": self.lockstep,
            "missed_deadlines": self.missed_deadlines,
            "gcs_dropped": self.gcs_dropped,
            "stale_estimates": {str(k): v for k, v in self.stale_estimates.items()},
            "solver_failures": self.solver_failures,
            "beamforming_slots": self.beamforming_slots,
            "slot_cpu_s": self.slot_cpu_s,
            "cpu_over_dt": self.cpu_over_dt,
            "uas": [u.__dict__ for u in self.uas],
        }


def _gcs_dropped(station: SummaryRecord | None) -> dict[str, int]:
    """The GCS's dropped input: its parser's rejections and frames from systems outside the scenario."""
    if station is None:
        return {}
    out = parser_dropped(station.parser)
    out.update({k: v for k, v in station.rejected.items() if v})
    if station.unknown_systems:
        out["unknown_systems"] = station.unknown_systems
    if station.kernel_dropped:
        out["kernel_dropped"] = station.kernel_dropped
    return out


class _Slotted(Protocol):
    @property
    def slot(self) -> int: ...


_R = TypeVar("_R", bound=_Slotted)


def flight_records(truth: Iterable[_R], draws: Sequence[_Slotted]) -> list[_R]:
    """A UAS's truth records of the run's flight, by slot: up to the state its last commanded slot ended in.

    ``draws`` are its ``/uas<k>/link`` records, one per command it received. After the GCS stops
    commanding a vehicle (it arrived, or the run ended) the vehicle flies on until it is stopped;
    how many such slots it logs depends on how fast the machine stops it, not on the run, so
    they are not part of the flight. Uncommanded slots before its last command (skipped slots,
    a hold while a restarted GCS came up) are. Without any command received: every record.
    """
    rows = sorted(truth, key=lambda r: r.slot)
    if not draws:
        return rows
    end = max(d.slot for d in draws) + 1  # the truth record of slot n is the state at its start
    return [r for r in rows if r.slot <= end]


def summarise_run(run_dir: str | Path) -> RunSummary:
    """Read a run directory and compute its summary (works on runs cut short; says so)."""
    run = open_run(run_dir)
    if run.scenario is None:
        raise LogUserError(f"{run_dir}: no scenario metadata in any MCAP file: not a lawn-swipt run")
    scenario = parse_scenario(run.scenario)
    refs: dict[int, ReferenceRecord] = {r.uas_id: r for r in run.records(ReferenceRecord, "gcs")}
    station: SummaryRecord | None = next(reversed(run.records(SummaryRecord, "gcs")), None)
    lost = set(station.lost) if station is not None else set()
    sent = dict(station.commands_sent) if station is not None else {}
    timing = run.records(TimingRecord, "gcs")
    times = np.array([t.total_s for t in timing])
    has_gcs = any(f.process.startswith("gcs") for f in run.files)  # gcs, or a restarted one kept as gcs-<n>
    out = []
    for uas in scenario.uas:
        k = uas.id
        draws = run.records(LinkDrawRecord, f"uas{k}")
        rows = flight_records(run.records(TruthRecord, f"uas{k}"), draws)
        counters: CountersRecord | None = next(reversed(run.records(CountersRecord, f"uas{k}")), None)
        if not rows:
            out.append(
                UasSummary(
                    k,
                    0,
                    math.nan,
                    math.nan,
                    math.nan,
                    {},
                    False,
                    math.nan,
                    k in lost,
                    sent.get(k, 0),
                    0,
                    0,
                    math.nan,
                    math.nan,
                    0.0,
                    math.nan,
                    {},
                    fence_counts(counters, run.records(FenceRecord, f"uas{k}")),
                )
            )
            continue
        slot = np.array([r.slot for r in rows])
        xy = np.array([[r.x_m, r.y_m] for r in rows])
        t = np.array([r.t_s for r in rows])
        err = np.full(len(rows), math.nan)
        if k in refs:
            ref = refs[k]
            idx = np.minimum(slot, len(ref.x_m) - 1)
            err = np.hypot(xy[:, 0] - np.asarray(ref.x_m)[idx], xy[:, 1] - np.asarray(ref.y_m)[idx])
        clearance = scenario.nfz_set.min_clearance_m(xy, t)
        near = np.flatnonzero(scenario.has_arrived(uas, xy))
        decoded = sum(1 for d in draws if d.decoded)
        last_commanded = max((d.slot for d in draws), default=None)  # its record's battery: after it
        end = next((r for r in rows if r.slot == last_commanded), rows[-1])
        dropped = counters.dropped() if counters is not None else {}
        out.append(
            UasSummary(
                uas_id=k,
                slots=len(rows),
                rmse_m=float(np.sqrt(np.mean(err**2))),
                max_error_m=float(np.max(err)),
                min_clearance_m=min(clearance.values(), default=math.inf),
                clearance_m=clearance,
                arrived=bool(near.size),
                arrival_time_s=float(t[near[0]]) if near.size else math.nan,
                lost=k in lost,
                commands_sent=sent.get(k, len(draws)),
                commands_decoded=decoded,
                decode_failures=len(draws) - decoded,
                mean_eps=float(np.mean([d.eps for d in draws])) if draws else math.nan,
                mean_harvested_power_w=float(np.mean([d.harvested_power_w for d in draws])) if draws else 0.0,
                harvested_energy_j=float(end.harvested_energy_j),
                battery_soc=float(end.battery_soc),
                dropped=dropped,
                fence=fence_counts(counters, run.records(FenceRecord, f"uas{k}")),
                peer_heartbeats=counters.peer_heartbeats if counters is not None else 0,
            )
        )
    if times.size:
        pct = {
            "p50": float(np.percentile(times, 50)),
            "p90": float(np.percentile(times, 90)),
            "p99": float(np.percentile(times, 99)),
            "max": float(np.max(times)),
        }
    else:  # no GCS log (a folder of vehicle logs, `lawn-swipt fleet`'s) or none of its slots: no times
        pct = dict.fromkeys(("p50", "p90", "p99", "max"), math.nan)
    files = {f.process: {"finished": f.finished, "messages": f.messages_read, "error": f.error} for f in run.files}
    return RunSummary(
        str(run_dir),
        run.finished,
        station.end_reason
        if station is not None
        else ("cut short (no GCS summary)" if has_gcs else "no GCS log (vehicle logs only: no reference, no RMSE)"),
        station.slots if station is not None else len(timing),
        tuple(out),
        pct,
        files,
        station.missed_deadlines if station is not None else 0,
        station.lockstep if station is not None else True,
        _gcs_dropped(station),
        {k: v for k, v in station.stale_estimate_slots.items() if v} if station is not None else {},
        {k: v for k, v in station.solver_failures.items() if v} if station is not None else {},
        dict(station.beamforming_slots) if station is not None else {},
        dict(station.slot_cpu_s) if station is not None else {},
        station.cpu_over_dt if station is not None else 0,
    )


def format_summary(s: RunSummary) -> str:
    """A human-readable table of the summary."""
    lines = [
        f"run {s.run_dir}: {s.slots} slots, {s.end_reason}" + ("" if s.finished else " (log cut short)"),
        " id  arrived  t_arr_s  rmse_m  max_err_m  min_clear_m  sent  decoded  fail  mean_eps   P^e_mean_W  E_harv_J  soc  lost",
    ]
    for u in s.uas:
        lines.append(
            f"{u.uas_id:3d}  {'yes' if u.arrived else 'no ':7s} {u.arrival_time_s:8.1f} {u.rmse_m:7.2f} "
            f"{u.max_error_m:10.2f} {u.min_clearance_m:12.2f} {u.commands_sent:5d} {u.commands_decoded:8d} "
            f"{u.decode_failures:5d} {u.mean_eps:9.2e} {u.mean_harvested_power_w:11.3e} "
            f"{u.harvested_energy_j:9.2e} {u.battery_soc:4.2f}  {'yes' if u.lost else 'no'}"
        )
    for u in s.uas:
        lines.append(format_fence(u.uas_id, u.fence))
    for u in s.uas:
        if u.dropped:
            lines.append(
                f"UAS {u.uas_id} dropped input: " + ", ".join(f"{k} {v}" for k, v in sorted(u.dropped.items()))
            )
    heard = [f"UAS {u.uas_id} {u.peer_heartbeats}" for u in s.uas if u.peer_heartbeats]
    if heard:
        lines.append("tool heartbeats heard (MAVProxy, QGC, MAVSDK; not dropped): " + ", ".join(heard))
    if s.gcs_dropped:
        lines.append("GCS dropped input: " + ", ".join(f"{k} {v}" for k, v in sorted(s.gcs_dropped.items())))
    if s.stale_estimates:
        lines.append(
            "GCS decided on stale estimates (no fresh position report): "
            + ", ".join(f"UAS {k} {v} slots" for k, v in sorted(s.stale_estimates.items()))
        )
    if s.solver_failures:
        lines.append(
            "GCS solver failures survived: " + ", ".join(f"{k} {v}" for k, v in sorted(s.solver_failures.items()))
        )
    if s.beamforming_slots:
        b = s.beamforming_slots
        lines.append(
            f"GCS beamforming: {b.get('certified', 0)} slots certified, {b.get('fallback', 0)} with a fallback "
            f"(Clarabel; above K=16 an uncertified split), {b.get('uncertified', 0)} uncertified (scheme without the dual solver, or a solver "
            f"failure); {b.get('dropped', 0)} dropped streams (exact test), {b.get('cut_short', 0)} cut short "
            f"by the slot budget, {b.get('deadline', 0)} past the slot's deadline (the safe decision flew)"
        )
    st = s.slot_time_s
    if math.isnan(st["p50"]):
        lines.append("GCS slot time: not recorded (no GCS timing in the logs)")
        return "\n".join(lines)
    lines.append(
        f"GCS slot time: p50 {st['p50'] * 1e3:.2f} ms, p90 {st['p90'] * 1e3:.2f} ms, "
        f"p99 {st['p99'] * 1e3:.2f} ms, max {st['max'] * 1e3:.2f} ms"
        + ("" if s.lockstep else f"; missed slot deadlines: {s.missed_deadlines}")
    )
    if s.slot_cpu_s:
        c = s.slot_cpu_s
        lines.append(
            f"GCS slot CPU (its own compute): p50 {c['p50'] * 1e3:.2f} ms, p99 {c['p99'] * 1e3:.2f} ms, "
            f"max {c['max'] * 1e3:.2f} ms; {s.cpu_over_dt} slots over dt"
        )
    return "\n".join(lines)
