"""The report of one recorded run: PNG figures, a per-slot CSV and one self-contained HTML page.

Figures (matplotlib, imported on use): ``trajectories.png`` (the paper's Fig. 3: reference
and flown paths, the NFZs where they are at chosen times, the BS), ``objective.png`` (Fig. 6:
the normalised objective ``sum(ell) / sum(P^e)`` per slot), ``link.png`` (per UAS harvested
power, true and predicted SINR against g_min, decode outcomes) and ``tracking.png``
(position error to the reference, battery state of charge). ``timeseries.csv`` holds the
per-slot, per-UAS values behind them, ``summary.csv`` the :mod:`logs.summary` table, and
``report.html`` shows everything with the images embedded as base64.
"""

from __future__ import annotations

import base64
import csv
import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from logs.errors import LogUserError
from logs.reader import RunLog, open_run
from logs.records import DecisionRecord, LinkDrawRecord, ReferenceRecord, TruthRecord
from logs.summary import RunSummary, flight_records, format_summary, summarise_run
from protocol.scenario import Scenario
from protocol.scenario_load import parse_scenario

__all__ = ["ReportResult", "build_report", "run_facts", "run_series"]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown")
FIGURES = ("trajectories", "objective", "link", "tracking")


@dataclass(frozen=True)
class ReportResult:
    """Where the report went and what it holds."""

    out_dir: Path
    html: Path
    figures: dict[str, Path]
    csv_files: tuple[Path, ...]
    rows: int
    notes: tuple[str, ...]


