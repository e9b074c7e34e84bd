"""Figs. 5-9 from the slot rows of a campaign table, with 95 % confidence intervals.

- Figs. 7-9 (harvest vs Pmax / Nt / SE threshold): three panels over the same slots for every
  scheme: the mean harvested energy per slot, the harvest relative to the reference scheme on
  only the slots where both serve the same UAS set (so no scheme wins by serving fewer), and
  the mean number of UAS served. Intervals: t over per-flight slot means (one flight: over its
  slots); see :mod:`lawn_swipt.campaign.figstats`.
- Fig. 6: the normalised objective per slot along the flight (mean over flights, band when
  there are several), and the served count.
- Fig. 5: the AO's harvest after each iteration from a cold start, as a fraction of the slot's
  final value and absolute, mean over slots with a band.
"""

from __future__ import annotations

import csv
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from lawn_swipt.campaign.figstats import CI_LEVEL, MeanCI, cluster_t_interval, padded_histories
from lawn_swipt.campaign.figtable import CampaignTable, split_floats
from lawn_swipt.campaign.sweep_points import PointStats, SlotView, flight_labels, point_stats

__all__ = ["AXES", "MIN_EQUAL_SLOTS", "plot_convergence", "plot_objective", "plot_value_sweep", "style"]

#: Swept scenario keys: (short name, figure, axis label).
AXES: dict[str, tuple[str, str, str]] = {
    "base_station.pmax_dbm": ("pmax", "Fig. 7", "$P_{max}$ (dBm)"),
    "base_station.n_antennas": ("antennas", "Fig. 8", "transmit antennas $N_t$"),
    "link.se_threshold_bps_hz": ("threshold", "Fig. 9", "SE threshold (bit/s/Hz)"),
}

#: Fewest slots with the reference's served set for a ratio point to be drawn.
MIN_EQUAL_SLOTS: int = 5

_COLOURS = {"exact": "tab:blue", "paper": "tab:orange", "fairness": "tab:green", "mrt": "tab:red"}
_COLOURS["random-ps"] = "tab:purple"
_MARKERS = {"exact": "o", "paper": "s", "fairness": "d", "mrt": "^", "random-ps": "v"}


def style(scheme: str) -> dict[str, Any]:
    """Colour, marker and label of a scheme, the same in every figure."""
    return {"color": _COLOURS.get(scheme, "k"), "marker": _MARKERS.get(scheme, "x"), "label": scheme}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(cis: list[MeanCI], scale: float) -> tuple[np.ndarray, np.ndarray]:
    est = np.array([c.estimate for c in cis]) * scale
    lo = np.array([c.low for c in cis]) * scale
    hi = np.array([c.high for c in cis]) * scale
    return est, np.vstack([np.nan_to_num(est - lo), np.nan_to_num(hi - est)])


def _finish(fig: Any, title: str, note: str, png: Path, subtitle: str = "") -> None:
    if subtitle:
        title += "\n" + textwrap.fill(subtitle, width=110 if fig.get_figwidth() > 9 else 80)
    fig.suptitle(title, fontsize=10)
    fig.text(0.99, 0.005, note, ha="right", va="bottom", fontsize=7, color="dimgrey")
    fig.tight_layout(rect=(0, 0.025, 1, 1))
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    _plt().close(fig)


def _write_points(points: list[PointStats], x_short: str, reference: str, path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [x_short, "scheme", "n_slots", "n_flights"]
            + [f"{a}_{b}" for a in ("sum_harvest_w", "served") for b in ("mean", "ci_low", "ci_high")]
            + [f"ratio_to_{reference}_equal_set_{b}" for b in ("mean", "ci_low", "ci_high")]
            + ["n_equal_set_slots"]
            + [f"sum_harvest_w_all_equal_{b}" for b in ("mean", "ci_low", "ci_high")]
            + ["n_all_equal_slots"]
        )
        for p in points:
            cis = (p.harvest_w, p.served, p.ratio_equal)
            w.writerow(
                [f"{p.x:g}", p.scheme, p.n_slots, p.n_flights]
                + [f"{v:.9g}" for c in cis for v in (c.estimate, c.low, c.high)]
                + [p.n_equal]
                + [f"{v:.9g}" for v in (p.harvest_all_equal_w.estimate, p.harvest_all_equal_w.low)]
                + [f"{p.harvest_all_equal_w.high:.9g}", p.n_all_equal]
            )


