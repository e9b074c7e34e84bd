"""Fig. 4 from a campaign table: the RMSE CDF per controller over seeds, with its DKW band.

Each curve is the empirical CDF of the per-UAS RMSE of every (seed, UAS) of a controller; the
shaded band is the 95 % Dvoretzky-Kiefer-Wolfowitz band (simultaneous over the curve, for iid
values); the legend's median carries a percentile bootstrap interval over seeds (a seed's UAS
are resampled together), drawn from a Generator seeded by the caller.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lawn_swipt.campaign.figstats import CI_LEVEL, MeanCI, bootstrap_ci, dkw_halfwidth, ecdf
from lawn_swipt.campaign.figtable import CampaignTable

__all__ = ["TRACK_COLUMNS", "RmseSummary", "plot_rmse_cdf", "rmse_summaries"]

#: Columns Fig. 4 reads.
TRACK_COLUMNS: tuple[str, ...] = ("seed", "controller", "rmse_m")


@dataclass(frozen=True)
class RmseSummary:
    """One controller's RMSE sample: the values, how many seeds, the median and mean with CIs."""

    controller: str
    rmse_m: np.ndarray
    n_seeds: int
    median: MeanCI
    mean: MeanCI
    dkw: float


def rmse_summaries(table: CampaignTable, rng: np.random.Generator) -> list[RmseSummary]:
    """Per controller (in table order): the RMSE values over the seeds every controller has,
    with bootstrap CIs over seeds."""
    table.require(TRACK_COLUMNS, "Fig. 4 (RMSE CDF)")
    seeds = table.col("seed")
    ctrl = table.col("controller")
    rmse = table.col("rmse_m").astype(float)
    labels = list(dict.fromkeys(ctrl.tolist()))
    # Only the seeds every controller flew (common random numbers: the same entries and wind).
    common = (
        set.intersection(*({s for s, c in zip(seeds.tolist(), ctrl.tolist(), strict=True) if c == k} for k in labels))
        if labels
        else set()
    )
    same = np.isin(seeds, sorted(common))
    out = []
    for c in labels:
        m = (ctrl == c) & np.isfinite(rmse) & same
        v, s = rmse[m], seeds[m]
        out.append(
            RmseSummary(
                str(c),
                np.sort(v),
                len(set(s.tolist())),
                bootstrap_ci(v, np.median, rng, clusters=s),
                bootstrap_ci(v, np.mean, rng, clusters=s),
                dkw_halfwidth(int(v.size)),
            )
        )
    return out


def plot_rmse_cdf(summaries: list[RmseSummary], png: Path, csv_path: Path, subtitle: str = "") -> None:
    """The CDF figure (PNG) and its table (CSV: controller, rmse_m, cdf, band low / high)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(7.0, 5.0), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    rows = []
    for i, s in enumerate(summaries):
        v, y = ecdf(s.rmse_m)
        lo, hi = np.clip(y - s.dkw, 0, 1), np.clip(y + s.dkw, 0, 1)
        col = colours[i % len(colours)]
        label = f"{s.controller}: {s.median.estimate:.3f} m [{s.median.low:.3f}, {s.median.high:.3f}]"
        ax.step(np.r_[v[0], v], np.r_[0.0, y], where="post", color=col, label=label, lw=1.5)
        ax.fill_between(v, lo, hi, step="post", color=col, alpha=0.07, lw=0)
        for edge in (lo, hi):  # the band's edges, thin, so four overlapping bands stay readable
            ax.step(v, edge, where="post", color=col, lw=0.6, ls=":")
        rows += [
            (s.controller, f"{a:.6f}", f"{b:.6f}", f"{c:.6f}", f"{d:.6f}")
            for a, b, c, d in zip(v, y, lo, hi, strict=True)
        ]
    ax.set_xscale("log")  # a few runs with large errors would otherwise squash the bulk
    ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_locator(matplotlib.ticker.LogLocator(base=10.0, subs=(2.0, 3.0, 5.0)))
    ax.xaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.tick_params(axis="x", which="both", labelsize=8)
    ax.set_xlabel("RMSE of position to the reference, m (log scale)")
    ax.set_ylabel("CDF")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3, which="both")
    ax.legend(
        fontsize=8, loc="lower right", title=f"median RMSE [{CI_LEVEL:.0%} bootstrap CI over seeds]", title_fontsize=8
    )
    n = max((s.rmse_m.size for s in summaries), default=0)
    title = f"Fig. 4: tracking RMSE CDF; dotted: {CI_LEVEL:.0%} DKW band (n = {n} UAS flights per controller)"
    ax.set_title(title + (f"\n{subtitle}" if subtitle else ""), fontsize=9)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "rmse_m", "cdf", "dkw_low", "dkw_high"])
        w.writerows(rows)