def run_series(run: RunLog) -> dict[str, Any]:
    """The per-slot series of a run: per UAS truth, link, decisions, reference; the objective."""
    if run.scenario is None:
        raise LogUserError(f"{run.run_dir}: no scenario metadata: not a lawn-swipt run")
    scenario = parse_scenario(run.scenario)
    refs = {r.uas_id: r for r in run.records(ReferenceRecord, "gcs")}
    decisions = sorted(run.records(DecisionRecord, "gcs"), key=lambda d: d.slot)
    uas: dict[int, dict[str, np.ndarray]] = {}
    for u in scenario.uas:
        k = u.id
        draws = run.records(LinkDrawRecord, f"uas{k}")
        truth = flight_records(run.records(TruthRecord, f"uas{k}"), draws)  # not the hold flown after the run
        link = {r.slot: r for r in draws}
        pred = {d.slot: e for d in decisions for e in d.uas if e.id == k}
        slots = np.array([r.slot for r in truth], dtype=int)
        nan = math.nan
        series = {
            "slot": slots,
            "t_s": np.array([r.t_s for r in truth], float),
            "x_m": np.array([r.x_m for r in truth], float),
            "y_m": np.array([r.y_m for r in truth], float),
            "soc": np.array([r.battery_soc for r in truth], float),
            "sinr": np.array([link[n].sinr if n in link else nan for n in slots], float),
            "harvested_w": np.array([link[n].harvested_power_w if n in link else nan for n in slots], float),
            "decoded": np.array([float(link[n].decoded) if n in link else nan for n in slots], float),
            "predicted_sinr": np.array([_num(pred[n].sinr) if n in pred else nan for n in slots]),
            "g_min": np.array([_num(pred[n].g_min) if n in pred else nan for n in slots]),
        }
        ref = refs.get(k)
        if ref is not None and len(ref.x_m):
            idx = np.minimum(slots, len(ref.x_m) - 1)
            series["ref_x_m"] = np.asarray(ref.x_m, float)[idx]
            series["ref_y_m"] = np.asarray(ref.y_m, float)[idx]
            series["ref_path"] = np.column_stack([ref.x_m, ref.y_m]).astype(float)
        else:
            series["ref_x_m"] = series["ref_y_m"] = np.full(len(slots), nan)
            series["ref_path"] = np.zeros((0, 2))
        series["error_m"] = np.hypot(series["x_m"] - series["ref_x_m"], series["y_m"] - series["ref_y_m"])
        uas[k] = series
    objective = np.array([[d.t_s, _num(d.objective)] for d in decisions], float).reshape(-1, 2)
    return {"scenario": scenario, "uas": uas, "objective": objective}


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def _fig_trajectories(plt: Any, data: dict[str, Any], path: Path) -> None:
    sc: Scenario = data["scenario"]
    fig, ax = plt.subplots(figsize=(6.4, 7.0))
    t_end = max((float(s["t_s"][-1]) for s in data["uas"].values() if len(s["t_s"])), default=0.0)
    times = sorted({0.0, round(t_end / 2, 1), round(t_end, 1)})
    zones = sc.nfz  # the NFZs' motion is protocol's (Nfz.centre_at)
    for j, t in enumerate(times):
        shade = 0.15 + 0.25 * j / max(len(times) - 1, 1)
        for z in zones:
            if not z.is_mobile and j:
                continue  # a static zone once
            cx, cy = z.centre_at(t)
            ax.add_patch(plt.Circle((cx, cy), z.radius_m, color="tab:red", alpha=shade, lw=0))
            # radius + margin, the clearance the references keep: a flown path inside the ring is too close
            ax.add_patch(plt.Circle((cx, cy), z.enlarged_radius_m, fill=False, color="tab:red", lw=0.7, ls="--"))
    placed: list[tuple[float, float]] = []
    for z in zones:  # one label a zone, beside its last circle, where no other label is (mobile zones: their track too)
        if z.is_mobile:
            track = np.array([z.centre_at(t) for t in np.linspace(0.0, times[-1], 30)])
            ax.plot(track[:, 0], track[:, 1], ":", color="tab:red", lw=0.8)
        cx, cy = z.centre_at(times[-1] if z.is_mobile else 0.0)
        r = z.enlarged_radius_m + 6.0
        spots = [(cx, cy + r), (cx, cy - r), (cx - r, cy), (cx + r, cy)]
        x, y = next((q for q in spots if all(math.dist(q, o) > 30.0 for o in placed)), spots[0])
        placed.append((x, y))
        ax.annotate(z.name, (x, y), ha="center", va="center", fontsize=7, color="darkred", clip_on=True)
    for i, (k, s) in enumerate(sorted(data["uas"].items())):
        c = _COLORS[i % len(_COLORS)]
        if len(s["ref_path"]):
            ax.plot(s["ref_path"][:, 0], s["ref_path"][:, 1], "--", color=c, lw=1.0, label=f"UAS {k} reference")
        ax.plot(s["x_m"], s["y_m"], "-", color=c, lw=2.0, label=f"UAS {k} flown")
        if len(s["x_m"]):
            ax.plot(s["x_m"][0], s["y_m"][0], "o", color=c)
    bs = sc.base_station.position_m
    ax.plot(bs[0], bs[1], "k^", ms=10, label="BS")
    dests = {u.destination_m for u in sc.uas}
    for d in dests:
        ax.plot(d[0], d[1], "k*", ms=10)
    a = sc.airspace
    ax.set(
        xlim=(a.x_min_m, a.x_max_m),
        ylim=(a.y_min_m, a.y_max_m),
        xlabel="x (east) [m]",
        ylabel="y (north) [m]",
        aspect="equal",
        title=f"Flown vs reference paths\nmoving NFZs at t = {', '.join(f'{t:g}' for t in times)} s "
        "(darker = later, dotted: track); dashed: radius + margin",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=4, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_objective(plt: Any, data: dict[str, Any], path: Path) -> None:
    obj = data["objective"]
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    ok = np.isfinite(obj[:, 1]) & (obj[:, 1] > 0) if len(obj) else np.zeros(0, bool)
    if np.any(ok):
        ax.semilogy(obj[ok, 0], obj[ok, 1], lw=1.2)
    ax.set(xlabel="t [s]", ylabel="sum(l) / sum(P^e) [1/W]", title="Normalised objective per slot (Fig. 6)")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_link(plt: Any, data: dict[str, Any], path: Path) -> None:
    items = sorted(data["uas"].items())
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    for i, (k, s) in enumerate(items):
        c = _COLORS[i % len(_COLORS)]
        axes[0].semilogy(s["t_s"], s["harvested_w"], color=c, lw=1.0, label=f"UAS {k}")
        axes[1].plot(s["t_s"], _db(s["sinr"]), color=c, lw=1.0, label=f"UAS {k} true")
        axes[1].plot(s["t_s"], _db(s["predicted_sinr"]), color=c, lw=0.8, ls=":", label=f"UAS {k} predicted")
        fail = s["decoded"] == 0
        axes[2].plot(s["t_s"][~fail], np.full(np.sum(~fail), k), "|", color=c, ms=6)
        axes[2].plot(s["t_s"][fail], np.full(np.sum(fail), k), "x", color="tab:red", ms=7)
    if items:
        g = items[0][1]["g_min"]
        axes[1].plot(items[0][1]["t_s"], _db(g), "k--", lw=0.8, label="g_min")
    axes[0].set(ylabel="harvested P^e [W]", title="Per-UAS link: harvested power, SINR, decode outcomes")
    axes[1].set(ylabel="SINR [dB]")
    # The predicted SINR sits on g_min up to the solver's ~1e-7 relative tolerance (4e-7 dB):
    # at least a 2 dB span, so that is drawn as the flat line it is, not as noise.
    lo, hi = axes[1].get_ylim()
    if hi - lo < 2.0:
        mid = 0.5 * (lo + hi)
        axes[1].set_ylim(mid - 1.0, mid + 1.0)
    axes[1].ticklabel_format(axis="y", useOffset=False)
    axes[2].set(ylabel="UAS (| decoded, x failed)", xlabel="t [s]", yticks=[k for k, _ in items])
    for ax in axes[:2]:
        ax.legend(fontsize=6, ncol=3)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _db(linear: np.ndarray) -> np.ndarray:
    """10 log10 of a linear power ratio (NaN where it is not positive)."""
    x = np.asarray(linear, float)
    out = np.full(x.shape, math.nan)
    ok = np.isfinite(x) & (x > 0)
    out[ok] = 10.0 * np.log10(x[ok])
    return out


def _fig_tracking(plt: Any, data: dict[str, Any], path: Path) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True)
    for i, (k, s) in enumerate(sorted(data["uas"].items())):
        c = _COLORS[i % len(_COLORS)]
        axes[0].plot(s["t_s"], s["error_m"], color=c, lw=1.0, label=f"UAS {k}")
        axes[1].plot(s["t_s"], s["soc"] * 100.0, color=c, lw=1.0, label=f"UAS {k}")
    axes[0].set(ylabel="|p - p_ref| [m]", title="Tracking error and battery")
    axes[1].set(ylabel="state of charge [%]", xlabel="t [s]")
    for ax in axes:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_csv(data: dict[str, Any], out: Path) -> int:
    keys = (
        "slot",
        "t_s",
        "x_m",
        "y_m",
        "ref_x_m",
        "ref_y_m",
        "error_m",
        "sinr",
        "predicted_sinr",
        "g_min",
        "harvested_w",
        "decoded",
        "soc",
    )
    rows = 0
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("uas_id",) + keys)
        for k, s in sorted(data["uas"].items()):
            for j in range(len(s["slot"])):
                w.writerow([k] + [_fmt(s[key][j]) for key in keys])
                rows += 1
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return "" if not math.isfinite(float(v)) else repr(float(v))