def plot_value_sweep(
    view: SlotView,
    reference: str,
    dt_s: float,
    png: Path,
    csv_path: Path,
    rate_floor: float | None = None,
    subtitle: str = "",
) -> list[PointStats]:
    """Figs. 7-9: harvest; harvest relative to ``reference`` at equal served sets, and on how
    many slots the sets were equal; served count."""
    assert view.x_name is not None
    short, fig_no, xlabel = AXES.get(view.x_name, (view.x_name, "Fig.", view.x_name))
    points = point_stats(view, reference)
    plt = _plt()
    fig, (top, mid, share, bottom) = plt.subplots(
        4, 1, figsize=(7.6, 10.0), dpi=100, sharex=True, gridspec_kw={"height_ratios": [2.2, 1.7, 0.9, 1.0]}
    )
    schemes = list(dict.fromkeys(p.scheme for p in points))
    xs = np.array(view.xs())
    span = float(np.ptp(xs)) if xs.size > 1 else 1.0
    k = int(np.nanmax(view.table.col("served"))) if len(view.table) else 1
    energies, ratios = [], [np.ones(1)]
    for i, s in enumerate(schemes):
        mine = [p for p in points if p.scheme == s]
        x = np.array([p.x for p in mine]) + span * 0.008 * (i - (len(schemes) - 1) / 2)
        st = style(s)
        e, e_err = _err([p.harvest_w for p in mine], dt_s * 1e6)
        energies.append(e)
        top.errorbar(x, e, yerr=e_err, capsize=2, markersize=4, **st)
        if s != reference:
            r, r_err = _err([p.ratio_equal for p in mine], 1.0)
            few = np.array([p.n_equal < MIN_EQUAL_SLOTS for p in mine])
            r[few] = np.nan  # too few comparable slots for a ratio (the share panel shows how few)
            ratios.append(r)
            mid.errorbar(x, r, yerr=r_err, capsize=2, markersize=4, **st)
            frac = np.array([p.n_equal / p.n_slots if p.n_slots else np.nan for p in mine])
            share.plot(x, frac, markersize=4, linewidth=1, **st)
        srv, srv_err = _err([p.served for p in mine], 1.0)
        bottom.errorbar(x, srv, yerr=srv_err, capsize=2, markersize=4, linewidth=1, **st)
    est = np.concatenate(energies) if energies else np.zeros(0)
    est = est[np.isfinite(est) & (est > 0)]
    if est.size and est.max() / est.min() > 10.0:
        top.set_yscale("log")
        top.set_ylim(est.min() / 4.0, est.max() * 3.0)  # a wide lower CI bar must not squash the means
    else:
        top.set_ylim(bottom=0.0)  # a harvest is >= 0: a t bar below 0 is clipped at the axis
    top.set_ylabel(f"harvested energy per slot\n(µJ, dt = {dt_s:g} s), all slots")
    top.legend(fontsize=8, ncol=min(len(schemes), 5), loc="best")
    mid.axhline(1.0, color=style(reference)["color"], linewidth=1, linestyle="--")
    r_all = np.concatenate(ratios)
    r_all = r_all[np.isfinite(r_all)]
    pad = 0.1 * max(float(np.ptp(r_all)), 0.2)
    mid.set_ylim(float(r_all.min()) - pad, float(r_all.max()) + pad)  # a wide bar is clipped, not the means
    mid.set_ylabel(f"harvest / {reference}'s on\nslots serving the same\nUAS set as {reference}")
    share.set_ylabel(f"share of slots,\nsame set as {reference}")
    share.set_ylim(-0.05, 1.05)
    bottom.set_ylabel("UAS served\nper slot")
    bottom.set_ylim(-0.1, k + 0.3)
    bottom.set_yticks(range(k + 1))
    bottom.set_xlabel(xlabel)
    if short == "antennas":
        bottom.set_xticks(xs)
    if rate_floor is not None and short == "threshold":
        for ax in (top, mid, share, bottom):
            ax.axvline(rate_floor, color="grey", linestyle=":", linewidth=1)
    for ax in (top, mid, share, bottom):
        ax.grid(True, which="both", alpha=0.3)
    n_slots = min((p.n_slots for p in points), default=0)
    n_flights = max((p.n_flights for p in points), default=0)
    over = "over per-flight means" if n_flights > 1 else "over slots"
    note = (
        f"{n_slots}+ slots from {n_flights} flight(s) per point, the same slots for every scheme; "
        f"bars: {CI_LEVEL:.0%} t interval ({over}); ratios need >= {MIN_EQUAL_SLOTS} comparable slots"
    )
    _finish(fig, f"{fig_no}: harvested energy vs {xlabel}", note, png, subtitle)
    _write_points(points, short, reference, csv_path)
    return points


