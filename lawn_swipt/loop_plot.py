"""Figures of ``lawn-swipt track``: flown paths over the references, and the RMSE CDF (Fig. 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lawn_swipt.loop import TrackResult
from protocol.scenario import Scenario

__all__ = ["plot_cdf", "plot_paths"]


def _figure(**kw):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, plt.subplots(**kw)


def plot_paths(scenario: Scenario, result: TrackResult, path: str | Path) -> None:
    """References (dashed), flown paths (solid) and NFZs (start and end positions) in the plane."""
    plt, (fig, (ax, ax_err)) = _figure(ncols=2, figsize=(12, 5.6), gridspec_kw={"width_ratios": [1.1, 1]})
    a = scenario.airspace
    t_end = max(float(t.t_s[-1]) for t in result.tracks)
    zones = scenario.nfz_set
    for m, zone in enumerate(scenario.nfz):
        c0 = zone.centre_at(0.0)
        c1 = zone.centre_at(t_end)
        ax.add_patch(plt.Circle(tuple(c0), zone.radius_m, color="tab:red", alpha=0.25 if zone.is_mobile else 0.4))
        if zone.is_mobile:
            ax.add_patch(plt.Circle(tuple(c1), zone.radius_m, color="tab:red", alpha=0.12, ls="--", fill=False))
            ax.annotate("", xy=tuple(c1), xytext=tuple(c0), arrowprops={"arrowstyle": "->", "color": "tab:red"})
        ax.text(c0[0], c0[1], zone.name, ha="center", va="center", fontsize=8)
        if zone.is_mobile:  # where the zone was when a UAS came closest to it: (clearance, time)
            best = min(
                (
                    (float(np.min(gap)), float(t.t_s[np.argmin(gap)]))
                    for t in result.tracks
                    for gap in [zones.clearance_m(t.state[:, :2], t.t_s)[:, m]]
                ),
                default=None,
            )
            if best is not None:
                cb = zone.centre_at(best[1])
                ax.add_patch(plt.Circle(tuple(cb), zone.radius_m, color="tab:red", fill=False, lw=1.2))
                ax.text(
                    cb[0],
                    cb[1] - zone.radius_m - 8,
                    f"{zone.name} @ {best[1]:.0f} s",
                    ha="center",
                    fontsize=7,
                    color="tab:red",
                )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, t in enumerate(result.tracks):
        col = colours[i % len(colours)]
        ax.plot(t.ref_state[:, 0], t.ref_state[:, 1], "--", color=col, lw=1.0)
        ax.plot(t.state[:, 0], t.state[:, 1], "-", color=col, lw=1.4, label=f"UAS {t.uas_id} (RMSE {t.rmse_m:.2f} m)")
        ax.plot(*t.state[0, :2], "o", color=col)
        err = np.hypot(t.state[:, 0] - t.ref_state[:, 0], t.state[:, 1] - t.ref_state[:, 1])
        ax_err.plot(t.t_s, err, color=col, label=f"UAS {t.uas_id}")
    dest = scenario.uas[0].destination_m
    ax.plot(*dest, "k*", ms=10)
    ax.set_xlim(a.x_min_m - 10, a.x_max_m + 10)
    ax.set_ylim(a.y_min_m - 10, a.y_max_m + 10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (east), m")
    ax.set_ylabel("y (north), m")
    ax.set_title(
        f"{result.label}: flown (solid) vs reference (dashed); NFZs filled at t=0,\n"
        f"outlined at the closest approach (solid) and at t={t_end:.0f} s (dashed)",
        fontsize=9,
    )
    ax.legend(fontsize=8, loc="upper left")
    ax_err.set_xlabel("time, s")
    ax_err.set_ylabel("position error |q - q_ref|, m")
    ax_err.set_title("tracking error (flown at slot n vs reference at slot n)", fontsize=9)
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_cdf(rmse_by_label: dict[str, np.ndarray], path: str | Path, subtitle: str = "") -> None:
    """Empirical CDF of the per-UAS RMSE for each controller."""
    plt, (fig, ax) = _figure(figsize=(6.4, 4.6))
    for label, values in rmse_by_label.items():
        v = np.sort(np.asarray(values))
        y = np.arange(1, v.size + 1) / v.size
        ax.step(np.r_[v[0], v], np.r_[0.0, y], where="post", label=f"{label} (median {np.median(v):.2f} m)")
    ax.set_xscale("log")  # a few runs with large errors would otherwise squash the bulk
    ax.set_xlabel("RMSE of position to the reference, m (log scale)")
    ax.set_ylabel("CDF")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=9, loc="lower right")
    ax.set_title("Tracking RMSE (Fig. 4)" + (f"\n{subtitle}" if subtitle else ""), fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
