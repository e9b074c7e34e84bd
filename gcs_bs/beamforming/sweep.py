"""The paper's Figs. 5-9 over the default flight: convergence, objective over time, and the
average harvested energy against Pmax, Nt and the SE threshold, for every scheme.

Positions come from the planner's references (``gcs_bs.planner.plan_references``), one
slot every ``stride`` slots. Each (setting, scheme) pair runs the slots in order with warm
start in its own task; tasks spread over a process pool. The sweeps have no tracking loop,
so every MPC cost ell_k is 1: the fairness scheme is then max-min P^e and the normalised
objective is K / sum P^e. R_req = max(0, D/l, SE threshold) (R_st = 0, NOTES 2).
"""

from __future__ import annotations

import csv
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol.scenario import Scenario

__all__ = ["SWEEPS", "FlightSlots", "flight_slots", "run_flight", "sweep_settings", "run_sweep",
           "write_sweep_csv", "plot_sweep"]

SWEEPS: tuple[str, ...] = ("pmax", "antennas", "threshold", "convergence", "objective")

_VALUES: dict[str, tuple[str, tuple[float, ...]]] = {
    "pmax": ("base_station.pmax_dbm", (25.0, 30.0, 35.0, 40.0, 45.0)),
    "antennas": ("base_station.n_antennas", (2, 4, 6, 8, 10)),
    "threshold": ("link.se_threshold_bps_hz", (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)),
}


@dataclass(frozen=True, eq=False)
class FlightSlots:
    """Slot indices, times and every UAS's reference position at those slots."""

    index: np.ndarray
    t_s: np.ndarray
    position_m: np.ndarray   # (N, K, 2)
    altitude_m: np.ndarray   # (K,)
    eta: np.ndarray          # (K,)


def flight_slots(scenario: Scenario, stride: int) -> FlightSlots:
    """The default flight's positions from the planner's references, every ``stride`` slots."""
    from gcs_bs.planner import plan_references

    refs = plan_references(scenario)
    ids = [u.id for u in scenario.uas]
    n_total = max(len(refs[i]) for i in ids)
    index = np.arange(0, n_total, max(int(stride), 1))
    pos = np.stack([[refs[i].state_at(int(n))[:2] for i in ids] for n in index])
    return FlightSlots(index=index, t_s=index * scenario.control.dt_s, position_m=pos,
                       altitude_m=np.array([u.altitude_m for u in scenario.uas]),
                       eta=np.array([u.eh_efficiency for u in scenario.uas]))


def run_flight(scenario: Scenario, scheme: str, slots: FlightSlots, frame_bits: int) -> dict[str, Any]:
    """Solve every slot in order with warm start; per-slot arrays of the results."""
    import warnings

    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from protocol.link import required_rate

    warnings.filterwarnings("ignore", module="cvxpy")
    link = scenario.link
    rate = required_rate(0.0, frame_bits, link.blocklength, link.se_threshold_bps_hz)
    opt = SlotOptimiser(scenario.base_station, link)
    rng = np.random.default_rng(scenario.seed)
    prev = None
    harvest, objective, iters, served, feasible, wall = [], [], [], [], [], []
    histories = []
    for n in range(slots.index.shape[0]):
        req = SlotRequest.build(slots.position_m[n], slots.altitude_m, rate, 1.0, slots.eta)
        t0 = time.perf_counter()
        d = opt.solve(req, scheme, previous=prev, rng=rng)
        wall.append(time.perf_counter() - t0)
        prev = d
        harvest.append(d.sum_harvested_w)
        objective.append(d.normalised_objective)
        iters.append(d.iterations)
        served.append(int(np.sum(d.served)))
        feasible.append(int(np.sum(d.feasible)))
        histories.append(d.harvest_history_w)
    return {"harvest_w": np.array(harvest), "objective": np.array(objective), "iterations": np.array(iters),
            "served": np.array(served), "feasible": np.array(feasible), "wall_s": np.array(wall),
            "histories": histories}


def sweep_settings(kind: str) -> list[tuple[float, dict[str, Any]]]:
    """(x value, scenario overrides) for each point of a sweep; one point for the flight sweeps."""
    if kind in _VALUES:
        key, values = _VALUES[kind]
        return [(float(v), {key: v}) for v in values]
    return [(float("nan"), {})]


def _task(args: tuple[Scenario, dict[str, Any], str, int, int]) -> dict[str, Any]:
    from protocol.scenario_load import with_overrides

    scenario, overrides, scheme, stride, frame_bits = args
    sc = with_overrides(scenario, overrides) if overrides else scenario
    return run_flight(sc, scheme, flight_slots(sc, stride), frame_bits)