def plot_objective(
    view: SlotView, reference: str, png: Path, csv_path: Path, subtitle: str = ""
) -> dict[str, tuple[MeanCI, MeanCI]]:
    """Fig. 6: the normalised objective per slot (mean over flights) and the served count; per
    scheme the flight mean and the mean per-slot ratio to ``reference``'s objective (paired)."""
    table = view.table
    table.require(("objective_per_w",), "Fig. 6 (objective over the flight)")
    t_col = table.col("t_s").astype(float) if table.has("t_s") else None
    plt = _plt()
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(7.4, 6.4), dpi=100, sharex=True, gridspec_kw={"height_ratios": [3.0, 1.0]}
    )
    keys = sorted(
        set.intersection(*(set(d) for d in view.rows.values())) if view.rows else set(), key=lambda k: (k[2], k[1])
    )
    means: dict[str, tuple[MeanCI, MeanCI]] = {}
    obj = table.col("objective_per_w").astype(float)
    ref = reference if reference in view.rows else view.schemes[0]
    ref_obj = obj[[view.rows[ref][k] for k in keys]]
    rows = []
    slots = sorted({k[2] for k in keys})
    k_max = int(np.nanmax(table.col("served"))) if len(table) else 1
    n_flights = len({k[1] for k in keys})
    for i, s in enumerate(view.schemes):
        st = style(s)
        idx = [view.rows[s][k] for k in keys]
        flights = [k[1] for k in keys]
        means[s] = (cluster_t_interval(obj[idx], flights), cluster_t_interval(obj[idx] / ref_obj, flights))
        per_slot = [[view.rows[s][k] for k in keys if k[2] == n] for n in slots]
        t = np.array([np.mean(t_col[ix]) if t_col is not None else n for n, ix in zip(slots, per_slot, strict=True)])
        cis = [cluster_t_interval(obj[ix], [str(j) for j in ix]) for ix in per_slot]
        est = np.array([c.estimate for c in cis])
        m, r = means[s]
        top.plot(t, est, linewidth=1, markersize=2, color=st["color"], marker=st["marker"])
        ratio = "" if s == ref else f"; / {ref}'s {r.estimate:.3f} [{r.low:.3f}, {r.high:.3f}]"
        top.plot([], [], color=st["color"], marker=st["marker"], label=f"{s}: {m.text()} 1/W{ratio}")
        if n_flights > 1:
            top.fill_between(t, [c.low for c in cis], [c.high for c in cis], color=st["color"], alpha=0.15, lw=0)
        served = np.array([np.mean(table.col("served")[ix].astype(float)) for ix in per_slot])
        bottom.step(t, served + 0.06 * (i - (len(view.schemes) - 1) / 2), where="mid", color=st["color"], lw=1)
        rows += [
            (s, n, f"{tt:.2f}", f"{c.estimate:.9g}", f"{c.low:.9g}", f"{c.high:.9g}", f"{sv:.4f}", c.n)
            for n, tt, c, sv in zip(slots, t, cis, served, strict=True)
        ]
    top.set_yscale("log")
    top.set_ylabel(r"$\sum \ell_k / \sum P^e_k$ (1/W)")
    # Headroom above the curves (log axis) for the legend, so it covers none of them.
    lo_y, hi_y = top.get_ylim()
    top.set_ylim(lo_y, hi_y * (hi_y / lo_y) ** 0.6)
    top.legend(
        fontsize=7,
        loc="upper center",
        title=f"flight mean [{CI_LEVEL:.0%} CI]; mean per-slot ratio to {ref} (paired)",
        title_fontsize=7,
    )
    bottom.set_ylabel("UAS served")
    bottom.set_ylim(-0.3, k_max + 0.4)
    bottom.set_yticks(range(k_max + 1))
    bottom.set_xlabel("flight time (s)")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    band = f"band: {CI_LEVEL:.0%} t interval over flights per slot; " if n_flights > 1 else ""
    note = (
        f"{len(slots)} slots x {n_flights} flight(s), the same slots for every scheme; {band}"
        f"legend CI: t over {'per-flight means' if n_flights > 1 else 'slots'}"
    )
    _finish(fig, "Fig. 6: normalised objective along the flight (lower is better)", note, png, subtitle)
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scheme", "slot", "t_s", "objective_mean", "ci_low", "ci_high", "served_mean", "n_flights"])
        w.writerows(rows)
    return means


