"""The figures of a stressed corpus (:mod:`lawn_swipt.stress`): counted, and printed as one table.

References are counted once per scenario (they do not depend on the flight seed or link);
flights once per UAS, flight seed, link and mode (``track`` in process, ``sitl``). An entry is
a negative clearance to a zone's physical radius at that zone's position at the time (the margin
may be used); a hold entry is one during slots flown without a command (SITL only: the in-process
loop has no failsafe). Every miss (a flight that never came within the arrival radius) and
every refused scenario is listed with its one-line reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lawn_swipt.stress import FlightOutcome, ScenarioResult

__all__ = ["FlightFigures", "ReferenceFigures", "flight_figures", "format_table", "reference_figures_of"]


@dataclass(frozen=True)
class ReferenceFigures:
    """The planned references of the planned scenarios."""

    scenarios: int
    references: int
    into_nfz: int  # clearance to the physical edge < 0
    into_margin: int  # gap to radius + margin < 0 (includes into_nfz)
    not_arrived: int
    clearance_m: tuple[float, float, float]  # min, p5, median of each reference's clearance to the edge
    ratio: tuple[float, float]  # median, max of duration / straight-line time


@dataclass(frozen=True)
class FlightFigures:
    """The flights of one mode and link."""

    mode: str
    link: str
    flights: int  # UAS flights
    entries: int
    deepest_m: float  # deepest entry (positive metres); 0 with none
    hold_entries: int
    hold_slots: int
    arrived: int
    lost_commands: int
    clearance_m: tuple[float, float, float]  # min, p5, median of each flight's clearance


def _spread(values: Sequence[float]) -> tuple[float, float, float]:
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if not v.size:
        return (math.nan, math.nan, math.nan)
    return (float(v.min()), float(np.percentile(v, 5)), float(np.median(v)))


def reference_figures_of(results: Sequence[ScenarioResult]) -> ReferenceFigures:
    """The reference figures over every planned scenario."""
    planned = [r for r in results if not r.refused]
    refs = [ref for r in planned for ref in r.references]
    ratios = np.array([ref.duration_ratio for ref in refs if math.isfinite(ref.duration_ratio)], dtype=float)
    return ReferenceFigures(
        len(planned),
        len(refs),
        sum(ref.min_edge_m < 0.0 for ref in refs),
        sum(ref.min_margin_m < 0.0 for ref in refs),
        sum(not ref.arrived for ref in refs),
        _spread([ref.min_edge_m for ref in refs]),
        (float(np.median(ratios)), float(ratios.max())) if ratios.size else (math.nan, math.nan),
    )


def _flights(results: Sequence[ScenarioResult], mode: str, link: str) -> list[tuple[int, int, FlightOutcome]]:
    """(scenario seed, flight seed, outcome) of every UAS flight of ``mode`` and ``link``."""
    return [
        (r.seed, f.flight_seed, u)
        for r in results
        for f in r.flights
        if f.mode == mode and f.link == link
        for u in f.uas
    ]


def flight_figures(results: Sequence[ScenarioResult]) -> list[FlightFigures]:
    """Per (mode, link) that was flown, in the order track lossless, track lossy, sitl lossless, sitl lossy."""
    kinds = sorted({(f.mode, f.link) for r in results for f in r.flights}, key=lambda k: (k[0] != "track", k[1]))
    out = []
    for mode, link in kinds:
        rows = [u for _, _, u in _flights(results, mode, link)]
        entries = [u.min_clearance_m for u in rows if u.min_clearance_m < 0.0]
        out.append(
            FlightFigures(
                mode,
                link,
                len(rows),
                len(entries),
                -min(entries) if entries else 0.0,
                sum(u.hold_min_clearance_m < 0.0 for u in rows),
                sum(u.hold_slots for u in rows),
                sum(u.arrived for u in rows),
                sum(u.lost_commands for u in rows),
                _spread([u.min_clearance_m for u in rows]),
            )
        )
    return out


def _m(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x:.2f}"


def format_table(results: Sequence[ScenarioResult], title: str) -> str:
    """The corpus's figures: references, flights per mode and link, then every entry, miss and refusal."""
    ref = reference_figures_of(results)
    refused = [r for r in results if r.refused]
    lines = [
        title,
        f"scenarios {len(results)}: planned {ref.scenarios}, refused {len(refused)}",
        f"references {ref.references}: into an NFZ {ref.into_nfz}, into a margin {ref.into_margin}, "
        f"not arriving {ref.not_arrived}; clearance to the edge [m] min {_m(ref.clearance_m[0])} "
        f"p5 {_m(ref.clearance_m[1])} median {_m(ref.clearance_m[2])}; duration / straight line "
        f"median x{ref.ratio[0]:.2f} max x{ref.ratio[1]:.2f}",
        "",
        f"{'flights':<15} {'UAS':>6} {'entries':>8} {'deepest m':>10} {'hold entries':>13} {'arrived':>15} "
        f"{'clear min':>10} {'p5':>7} {'median':>7} {'lost cmds':>10}",
    ]
    figures = flight_figures(results)
    for f in figures:
        rate = f"{f.arrived}/{f.flights} {100.0 * f.arrived / f.flights:.1f}%" if f.flights else "-"
        hold = f"{f.hold_entries} ({f.hold_slots} sl)" if f.mode == "sitl" else "n/a"
        lines.append(
            f"{f.mode + ' ' + f.link:<15} {f.flights:>6} {f.entries:>8} {f.deepest_m:>10.2f} {hold:>13} {rate:>15} "
            f"{_m(f.clearance_m[0]):>10} {_m(f.clearance_m[1]):>7} {_m(f.clearance_m[2]):>7} {f.lost_commands:>10}"
        )
    for r in results:
        for ro in r.references:
            if ro.min_edge_m < 0.0:
                lines.append(
                    f"reference into an NFZ: scenario {r.seed} UAS {ro.uas_id}: {-ro.min_edge_m:.2f} m into "
                    f"{ro.zone} at t = {ro.t_s:.1f} s"
                )
    for f in figures:
        for seed, j, u in _flights(results, f.mode, f.link):
            tag = f"{f.mode} {f.link}, flight seed {j}"
            if u.min_clearance_m < 0.0:
                lines.append(f"entry: scenario {seed} UAS {u.uas_id} ({tag}): {-u.min_clearance_m:.2f} m into {u.zone}")
            if u.hold_min_clearance_m < 0.0:
                lines.append(f"hold entry: scenario {seed} UAS {u.uas_id} ({tag}): {-u.hold_min_clearance_m:.2f} m")
            if u.miss:
                lines.append(f"miss: scenario {seed} UAS {u.uas_id} ({tag}): {u.miss}")
    for r in refused:
        lines.append(f"refused: scenario {r.seed}: {r.refused}")
    return "\n".join(lines)
