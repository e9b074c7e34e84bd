"""The planner figure: guidance streamlines at t = 0 (paper Fig. 2) and the references (Fig. 3)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gcs_bs.planner.field import GuidanceField
from gcs_bs.planner.plan import PlannerSettings, nfz_tracks
from gcs_bs.planner.reference import Reference
from protocol.scenario import Scenario

__all__ = ["plot_plan"]


def plot_plan(
    scenario: Scenario, refs: Mapping[int, Reference], path: str | Path, settings: PlannerSettings | None = None
) -> None:
    """Write a two-panel PNG: (a) psi contours at t = 0 with the NFZs, (b) the references."""
    settings = PlannerSettings() if settings is None else settings
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    a = scenario.airspace
    pad = 0.04 * max(a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m)
    fig, axes = plt.subplots(1, 2, figsize=(14, 7), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    t_end = max((r.duration_s for r in refs.values()), default=0.0)
    times = np.arange(0.0, t_end + 1e-9, scenario.control.dt_s) if t_end > 0 else np.zeros(1)
    tracks = nfz_tracks(scenario, times)

    # (a) streamlines of the first UAS's field at t = 0
    ax = axes[0]
    first = scenario.uas[0]
    field = GuidanceField.from_scenario(
        scenario, first, vortex_scaling=settings.vortex_scaling, sign_blend_rad=settings.sign_blend_rad
    )
    xs = np.linspace(a.x_min_m, a.x_max_m, 401)
    ys = np.linspace(a.y_min_m, a.y_max_m, 401)
    grid = xs[None, :] + 1j * ys[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        psi = field.stream(grid, 0.0)
    # S(Theta) flips across rays from the destination: psi jumps there; show the jump as a gap
    signs = field.vortex_signs(grid, 0.0)
    psi[np.any((np.abs(signs) < 1.0) & (np.abs(signs) > 0.0), axis=-1)] = np.nan
    for zone in field.zones:
        psi[np.abs(grid - zone.centre_m) < zone.radius_m] = np.nan
    psi[np.abs(grid - field.destination_m) < 2.0] = np.nan
    lo, hi = np.nanpercentile(psi, [1, 99])
    ax.contour(xs, ys, psi, levels=np.linspace(lo, hi, 45), colors="0.35", linewidths=0.6)
    ax.set_title(
        f"(a) psi contours at t = 0, field of UAS {first.id} ({scenario.stream.superposition}, "
        f"vortex {settings.vortex_scaling})"
    )

    # (b) references with NFZs where they are when each UAS passes closest
    ax2 = axes[1]
    for ref, colour in zip(refs.values(), colours, strict=False):  # colours cycle past the fleet
        x, y = ref.state[:, 0], ref.state[:, 1]
        ax2.plot(
            x,
            y,
            color=colour,
            lw=2,
            label=f"UAS {ref.uas_id}: {ref.duration_s:.1f} s, "
            f"{ref.path_length_m():.0f} m{'' if ref.arrived else ' (not arrived)'}",
        )
        ax2.plot(x[0], y[0], "o", color=colour, ms=8)
        for k in range(0, len(ref), int(round(10.0 / ref.dt_s))):
            ax2.plot(x[k], y[k], ".", color=colour, ms=5)
    for track in tracks:
        if np.ptp(track.x_m) + np.ptp(track.y_m) > 0.0:
            ax2.plot(track.x_m, track.y_m, ":", color="crimson", lw=1)
            idx = _closest_index(track, refs)
            _zone(
                ax2,
                Circle,
                track.x_m[idx],
                track.y_m[idx],
                track.radius_m,
                track.margin_m,
                "crimson",
                f"{track.name} t={track.t_s[idx]:.0f} s",
            )
            _zone(ax2, Circle, track.x_m[0], track.y_m[0], track.radius_m, track.margin_m, "crimson", None, 0.08)
        else:
            _zone(ax2, Circle, track.x_m[0], track.y_m[0], track.radius_m, track.margin_m, "tab:blue", track.name)
    ax2.set_title("(b) references, dots every 10 s; moving NFZs at closest approach")
    # below the axes: inside, any corner covers a start, a destination or a zone of some scenario
    ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8, frameon=False)

    for axis in axes:
        for track in tracks:
            mobile = np.ptp(track.x_m) + np.ptp(track.y_m) > 0.0
            if axis is axes[0]:
                _zone(
                    axis,
                    Circle,
                    track.x_m[0],
                    track.y_m[0],
                    track.radius_m,
                    track.margin_m,
                    "crimson" if mobile else "tab:blue",
                    track.name,
                )
            if mobile:
                nfz = next(z for z in scenario.nfz if z.name == track.name)
                axis.annotate(
                    "",
                    xy=tuple(nfz.centre_at(track.t_s[0] + 20.0)),  # 20 s of the zone's motion
                    xytext=(track.x_m[0], track.y_m[0]),
                    arrowprops=dict(arrowstyle="->", color="crimson", lw=1.5),
                )
        bx, by = scenario.base_station.position_m
        axis.plot(bx, by, "^", color="k", ms=11, label=None)
        axis.annotate("BS", (bx, by), xytext=(6, -12), textcoords="offset points")
        for vehicle in scenario.uas:
            axis.plot(*vehicle.destination_m, "*", color="gold", mec="k", ms=16, zorder=5)
            axis.annotate(
                f"UAS {vehicle.id}", vehicle.start_m, xytext=(-40, -14), textcoords="offset points", fontsize=9
            )
        axis.add_patch(
            plt.Rectangle(
                (a.x_min_m, a.y_min_m), a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m, fill=False, lw=1, color="k"
            )
        )
        axis.set_xlim(a.x_min_m - pad, a.x_max_m + pad)
        axis.set_ylim(a.y_min_m - pad, a.y_max_m + pad)
        axis.set_aspect("equal")
        axis.set_xlabel("x (east) [m]")
        axis.set_ylabel("y (north) [m]")
    fig.suptitle(
        f"Stream-function references, scenario {scenario.name!r}: NFZ radius filled, + margin dashed, "
        f"arrows = motion over 20 s, faint = moving NFZ at t = 0"
    )
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(target, dpi=110, bbox_inches="tight", pad_inches=0.15)  # the x labels and legend never clipped
    plt.close(fig)


def _closest_index(track, refs: Mapping[int, Reference]) -> int:
    best, idx = np.inf, 0
    for ref in refs.values():
        n = min(len(ref), len(track.t_s))
        d = np.hypot(ref.state[:n, 0] - track.x_m[:n], ref.state[:n, 1] - track.y_m[:n])
        if n and d.min() < best:
            best, idx = float(d.min()), int(np.argmin(d))
    return idx


def _zone(
    ax, circle, x: float, y: float, radius: float, margin: float, colour: str, label: str | None, alpha: float = 0.35
) -> None:
    ax.add_patch(circle((x, y), radius, color=colour, alpha=alpha, lw=0))
    ax.add_patch(circle((x, y), radius + margin, fill=False, ls="--", color=colour, lw=1, alpha=min(1.0, 3 * alpha)))
    if label:
        ax.annotate(label, (x, y), ha="center", va="center", fontsize=8)
