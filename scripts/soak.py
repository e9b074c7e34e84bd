"""Soak: 20 vehicles on localhost in real time at dt = 0.1 s for 5 minutes, with signing on.

Not part of the test run (it takes the full wall time). It generates a 20-UAS scenario whose
flights last longer than the soak (a 4 km x 4 km airspace, starts on a ring about 3.3 km from
the destination, so no UAS arrives before the end), launches ``lawn-swipt run --realtime``
through :class:`lawn_swipt.launch.SitlRun`, samples every process's CPU time
(``/proc/<pid>/stat`` utime + stime) and resident memory (``/proc/<pid>/status`` VmRSS)
every ``--sample-s`` seconds, and writes ``soak.csv`` (one row per process and sample),
``soak.png`` (memory over time, CPU per process) and ``soak.json`` (the figures: missed slot
deadlines, slot-time percentiles, the beamforming slots by outcome (certified, Clarabel
fallback, past the slot's deadline on the safe decision, cut short by the slot budget), the
load average at start and end, CPU per process, memory growth per process by a least-squares
line over the samples after the first minute).

The station's own compute is told apart from what the other processes took of the cores:
``slot_cpu_s`` is the station process's CPU time per slot (over the span of the wall
``slot_time_s``), ``cpu_over_dt`` the slots whose own CPU exceeded dt (a deadline no idle
machine would meet), ``beamforming_cpu_ms`` the beamforming's CPU by phase (the exact stream
test, the AO, the split search, the final construction), and ``station_cpu_over_wall`` the
station's (and its controller worker's) CPU seconds over the run's wall seconds. On a shared
machine a real-time run misses deadlines from CPU starvation alone: judge it by these.

    /work/venv/bin/python scripts/soak.py --out runs/soak [--duration 300] [--uas 20]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

__all__ = ["main", "read_proc", "soak_scenario"]

_CLK_TCK = os.sysconf("SC_CLK_TCK")


def soak_scenario(n_uas: int, radius_m: float = 3300.0) -> Any:
    """The paper scenario widened: ``n_uas`` UAS on a quarter ring ``radius_m`` from [1, 1] m,
    a 4 km square airspace, references allowed 600 s; NFZs and the BS as in the paper."""
    from protocol.scenario_load import default_scenario_text, parse_scenario

    data = yaml.safe_load(default_scenario_text())
    data["name"] = f"soak-{n_uas}-uas"
    data["airspace"] = {"x_min_m": 0.0, "x_max_m": 4000.0, "y_min_m": 0.0, "y_max_m": 4000.0}
    data["stream"]["max_duration_s"] = 600.0
    template = data["uas"][0]
    uas = []
    for i in range(n_uas):
        phi = (0.05 + 0.4 * i / max(1, n_uas - 1)) * math.pi  # spread over the quarter ring
        start = [1.0 + radius_m * math.cos(phi), 1.0 + radius_m * math.sin(phi)]
        uas.append({**template, "id": i + 1, "start_m": start})
    data["uas"] = uas
    return parse_scenario(data)


def read_proc(pid: int) -> tuple[float, int] | None:
    """CPU seconds (user + system) and resident set size of ``pid``; None once it has exited."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
    cpu_s = (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime, stime (fields 14, 15)
    rss = next((int(line.split()[1]) * 1024 for line in status.splitlines() if line.startswith("VmRSS:")), 0)
    return cpu_s, rss


def _sampler(run: Any, period_s: float, rows: list[dict[str, Any]], stop: threading.Event, t0: float) -> None:
    last: dict[str, tuple[float, float]] = {}
    while not stop.wait(period_s):
        now = time.monotonic()
        procs = {"gcs": run.gcs, **{f"uas{k}": p for k, p in run.vehicles.items()}}
        pids = {name: proc.pid for name, proc in procs.items() if proc is not None and proc.poll() is None}
        if "gcs" in pids:  # the station's controller worker (its child process)
            pids.update({f"gcs-worker{i}": pid for i, pid in enumerate(_children(pids["gcs"]))})
        for name, pid in pids.items():
            got = read_proc(pid)
            if got is None:
                continue
            cpu_s, rss = got
            prev = last.get(name)
            pct = 100.0 * (cpu_s - prev[1]) / (now - prev[0]) if prev else math.nan
            last[name] = (now, cpu_s)
            rows.append(
                {
                    "t_s": round(now - t0, 3),
                    "process": name,
                    "pid": pid,
                    "cpu_s": cpu_s,
                    "cpu_percent": pct,
                    "rss_mb": rss / 2**20,
                }
            )


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (its main thread's), [] if unknown."""
    try:
        return [int(v) for v in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except (OSError, ValueError):
        return []


def _ms(a: np.ndarray) -> dict[str, float]:
    """p50 / p90 / p99 / max of seconds ``a``, in ms."""
    if a.size == 0:
        return {}
    return {q: float(np.percentile(a, v) * 1e3) for q, v in (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))}


def _timing_figures(log: Any, dt_s: float) -> dict[str, Any]:
    """The station's per-slot CPU against dt and the beamforming's CPU by phase, from the
    ``/gcs/timing`` records (``logs.records.TimingRecord``)."""
    timing = [r.value for r in log.messages(["/gcs/timing"])]
    cpu = np.array([t["cpu_s"] for t in timing if t.get("cpu_s") is not None])
    wall = np.array([t["total_s"] for t in timing])
    phases = sorted({k for t in timing for k in t.get("beamforming_cpu_s", {})})
    per_phase = {
        k: np.array([t.get("beamforming_cpu_s", {}).get(k, 0.0) for t in timing if t.get("beamforming_cpu_s")])
        for k in phases
    }
    bf = sum(per_phase.values()) if per_phase else np.zeros(0)
    return {
        "slot_wall_ms": _ms(wall),
        "slot_cpu_ms": _ms(cpu),
        "cpu_over_dt": int(np.sum(cpu > dt_s)),
        "cpu_over_half_dt": int(np.sum(cpu > 0.5 * dt_s)),
        "beamforming_cpu_ms": {"total": _ms(np.asarray(bf))} | {k: _ms(v) for k, v in per_phase.items()},
        "beamforming_cpu_mean_ms": {k: float(v.mean() * 1e3) for k, v in per_phase.items()},
    }


def _growth_mb_per_min(t: np.ndarray, rss: np.ndarray, after_s: float) -> float:
    keep = t >= after_s
    if keep.sum() < 3:
        return math.nan
    slope = np.polyfit(t[keep], rss[keep], 1)[0]
    return float(slope * 60.0)


def _plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 10), constrained_layout=True)
    names = sorted({r["process"] for r in rows}, key=lambda n: (n != "gcs", len(n), n))
    for name in names:
        rr = [r for r in rows if r["process"] == name]
        t = [r["t_s"] / 60 for r in rr]
        gcs = name == "gcs"
        ax1.plot(
            t,
            [r["rss_mb"] for r in rr],
            lw=2.0 if gcs else 0.7,
            color="C3" if gcs else "C0",
            alpha=1.0 if gcs else 0.5,
            label="GCS" if gcs else ("vehicles" if name == "uas1" else None),
        )
        ax2.plot(
            t,
            [r["cpu_percent"] for r in rr],
            lw=2.0 if gcs else 0.7,
            color="C3" if gcs else "C0",
            alpha=1.0 if gcs else 0.4,
        )
    ax1.set_xlabel("wall time [min]")
    ax1.set_ylabel("resident memory [MiB]")
    ax1.set_title(title)
    ax1.legend()
    ax1.grid(alpha=0.3)
    ax2.set_xlabel("wall time [min]")
    ax2.set_ylabel("CPU [% of one core]")
    ax2.grid(alpha=0.3)
    means = [np.nanmean([r["cpu_percent"] for r in rows if r["process"] == n]) for n in names]
    ax3.bar(range(len(names)), means, color=["C3" if n == "gcs" else "C0" for n in names])
    ax3.set_xticks(range(len(names)), names, rotation=60, fontsize=7)
    ax3.set_ylabel("mean CPU [% of one core]")
    ax3.grid(alpha=0.3, axis="y")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="run directory (also gets soak.csv/png/json)")
    p.add_argument("--uas", type=int, default=20)
    p.add_argument("--duration", type=float, default=300.0, help="simulated = wall seconds (real time)")
    p.add_argument("--scheme", default="exact")
    p.add_argument("--sample-s", type=float, default=5.0)
    p.add_argument(
        "--vehicle-nice",
        type=int,
        default=0,
        help="run the vehicles at this nice level (e.g. 5: the station's real-time loop gets the cores first; default 0)",
    )
    args = p.parse_args(argv)

    from lawn_swipt.launch import RunOptions, SitlRun
    from logs.reader import open_run

    scenario = soak_scenario(args.uas)
    prefix = ("nice", "-n", str(args.vehicle_nice)) if args.vehicle_nice else ()
    options = RunOptions(
        lockstep=False,
        duration_s=args.duration,
        scheme=args.scheme,
        start_timeout_s=180.0,
        vehicle_command_prefix=prefix,
    )
    rows: list[dict[str, Any]] = []
    stop = threading.Event()
    load_start = os.getloadavg()  # the machine may be shared: its load says what the figures mean
    t0 = time.monotonic()
    with SitlRun(scenario, args.out, options) as run:
        t_started = time.monotonic() - t0
        thread = threading.Thread(target=_sampler, args=(run, args.sample_s, rows, stop, time.monotonic()), daemon=True)
        thread.start()
        status = run.wait(timeout_s=3.0 * args.duration + 300.0)  # late slots stretch the wall time
        stop.set()
        thread.join(5)
    wall_s = time.monotonic() - t0
    out = args.out
    with open(out / "soak.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["t_s", "process", "pid", "cpu_s", "cpu_percent", "rss_mb"])
        writer.writeheader()
        writer.writerows(rows)
    log = open_run(out)
    station = [r.value for r in log.messages(["/gcs/summary"])][-1]
    per: dict[str, Any] = {}
    for name in sorted({r["process"] for r in rows}):
        rr = [r for r in rows if r["process"] == name]
        t = np.array([r["t_s"] for r in rr])
        rss = np.array([r["rss_mb"] for r in rr])
        per[name] = {
            "mean_cpu_percent": float(np.nanmean([r["cpu_percent"] for r in rr])),
            "rss_first_min_mb": float(rss[t <= 60].mean()) if (t <= 60).any() else math.nan,
            "rss_last_min_mb": float(rss[t >= t.max() - 60].mean()),
            "rss_growth_mb_per_min": _growth_mb_per_min(t, rss, 60.0),
        }
    vehicles = [v for k, v in per.items() if k.startswith("uas")]
    station_cpu_s = sum(
        max(r["cpu_s"] for r in rows if r["process"] == k) for k in per if k == "gcs" or k.startswith("gcs-worker")
    )
    result = {
        "uas": args.uas,
        "duration_s": args.duration,
        "scheme": args.scheme,
        "gcs_status": status,
        "startup_s": t_started,
        "wall_s": wall_s,
        "slots": station["slots"],
        "missed_deadlines": station["missed_deadlines"],
        "skipped_slots": station.get("skipped_slots", 0),
        "slot_time_s": station["slot_time_s"],
        "beamforming_slots": station.get("beamforming_slots", {}),
        **_timing_figures(log, scenario.control.dt_s),
        "station_cpu_over_wall": station_cpu_s / wall_s,
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "end_reason": station["end_reason"],
        "lost": station["lost"],
        "gcs": per.get("gcs"),
        "vehicles_mean_cpu_percent": float(np.mean([v["mean_cpu_percent"] for v in vehicles])),
        "vehicles_max_rss_growth_mb_per_min": max(
            (v["rss_growth_mb_per_min"] for v in vehicles if math.isfinite(v["rss_growth_mb_per_min"])),
            default=math.nan,
        ),
        "vehicle_failsafe_events": sum(
            int(r.value.get("failsafe_events", 0))
            for k in range(1, args.uas + 1)
            for r in log.messages([f"/uas{k}/counters"])
        ),
        "per_process": per,
    }
    (out / "soak.json").write_text(json.dumps(result, indent=2))
    st = station["slot_time_s"]
    _plot(
        rows,
        out / "soak.png",
        f"soak: {args.uas} UAS, real time, dt 0.1 s, {args.duration:.0f} s, "
        f"{station['missed_deadlines']}/{station['slots']} deadlines missed, "
        f"slot p50 {st['p50'] * 1e3:.0f} ms",
    )
    print(json.dumps({k: v for k, v in result.items() if k != "per_process"}, indent=2))
    b, cpu = result["beamforming_slots"], result["slot_cpu_ms"]
    print(
        f"{result['missed_deadlines']} of {result['slots']} deadlines missed ({result['skipped_slots']} slots skipped "
        f"after stalls); slot wall p50 {st['p50'] * 1e3:.1f} ms, "
        f"p99 {st['p99'] * 1e3:.1f} ms, max {st['max'] * 1e3:.1f} ms; the station's own CPU a slot p50 "
        f"{cpu.get('p50', math.nan):.1f} ms, p99 {cpu.get('p99', math.nan):.1f} ms, max {cpu.get('max', math.nan):.1f} ms, "
        f"{result['cpu_over_dt']} slots over dt; beamforming {b.get('certified', 0)} certified, {b.get('fallback', 0)} "
        f"fallback, {b.get('deadline', 0)} past the deadline (safe decision), {b.get('cut_short', 0)} cut short; "
        f"station CPU / wall {result['station_cpu_over_wall']:.2f}; load average {load_start[0]:.1f} -> "
        f"{result['load_average_end'][0]:.1f}"
    )
    return 0 if status == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