#: The per-UAS summary fields the report's table shows (RunSummary's UAS entries), in order.
_UAS_COLUMNS = (
    "uas_id",
    "arrived",
    "arrival_time_s",
    "rmse_m",
    "max_error_m",
    "min_clearance_m",
    "commands_sent",
    "commands_decoded",
    "decode_failures",
    "mean_eps",
    "mean_harvested_power_w",
    "harvested_energy_j",
    "battery_soc",
    "lost",
)


def _summary_csv(summary: RunSummary, out: Path) -> None:
    cols = ("uas_id", "slots", *_UAS_COLUMNS[1:])  # the CSV also gives each UAS's flown slots
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for u in summary.uas:
            w.writerow([getattr(u, c) for c in cols])


#: short column headers of the HTML table (the CSV keeps the field names)
_HEADERS = {
    "uas_id": "UAS",
    "arrived": "arrived",
    "arrival_time_s": "t arrive [s]",
    "rmse_m": "RMSE [m]",
    "max_error_m": "max err [m]",
    "min_clearance_m": "min clear [m]",
    "commands_sent": "sent",
    "commands_decoded": "decoded",
    "decode_failures": "failed",
    "mean_eps": "mean eps",
    "mean_harvested_power_w": "mean P^e [W]",
    "harvested_energy_j": "E harv [J]",
    "battery_soc": "SoC",
    "lost": "lost",
}