def run_sweep(kind: str, scenario: Scenario, schemes: tuple[str, ...], stride: int, frame_bits: int,
              workers: int = 2, progress: bool = True) -> tuple[list[dict[str, Any]], FlightSlots]:
    """Run a sweep; one result row per (x value, scheme) with the per-slot arrays."""
    from tqdm import tqdm

    points = sweep_settings(kind)
    jobs = [(x, ov, s) for x, ov in points for s in schemes]
    # Slow schemes first so the two workers finish together.
    order = sorted(range(len(jobs)), key=lambda j: jobs[j][2] != "paper")
    args = [(scenario, jobs[j][1], jobs[j][2], stride, frame_bits) for j in order]
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_task, a): j for a, j in zip(args, order)}
        bar = tqdm(total=len(futures), desc=f"sweep {kind}", disable=not progress, unit="run")
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            j = futures[fut]
            x, _, s = jobs[j]
            results[j] = {"x": x, "scheme": s, **fut.result()}
            bar.update(1)
        bar.close()
    return [r for r in results if r is not None], flight_slots(scenario, stride)


def write_sweep_csv(kind: str, rows: list[dict[str, Any]], slots: FlightSlots, path: Path,
                    dt_s: float) -> None:
    """The sweep's table: one line per point (or per slot / iteration for the flight sweeps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        if kind == "convergence":
            out.writerow(["scheme", "iteration", "mean_sum_harvest_w", "n_slots"])
            for r in rows:
                for it, value in enumerate(_mean_history(r["histories"]), start=1):
                    out.writerow([r["scheme"], it, f"{value:.9e}", len(r["histories"])])
        elif kind == "objective":
            out.writerow(["scheme", "slot", "t_s", "normalised_objective_per_w", "sum_harvest_w", "served", "feasible"])
            for r in rows:
                for n in range(slots.index.shape[0]):
                    out.writerow([r["scheme"], int(slots.index[n]), f"{slots.t_s[n]:.2f}", f"{r['objective'][n]:.9e}",
                                  f"{r['harvest_w'][n]:.9e}", int(r["served"][n]), int(r["feasible"][n])])
        else:
            out.writerow([kind, "scheme", "mean_sum_harvest_w", "mean_energy_per_slot_j", "mean_served",
                          "mean_feasible", "mean_iterations", "median_wall_s", "n_slots"])
            for r in rows:
                out.writerow([r["x"], r["scheme"], f"{np.mean(r['harvest_w']):.9e}",
                              f"{np.mean(r['harvest_w']) * dt_s:.9e}", f"{np.mean(r['served']):.4f}",
                              f"{np.mean(r['feasible']):.4f}", f"{np.mean(r['iterations']):.3f}",
                              f"{np.median(r['wall_s']):.6f}", len(r["harvest_w"])])


def _mean_history(histories: list[tuple[float, ...]]) -> np.ndarray:
    """Average over slots of the per-iteration harvest, each padded with its final value."""
    longest = max((len(h) for h in histories), default=0)
    padded = np.array([list(h) + [h[-1]] * (longest - len(h)) for h in histories if len(h)])
    return padded.mean(axis=0) if padded.size else np.zeros(0)


_LABELS = {"pmax": "P_max (dBm)", "antennas": "transmit antennas N_t", "threshold": "SE threshold (bit/s/Hz)"}


def plot_sweep(kind: str, rows: list[dict[str, Any]], slots: FlightSlots, path: Path, dt_s: float,
               fbl_formula: str) -> None:
    """The sweep's figure as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    schemes = list(dict.fromkeys(r["scheme"] for r in rows))
    markers = dict(zip(schemes, "osd^vx"))
    if kind == "convergence":
        for r in rows:
            hist = _mean_history(r["histories"])
            ax.plot(np.arange(1, hist.shape[0] + 1), hist * 1e6, marker=markers[r["scheme"]], label=r["scheme"])
        ax.set_xlabel("AO iteration")
        ax.set_ylabel("average sum harvested power (uW)")
        ax.set_title("Convergence (Fig. 5)")
    elif kind == "objective":
        for r in rows:
            ax.semilogy(slots.t_s, r["objective"], marker=markers[r["scheme"]], markersize=3, label=r["scheme"])
        ax.set_xlabel("time (s)")
        ax.set_ylabel("sum ell / sum P^e (1/W), ell = 1")
        ax.set_title("Normalised objective along the flight (Fig. 6)")
    else:
        for s in schemes:
            pts = sorted((r["x"], np.mean(r["harvest_w"]) * dt_s * 1e6) for r in rows if r["scheme"] == s)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker=markers[s], label=s)
        ax.set_xlabel(_LABELS[kind])
        ax.set_ylabel(f"average harvested energy per slot (uJ, dt = {dt_s:g} s)")
        ax.set_yscale("log")
        ax.set_title({"pmax": "Fig. 7", "antennas": "Fig. 8", "threshold": "Fig. 9"}[kind]
                     + f": harvested energy vs {_LABELS[kind]}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.text(0.99, 0.01, f"FBL formula: {fbl_formula}; {slots.index.shape[0]} slots", ha="right", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