def plot_convergence(
    table: CampaignTable, png: Path, csv_path: Path, subtitle: str = ""
) -> dict[str, tuple[MeanCI, int]]:
    """Fig. 5: mean (with band) of each slot's harvest after every AO iteration, cold starts."""
    table.require(("scheme", "seed", "history_w"), "Fig. 5 (convergence)")
    flights = flight_labels(table)
    schemes = list(dict.fromkeys(table.col("scheme").tolist()))
    plt = _plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.4, 4.6), dpi=100)
    longest, rows, summary = 1, [], {}
    for s in schemes:
        m = table.col("scheme") == s
        hist = [split_floats(h) for h in table.col("history_w")[m]]
        fl = flights[m]
        absolute = padded_histories(hist)
        frac = padded_histories(hist, normalise=True)
        if absolute.size == 0:
            continue
        its = np.array([len(h) for h in hist if len(h)])
        summary[s] = (cluster_t_interval(its, fl[[bool(len(h)) for h in hist]]), int(its.max()))
        st = style(s)
        longest = max(longest, absolute.shape[1])
        it = np.arange(1, absolute.shape[1] + 1)
        keep_fl = fl[[bool(len(h)) for h in hist]]
        a_ci = [cluster_t_interval(absolute[:, j], keep_fl) for j in range(absolute.shape[1])]
        f_ci = [cluster_t_interval(frac[:, j], keep_fl) for j in range(frac.shape[1])]
        for ax, cis, scale in ((left, a_ci, 1e6), (right, f_ci, 1.0)):
            est = np.array([c.estimate for c in cis]) * scale
            ax.plot(it, est, markersize=3, color=st["color"], marker=st["marker"])
            ax.fill_between(
                it, [c.low * scale for c in cis], [c.high * scale for c in cis], color=st["color"], alpha=0.15, lw=0
            )
        mean_it = summary[s][0]
        right.plot(
            [],
            [],
            color=st["color"],
            marker=st["marker"],
            label=f"{s}: {mean_it.estimate:.1f} [{mean_it.low:.1f}, {mean_it.high:.1f}] it, max {summary[s][1]}",
        )
        rows += [
            (
                s,
                j + 1,
                f"{a.estimate:.9g}",
                f"{a.low:.9g}",
                f"{a.high:.9g}",
                f"{f.estimate:.9g}",
                f"{f.low:.9g}",
                f"{f.high:.9g}",
                a.n,
            )
            for j, (a, f) in enumerate(zip(a_ci, f_ci, strict=True))
        ]
    left.set_title("mean over slots (the paper's Fig. 5)", fontsize=9)
    left.set_ylabel("harvested power, sum over UAS (µW)")
    right.set_title("mean over slots of each slot's fraction of its final value", fontsize=9)
    right.set_ylabel("fraction of the final harvest")
    right.legend(fontsize=7, loc="lower right", title=f"AO iterations: mean [{CI_LEVEL:.0%} CI]", title_fontsize=7)
    for ax in (left, right):
        ax.set_xlabel("AO iteration")
        ax.set_xticks(range(0, longest + 1, 2 if longest <= 20 else 5))
        ax.axvline(10, color="grey", linestyle=":", linewidth=1)
        ax.grid(True, alpha=0.3)
    n_rows = int(np.sum(table.col("scheme") == schemes[0])) if schemes else 0
    n_fl = len(set(flights.tolist()))
    note = (
        f"{n_rows} slots x scheme, {n_fl} flight(s), cold start every slot; a finished slot holds its value; "
        f"bands: {CI_LEVEL:.0%} t interval ({'over per-flight means' if n_fl > 1 else 'over slots'})"
    )
    _finish(fig, "Fig. 5: AO convergence, sum of harvested power after each iteration", note, png, subtitle)
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "scheme",
                "iteration",
                "harvest_w_mean",
                "ci_low",
                "ci_high",
                "fraction_mean",
                "fraction_ci_low",
                "fraction_ci_high",
                "n",
            ]
        )
        w.writerows(rows)
    return summary