def run_facts(run: RunLog) -> dict[str, str]:
    """What the report's header names: scenario, seed, scheme, controller, the start date (UTC)."""
    from datetime import UTC, datetime

    from logs.records import SummaryRecord

    facts = {"scenario": "?", "seed": "?", "scheme": "?", "controller": "?", "date": "?"}
    if run.scenario is not None:
        facts["scenario"] = str(run.scenario.get("name", "?"))
        facts["seed"] = str(run.scenario.get("seed", "?"))
    station = next(reversed(run.records(SummaryRecord, "gcs")), None)
    first = next(iter(run.records(DecisionRecord, "gcs")), None)
    source = station if station is not None else first
    if source is not None:
        facts["scheme"], facts["controller"] = source.scheme, source.controller
    files = sorted(run.files, key=lambda f: f.process != "gcs")  # the GCS's start first
    for f in files:
        started = f.metadata.get("run", {}).get("started_unix_ns")
        if started is not None and str(started).isdigit():
            when = datetime.fromtimestamp(int(started) * 1e-9, UTC)
            facts["date"] = when.strftime("%Y-%m-%d %H:%M:%S UTC")
            break
    return facts


def _html(run_dir: str, summary: RunSummary, figures: dict[str, Path], notes: list[str], facts: dict[str, str]) -> str:
    head = (
        "<!doctype html><html><head><meta charset='utf-8'><meta name='viewport' content='width=device-width'>"
        "<title>lawn-swipt run report</title><style>"
        "body{font-family:sans-serif;max-width:1240px;margin:auto;padding:0 12px}"
        ".wide{overflow-x:auto}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right;white-space:nowrap}"
        "dl{display:grid;grid-template-columns:max-content auto;gap:2px 12px}dt{font-weight:bold}dd{margin:0}"
        "img{max-width:100%;height:auto}</style></head><body>"
    )
    parts = [
        head,
        f"<h1>Run {html.escape(Path(run_dir).name or run_dir)}</h1><dl>",
        *(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>" for k, v in facts.items()),
        f"<dt>run directory</dt><dd>{html.escape(run_dir)}</dd>",
        f"<dt>outcome</dt><dd>{summary.slots} slots, {html.escape(summary.end_reason)}"
        + ("" if summary.finished else " <b>(log cut short)</b>")
        + "</dd></dl>",
    ]
    parts += [f"<p><b>note:</b> {html.escape(n)}</p>" for n in notes]
    cols = _UAS_COLUMNS
    parts.append("<div class='wide'><table><tr>" + "".join(f"<th>{_HEADERS[c]}</th>" for c in cols) + "</tr>")
    for u in summary.uas:
        cells = []
        for c in cols:
            v = getattr(u, c)
            cells.append(f"{v:.4g}" if isinstance(v, float) else html.escape(str(v)))
        parts.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    parts.append("</table></div>")
    # the lines of the text summary that the table does not hold (dropped input, slot times)
    table_free = [line for line in format_summary(summary).splitlines()[2 + len(summary.uas) :]]
    parts += [f"<p>{html.escape(line)}</p>" for line in table_free]
    for name, path in figures.items():
        b64 = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(f"<h2>{name}</h2><img alt='{name}' src='data:image/png;base64,{b64}'>")
    parts.append("</body></html>")
    return "\n".join(parts)


def build_report(run_dir: str | Path, out_dir: str | Path | None = None) -> ReportResult:
    """Write the figures, CSVs and ``report.html`` of ``run_dir`` into ``out_dir`` (default ``run_dir/report``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = open_run(run_dir)
    notes = [
        f"{f.path.name} read partially: {f.messages_read} messages, {f.bytes_read}/{f.file_size_bytes} bytes "
        f"({f.error})"
        for f in run.files
        if f.error
    ]
    data = run_series(run)
    if not any(len(s["slot"]) for s in data["uas"].values()):
        raise LogUserError(f"{run_dir}: no vehicle truth records: nothing to plot")
    summary = summarise_run(run_dir)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    figures = {name: out / f"{name}.png" for name in FIGURES}
    for name, draw in zip(FIGURES, (_fig_trajectories, _fig_objective, _fig_link, _fig_tracking), strict=True):
        draw(plt, data, figures[name])
    rows = _write_csv(data, out / "timeseries.csv")
    _summary_csv(summary, out / "summary.csv")
    page = out / "report.html"
    page.write_text(_html(str(run_dir), summary, figures, notes, run_facts(run)), "utf-8")
    return ReportResult(out, page, figures, (out / "timeseries.csv", out / "summary.csv"), rows, tuple(notes))
