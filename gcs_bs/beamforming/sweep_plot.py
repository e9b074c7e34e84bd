"""Figures of the sweeps (paper Figs. 5-9) as PNG, from the sweep rows (``lawn-swipt sweep``:
one per (x, scheme) with the per-slot arrays of ``sweep.run_flight``).

Every value sweep has a second panel with the mean number of UAS served per slot: an unserved
UAS's beam becomes energy, so a scheme that serves fewer UAS harvests more, and the harvest
panel alone would mislead.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from gcs_bs.beamforming.sweep_stats import mean_history
from protocol.scenario import Scenario

__all__ = ["fixed_settings_text", "plot_sweep"]

_COLOURS = {
    "exact": "tab:blue",
    "paper": "tab:orange",
    "fairness": "tab:green",
    "mrt": "tab:red",
    "random-ps": "tab:purple",
}
_MARKERS = {"exact": "o", "paper": "s", "fairness": "d", "mrt": "^", "random-ps": "v"}
_LABELS = {"pmax": "$P_{max}$ (dBm)", "antennas": "transmit antennas $N_t$", "threshold": "SE threshold (bit/s/Hz)"}
_FIG = {"pmax": "Fig. 7", "antennas": "Fig. 8", "threshold": "Fig. 9"}


def fixed_settings_text(kind: str, scenario: Scenario, frame_bits: int) -> str:
    """One line naming what a sweep holds fixed (everything but its own x)."""
    bs, link = scenario.base_station, scenario.link
    parts = {
        "pmax": f"$P_{{max}}$ = {bs.pmax_dbm:g} dBm",
        "antennas": f"$N_t$ = {bs.n_antennas}",
        "threshold": f"SE thr = {link.se_threshold_bps_hz:g} (R_req = "
        f"{max(link.se_threshold_bps_hz, frame_bits / link.blocklength):.3g} bit/use)",
    }
    fixed = [v for k, v in parts.items() if k != kind]
    fixed += [
        f"K = {len(scenario.uas)}",
        f"l = {link.blocklength}",
        f"D = {frame_bits} bit",
        f"eps = {link.target_eps:g}",
        r"$\ell_k$ = 1",
    ]
    # No-break spaces inside each item, so a wrapped title breaks only between items.
    return ", ".join(part.replace(" ", "\u00a0") for part in fixed)


def _style(scheme: str) -> dict[str, Any]:
    return {"color": _COLOURS.get(scheme, "k"), "marker": _MARKERS.get(scheme, "x"), "label": scheme}


def _log_if_wide(ax: Any, values: np.ndarray) -> None:
    """Log scale when the positive data spans more than a decade."""
    pos = values[np.isfinite(values) & (values > 0)]
    if pos.size and pos.max() / pos.min() > 10.0:
        ax.set_yscale("log")


def _value_sweep(kind: str, rows: list[dict[str, Any]], axes: Any, dt_s: float, rate_floor: float | None) -> None:
    top, bottom = axes
    schemes = list(dict.fromkeys(r["scheme"] for r in rows))
    k = max(int(r["n_uas"]) for r in rows)
    energies = []
    for i, s in enumerate(schemes):
        mine = sorted((r for r in rows if r["scheme"] == s), key=lambda r: r["x"])
        x = np.array([r["x"] for r in mine])
        e_uj = np.array([np.mean(r["harvest_w"]) * dt_s * 1e6 for r in mine])
        srv = np.array([np.mean(r["served"]) for r in mine])
        energies.append(e_uj)
        top.plot(x, e_uj, **_style(s))
        # A small horizontal offset per scheme keeps equal served counts distinguishable.
        dx = (np.ptp(x) if x.size > 1 else 1.0) * 0.006 * (i - (len(schemes) - 1) / 2)
        bottom.plot(x + dx, srv, linestyle="-", markersize=5, **_style(s))
    _log_if_wide(top, np.concatenate(energies))
    top.set_ylabel(f"avg harvested energy\nper slot (µJ, dt = {dt_s:g} s)")
    bottom.set_ylabel("avg UAS served\nper slot")
    bottom.set_ylim(-0.1, k + 0.3)
    bottom.set_yticks(range(k + 1))
    bottom.set_xlabel(_LABELS[kind])
    if kind == "antennas":
        bottom.set_xticks(sorted({r["x"] for r in rows}))
    if kind == "threshold" and rate_floor is not None:
        for ax in axes:
            ax.axvline(rate_floor, color="grey", linestyle=":", linewidth=1)
        top.annotate(
            f"D/l = {rate_floor:.3g}",
            (rate_floor, 0.02),
            xycoords=("data", "axes fraction"),
            xytext=(4, 0),
            textcoords="offset points",
            fontsize=7,
            color="grey",
        )


def _objective(rows: list[dict[str, Any]], axes: Any) -> None:
    top, bottom = axes
    k = max(int(r["n_uas"]) for r in rows)
    for i, r in enumerate(rows):
        st = _style(r["scheme"])
        top.plot(r["t_s"], r["objective"], markersize=3, linewidth=1, **st)
        bottom.step(
            r["t_s"], r["served"] + 0.06 * (i - (len(rows) - 1) / 2), where="mid", color=st["color"], linewidth=1
        )
    top.set_yscale("log")
    top.set_ylabel(r"$\sum \ell_k / \sum P^e_k$ (1/W)")
    bottom.set_ylabel("UAS served")
    bottom.set_ylim(-0.3, k + 0.4)
    bottom.set_yticks(range(k + 1))
    bottom.set_xlabel("flight time (s)")


def _convergence(rows: list[dict[str, Any]], axes: Any) -> str:
    left, right = axes
    longest = 1
    for r in rows:
        st = _style(r["scheme"])
        absolute = mean_history(r["histories"]) * 1e6
        frac = mean_history(r["histories"], normalise=True)
        its = r["iterations"]
        longest = max(longest, absolute.shape[0])
        left.plot(np.arange(1, absolute.shape[0] + 1), absolute, markersize=4, **st)
        right.plot(
            np.arange(1, frac.shape[0] + 1),
            frac,
            markersize=4,
            color=st["color"],
            marker=st["marker"],
            label=f"{r['scheme']} (mean {np.mean(its):.1f}, max {int(np.max(its))} it)",
        )
    left.set_title("average over slots (the paper's Fig. 5)", fontsize=9)
    left.set_ylabel("mean harvested power, sum over UAS (µW)", labelpad=8)
    right.set_title("average over slots of each slot's fraction of its final value", fontsize=9)
    right.set_ylabel("fraction of the final harvest", labelpad=8)  # no sub/superscripts to hit the ticks
    for ax in axes:
        ax.set_xlabel("AO iteration")
        ax.set_xticks(range(0, longest + 1, 2))
        ax.axvline(10, color="grey", linestyle=":", linewidth=1)
    return "cold start every slot, stop at 1e-6 relative change or 20 iterations; a finished slot holds its value"


def plot_sweep(
    kind: str,
    rows: list[dict[str, Any]],
    slots: Any,
    path: Path,
    dt_s: float,
    fbl_formula: str,
    fixed: str = "",
    rate_floor: float | None = None,
) -> None:
    """The sweep's figure as PNG: ``fixed`` names the settings held fixed (title line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_slots = max(len(r["harvest_w"]) for r in rows)
    note = f"FBL formula: {fbl_formula}; {n_slots} slots of the default flight"
    if kind == "convergence":
        fig, axes = plt.subplots(1, 2, figsize=(9.6, 4.2), dpi=100)
        note += "; " + _convergence(rows, axes)
        title = "Fig. 5: AO convergence, sum of harvested power after each iteration"
        axes[1].legend(fontsize=7, loc="lower right")
    else:
        fig, axes = plt.subplots(
            2, 1, figsize=(7.0, 5.6), dpi=100, sharex=True, gridspec_kw={"height_ratios": [2.6, 1.0]}
        )
        if kind == "objective":
            _objective(rows, axes)
            title = "Fig. 6: normalised objective along the flight (lower is better)"
            if any(r["scheme"] == "paper" for r in rows) and len({len(r["t_s"]) for r in rows}) > 1:
                note += " (paper: coarser stride)"
        else:
            _value_sweep(kind, rows, axes, dt_s, rate_floor)
            title = f"{_FIG[kind]}: harvested energy vs {_LABELS[kind]}"
        axes[0].legend(fontsize=8, ncol=min(len(rows), 5), loc="best")
    if fixed:
        title += "\n" + textwrap.fill(fixed, width=72 if kind != "convergence" else 110)
    fig.suptitle(title, fontsize=10)
    for ax in np.atleast_1d(axes):
        ax.grid(True, which="both", alpha=0.3)
    fig.text(0.99, 0.005, note, ha="right", va="bottom", fontsize=7, color="dimgrey")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
