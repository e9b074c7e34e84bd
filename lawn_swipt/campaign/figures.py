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


def _defaults(table: CampaignTable) -> tuple[float, float, dict[str, str]]:
    """dt, the D/l rate floor and each sweep's fixed-settings line, of the packaged scenario when
    the table's flights are all of it (else no settings line: they may differ per scenario)."""
    from gcs_bs.beamforming.sweep_plot import fixed_settings_text
    from protocol.mavlink import command_frame_bits
    from protocol.scenario_load import load_scenario

    sc = load_scenario(None)
    bits = command_frame_bits(False)
    default = not table.has("scenario") or set(table.col("scenario").astype(str).tolist()) <= {"default"}
    lines = {k: fixed_settings_text(k, sc, bits) if default else "" for k in ("pmax", "antennas", "threshold")}
    lines["flight"] = fixed_settings_text("none", sc, bits) if default else ""
    return sc.control.dt_s, bits / sc.link.blocklength, lines


def _fmt_ci(ci, scale: float = 1.0, unit: str = "") -> str:
    return f"{ci.estimate * scale:.4g} [{ci.low * scale:.4g}, {ci.high * scale:.4g}]{unit}"


def plot_table(table: CampaignTable, out: Path, seed: int = 0, reference: str = "exact") -> list[PlotResult]:
    """Every figure the table's rows give, written under ``out``."""
    from protocol.seeding import bootstrap_rng

    undrawn = ""
    if table.has("status"):
        done = table.col("status").astype(str) == "done"
        if table.has("scheme") and table.has("key"):
            # A scheme with jobs not done (a campaign still running, or failed jobs) is left out of
            # the slot figures, so it never restricts the others to its few slots; named in the title.
            names, keys = table.col("scheme").astype(str), table.col("key").astype(str)
            partial = []
            for s in dict.fromkeys(names[~done].tolist()):
                if s:
                    ok, total = len(set(keys[(names == s) & done].tolist())), len(set(keys[names == s].tolist()))
                    partial.append(f"{s} ({ok}/{total} jobs done)")
                    done &= names != s
            undrawn = f"; not drawn: {', '.join(partial)}" if partial else ""
        table = table.where(done)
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
    dt_s, floor, fixed = _defaults(slots)
    fixed = {k: v + undrawn for k, v in fixed.items()}
    if slots.has("control.dt_s"):
        dt_s = float(np.nanmedian(slots.col("control.dt_s").astype(float)))
    if slots.has("warm_start"):
        cold = ~_truthy(slots.col("warm_start"))
    else:  # the spec's option, from the campaign folder's manifest (default: warm, as the station)
        cold = np.full(len(slots), not bool(slots.option("warm_start", True)))
    if np.any(cold):
        png, csv_path = out / "convergence.png", out / "convergence.csv"
        summary = plot_convergence(slots.where(cold), png, csv_path, fixed["flight"])
        lines = tuple(f"{s}: AO iterations {_fmt_ci(ci)}, max {mx}" for s, (ci, mx) in summary.items())
        results.append(PlotResult(png, csv_path, lines))
    warm = slots.where(~cold)
    if len(warm):
        results += _warm_figures(warm, out, reference, dt_s, floor, fixed)
    fallbacks = _fallback_lines(slots)
    if fallbacks and results:  # printed with the last figure drawn from these slots
        last = results[-1]
        results[-1] = PlotResult(last.png, last.csv, last.lines + fallbacks)
    return results


def _warm_figures(
    warm: CampaignTable, out: Path, reference: str, dt_s: float, floor: float, fixed: dict[str, str]
) -> list[PlotResult]:
    """Figs. 7-9 for every swept key, or Fig. 6 when none is swept."""
    results: list[PlotResult] = []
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
        points = plot_value_sweep(view, ref, dt_s, png, csv_path, rate_floor=floor, subtitle=fixed[short])
        lines = tuple(
            f"{short} {p.x:g} {p.scheme}: energy/slot {_fmt_ci(p.harvest_w, dt_s * 1e6, ' uJ')}, served "
            f"{_fmt_ci(p.served)}, vs {ref} at equal served sets {_fmt_ci(p.ratio_equal)} on {p.n_equal}/{p.n_slots}"
            for p in points
        )
        results.append(PlotResult(png, csv_path, lines))
    if not swept:
        view = slot_view(warm, None)
        png, csv_path = out / "objective.png", out / "objective.csv"
        means = plot_objective(view, ref, png, csv_path, fixed["flight"])
        lines = tuple(
            f"{s}: mean normalised objective {_fmt_ci(m, unit=' 1/W')}, per-slot ratio to {ref} {_fmt_ci(r)}"
            for s, (m, r) in means.items()
        )
        results.append(PlotResult(png, csv_path, lines))
    return results


def _fallback_lines(slots: CampaignTable) -> tuple[str, ...]:
    """Per scheme, how many slots took the station's safe decision (their solver failed)."""
    if not slots.has("fallback"):
        return ()
    fb = slots.col("fallback").astype(float) > 0
    lines = []
    for s in dict.fromkeys(slots.col("scheme").tolist()):
        mine = slots.col("scheme") == s
        if np.any(fb & mine):
            lines.append(f"{s}: {int(np.sum(fb & mine))} of {int(np.sum(mine))} slots took the safe fallback decision")
    return tuple(lines)


def plot_campaign(source: str | Path, out: str | Path, seed: int = 0, reference: str = "exact") -> list[PlotResult]:
    """Read a collected table (file or campaign folder) and write its figures under ``out``."""
    return plot_table(read_table(source), Path(out), seed=seed, reference=reference)
