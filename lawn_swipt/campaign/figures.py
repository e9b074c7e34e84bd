"""``lawn-swipt campaign plot``: the paper's Figs. 4-9 from a collected campaign table.

Which figures a table gives follows from its rows: ``track`` rows give Fig. 4; slot rows solved
from a cold start (``warm_start`` false) give Fig. 5; warm slot rows give Figs. 7-9 for each
swept key of :data:`figures_sweep.AXES` with more than one value, and Fig. 6 when no key is
swept. File names are those of ``docs/figures`` (PNG + CSV of what is drawn).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lawn_swipt.campaign.figtable import CampaignTable, read_table
from lawn_swipt.campaign.figures_sweep import AXES, plot_convergence, plot_objective, plot_value_sweep
from lawn_swipt.campaign.figures_track import plot_rmse_cdf, rmse_summaries
from lawn_swipt.campaign.sweep_points import slot_view
from lawn_swipt.errors import UsageError

__all__ = ["PlotResult", "plot_campaign", "plot_table"]

_TRACK_KINDS = ("track",)
_SLOT_KINDS = ("slot-sweep", "slot_sweep", "sweep")


@dataclass(frozen=True)
class PlotResult:
    """One figure written: its PNG, its CSV, and the summary lines printed for it."""

    png: Path
    csv: Path
    lines: tuple[str, ...]


def _truthy(col: np.ndarray) -> np.ndarray:
    if col.dtype.kind == "f":
        return col != 0
    return np.isin(np.char.lower(col.astype(str)), ("true", "1", "yes"))


def _rows_of(table: CampaignTable, kinds: tuple[str, ...], needed: tuple[str, ...]) -> CampaignTable | None:
    if table.has("kind"):
        sub = table.where(np.isin(table.col("kind").astype(str), kinds))
        return sub if len(sub) else None
    return table if table.has(*needed) else None


def _defaults() -> tuple[float, float]:
    """dt and the D/l rate floor of the packaged scenario (the sweeps' fixed settings)."""
    from protocol.mavlink import command_frame_bits
    from protocol.scenario_load import load_scenario

    sc = load_scenario(None)
    return sc.control.dt_s, command_frame_bits(False) / sc.link.blocklength


def _fmt_ci(ci, scale: float = 1.0, unit: str = "") -> str:
    return f"{ci.estimate * scale:.4g} [{ci.low * scale:.4g}, {ci.high * scale:.4g}]{unit}"


def plot_table(table: CampaignTable, out: Path, seed: int = 0, reference: str = "exact") -> list[PlotResult]:
    """Every figure the table's rows give, written under ``out``."""
    from protocol.seeding import bootstrap_rng

    if table.has("status"):
        table = table.where(table.col("status").astype(str) == "done")
    results: list[PlotResult] = []
    track = _rows_of(table, _TRACK_KINDS, ("controller", "rmse_m"))
    slots = _rows_of(table, _SLOT_KINDS, ("scheme", "sum_harvest_w"))
    if track is None and slots is None:
        raise UsageError(
            f"{table.source}: no track rows (controller, rmse_m) and no slot rows (scheme, sum_harvest_w) to plot"
        )
    out.mkdir(parents=True, exist_ok=True)
    if track is not None:
        sums = rmse_summaries(track, bootstrap_rng(seed))
        png, csv_path = out / "fig4_rmse_cdf.png", out / "fig4_rmse_cdf.csv"
        n_seeds = max(s.n_seeds for s in sums)
        plot_rmse_cdf(sums, png, csv_path, f"{n_seeds} seeds, {sums[0].rmse_m.size // max(n_seeds, 1)} UAS per seed")
        lines = tuple(
            f"{s.controller}: median RMSE {_fmt_ci(s.median, unit=' m')}, mean {_fmt_ci(s.mean, unit=' m')} "
            f"({s.rmse_m.size} UAS flights, {s.n_seeds} seeds)"
            for s in sums
        )
        results.append(PlotResult(png, csv_path, lines))
    if slots is None:
        return results
    dt_s, floor = _defaults()
    if slots.has("control.dt_s"):
        dt_s = float(np.nanmedian(slots.col("control.dt_s").astype(float)))
    if slots.has("warm_start"):
        cold = ~_truthy(slots.col("warm_start"))
    else:  # the spec's option, from the campaign folder's manifest (default: warm, as the station)
        cold = np.full(len(slots), not bool(slots.option("warm_start", True)))
    if np.any(cold):
        png, csv_path = out / "convergence.png", out / "convergence.csv"
        summary = plot_convergence(slots.where(cold), png, csv_path)
        lines = tuple(f"{s}: AO iterations {_fmt_ci(ci)}, max {mx}" for s, (ci, mx) in summary.items())
        results.append(PlotResult(png, csv_path, lines))
    warm = slots.where(~cold)
    if not len(warm):
        return results
    schemes = list(dict.fromkeys(warm.col("scheme").tolist()))
    ref = reference if reference in schemes else schemes[0]
    swept = [k for k in AXES if warm.has(k) and len(warm.distinct(k)) > 1]
    for key in swept:
        rest = [o for o in AXES if o != key and warm.has(o)]
        keep = np.ones(len(warm), dtype=bool)
        for o in rest:  # the other keys at their most common value (one sweep of a combined table)
            values, counts = np.unique(warm.col(o), return_counts=True)
            keep &= warm.col(o) == values[np.argmax(counts)]
        view = slot_view(warm.where(keep), key)
        short = AXES[key][0]
        png, csv_path = out / f"{short}.png", out / f"{short}.csv"
        points = plot_value_sweep(view, ref, dt_s, png, csv_path, rate_floor=floor)
        lines = tuple(
            f"{short} {p.x:g} {p.scheme}: energy/slot {_fmt_ci(p.harvest_w, dt_s * 1e6, ' uJ')}, served "
            f"{_fmt_ci(p.served)}, vs {ref} at equal served sets {_fmt_ci(p.ratio_equal)} on {p.n_equal}/{p.n_slots}"
            for p in points
        )
        results.append(PlotResult(png, csv_path, lines))
    if not swept:
        view = slot_view(warm, None)
        png, csv_path = out / "objective.png", out / "objective.csv"
        means = plot_objective(view, png, csv_path)
        lines = tuple(f"{s}: mean normalised objective {_fmt_ci(m, unit=' 1/W')}" for s, m in means.items())
        results.append(PlotResult(png, csv_path, lines))
    return results


def plot_campaign(source: str | Path, out: str | Path, seed: int = 0, reference: str = "exact") -> list[PlotResult]:
    """Read a collected table (file or campaign folder) and write its figures under ``out``."""
    return plot_table(read_table(source), Path(out), seed=seed, reference=reference)
