"""The paper's Figs. 5-9 over the default flight: convergence, objective over time, and the
average harvested energy against Pmax, Nt and the SE threshold, for every scheme.

Positions come from the planner's references (``gcs_bs.planner.plan_references``), one
slot every ``stride`` slots. Each (setting, scheme) pair runs the slots in order in its own
task (tasks spread over a process pool). Every sweep warm-starts each slot from the previous
one, as the station does, except ``convergence``: Fig. 5 shows the AO from its default
start, so every slot is solved cold. The sweeps have no tracking loop, so every MPC cost
ell_k is 1: the fairness scheme is then max-min P^e and the normalised objective is
K / sum P^e. R_req = max(0, D/l, SE threshold) (R_st = 0, NOTES 2).

A UAS the optimiser cannot serve gets no data stream and its beam power becomes energy, so a
scheme serving fewer UAS harvests more: every row keeps the per-slot served count.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs_bs.beamforming.sweep_plot import plot_sweep
from gcs_bs.beamforming.sweep_stats import CONVERGED_WITHIN, iterations_to_within, mean_history
from gcs_bs.solver_guard import FaultInjector
from protocol.scenario import Scenario

__all__ = [
    "CONVERGED_WITHIN",
    "SWEEPS",
    "FlightSlots",
    "flight_slots",
    "iterations_to_within",
    "mean_history",
    "plot_sweep",
    "run_flight",
    "sweep_settings",
    "write_sweep_csv",
]

SWEEPS: tuple[str, ...] = ("pmax", "antennas", "threshold", "convergence", "objective")

#: x values of the three value sweeps. The SE threshold starts below the D/l floor
#: (0.375 bit/use at D = 384 bits, l = 1024) where it has no effect, and goes up until at
#: most one UAS at a time can be served (the three channels are nearly collinear).
_VALUES: dict[str, tuple[str, tuple[float, ...]]] = {
    "pmax": ("base_station.pmax_dbm", (25.0, 30.0, 35.0, 40.0, 45.0)),
    "antennas": ("base_station.n_antennas", (2, 4, 6, 8, 10)),
    "threshold": ("link.se_threshold_bps_hz", (0.25, 0.375, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)),
}


@dataclass(frozen=True, eq=False)
class FlightSlots:
    """Slot indices, times and every UAS's reference position at those slots."""

    index: np.ndarray
    t_s: np.ndarray
    position_m: np.ndarray  # (N, K, 2)
    altitude_m: np.ndarray  # (K,)
    eta: np.ndarray  # (K,)


def flight_slots(scenario: Scenario, stride: int) -> FlightSlots:
    """The default flight's positions from the planner's references, every ``stride`` slots."""
    from gcs_bs.planner import plan_references

    refs = plan_references(scenario)
    ids = [u.id for u in scenario.uas]
    n_total = max(len(refs[i]) for i in ids)
    index = np.arange(0, n_total, max(int(stride), 1))
    pos = np.stack([[refs[i].state_at(int(n))[:2] for i in ids] for n in index])
    return FlightSlots(
        index=index,
        t_s=index * scenario.control.dt_s,
        position_m=pos,
        altitude_m=np.array([u.altitude_m for u in scenario.uas]),
        eta=np.array([u.eh_efficiency for u in scenario.uas]),
    )


def run_flight(
    scenario: Scenario,
    scheme: str,
    slots: FlightSlots,
    frame_bits: int,
    warm_start: bool = True,
    faults: FaultInjector | None = None,
) -> dict[str, Any]:
    """Solve every slot in order (warm-started from the previous one unless told not to).

    Returns per-slot arrays: ``harvest_w`` (sum P^e), ``objective`` (sum ell / sum P^e, 1/W),
    ``iterations``, ``served`` / ``feasible`` counts, ``served_mask`` and ``harvest_uas_w`` (N, K), ``wall_s``, the slot ``index`` and
    ``t_s``, and ``histories`` (sum P^e after every AO iteration, W). A slot whose solver fails
    (``SolverFailure``: the paper scheme's cvxpy/Clarabel steps do, now and then) gets the
    station's safe decision (``fallback.fallback_decision``) and ``fallback`` 1, so one slot
    never loses a flight's results.
    """
    import warnings

    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from gcs_bs.beamforming.fallback import fallback_decision
    from gcs_bs.solver_guard import SolverFailure
    from protocol.link import required_rate
    from protocol.seeding import tool_rng

    warnings.filterwarnings("ignore", module="cvxpy")
    link = scenario.link
    rate = required_rate(0.0, frame_bits, link.blocklength, link.se_threshold_bps_hz)
    opt = SlotOptimiser(scenario.base_station, link, faults=faults)
    rng = tool_rng(scenario.seed)
    prev = None
    harvest, objective, iters, served, feasible, wall, masks = [], [], [], [], [], [], []
    histories, per_uas, fallbacks = [], [], []
    for n in range(slots.index.shape[0]):
        req = SlotRequest.build(slots.position_m[n], slots.altitude_m, rate, 1.0, slots.eta)
        if faults is not None:  # tests: the same injected solver failures as the station's
            faults.arm(n)
        t0 = time.perf_counter()
        try:
            d = opt.solve(req, scheme, previous=prev if warm_start else None, rng=rng)
            fallbacks.append(0)
        except SolverFailure:  # as the station answers it: the closed-form safe decision, counted
            d, _ = fallback_decision(opt, req, scheme, prev if warm_start else None)
            fallbacks.append(1)
        wall.append(time.perf_counter() - t0)
        prev = d
        harvest.append(d.sum_harvested_w)
        objective.append(d.normalised_objective)
        iters.append(d.iterations)
        served.append(int(np.sum(d.served)))
        masks.append(d.served.copy())
        per_uas.append(d.harvested_w.copy())
        feasible.append(int(np.sum(d.feasible)))
        histories.append(d.harvest_history_w)
    return {
        "harvest_w": np.array(harvest),
        "objective": np.array(objective),
        "iterations": np.array(iters),
        "served": np.array(served),
        "served_mask": np.array(masks),
        "harvest_uas_w": np.array(per_uas),
        "feasible": np.array(feasible),
        "wall_s": np.array(wall),
        "fallback": np.array(fallbacks, dtype=int),
        "index": slots.index.copy(),
        "t_s": slots.t_s.copy(),
        "histories": histories,
        "rate_req": rate,
        "n_uas": int(slots.position_m.shape[1]),
    }


def sweep_settings(kind: str) -> list[tuple[float, dict[str, Any]]]:
    """(x value, scenario overrides) for each point of a sweep; one point for the flight sweeps."""
    if kind in _VALUES:
        key, values = _VALUES[kind]
        return [(float(v), {key: v}) for v in values]
    return [(float("nan"), {})]


def write_sweep_csv(kind: str, rows: list[dict[str, Any]], slots: FlightSlots, path: Path, dt_s: float) -> None:
    """The sweep's table: one line per point (or per slot / iteration for the flight sweeps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        out = csv.writer(fh)
        if kind == "convergence":
            _convergence_rows(out, rows)
        elif kind == "objective":
            _objective_rows(out, rows)
        else:
            _value_rows(out, kind, rows, dt_s)


def _convergence_rows(out: Any, rows: list[dict[str, Any]]) -> None:
    """Fig. 5: the mean harvest after every AO iteration, per scheme."""
    out.writerow(
        [
            "scheme",
            "iteration",
            "mean_sum_harvest_w",
            "mean_fraction_of_final",
            "n_slots",
            "mean_iterations",
            "max_iterations",
            f"mean_iterations_to_{CONVERGED_WITHIN:g}",
        ]
    )
    for r in rows:
        absolute = mean_history(r["histories"])
        frac = mean_history(r["histories"], normalise=True)
        within = np.mean([iterations_to_within(h) for h in r["histories"]])
        for it in range(absolute.shape[0]):
            out.writerow(
                [
                    r["scheme"],
                    it + 1,
                    f"{absolute[it]:.9e}",
                    f"{frac[it]:.9f}",
                    len(r["histories"]),
                    f"{np.mean(r['iterations']):.3f}",
                    int(np.max(r["iterations"])),
                    f"{within:.3f}",
                ]
            )


def _objective_rows(out: Any, rows: list[dict[str, Any]]) -> None:
    """Fig. 6: the normalised objective of every slot, per scheme."""
    out.writerow(
        [
            "scheme",
            "slot",
            "t_s",
            "normalised_objective_per_w",
            "sum_harvest_w",
            "served",
            "feasible",
            "iterations",
            "wall_s",
        ]
    )
    for r in rows:
        for n in range(r["index"].shape[0]):
            out.writerow(
                [
                    r["scheme"],
                    int(r["index"][n]),
                    f"{r['t_s'][n]:.2f}",
                    f"{r['objective'][n]:.9e}",
                    f"{r['harvest_w'][n]:.9e}",
                    int(r["served"][n]),
                    int(r["feasible"][n]),
                    int(r["iterations"][n]),
                    f"{r['wall_s'][n]:.6f}",
                ]
            )


def _value_rows(out: Any, kind: str, rows: list[dict[str, Any]], dt_s: float) -> None:
    """Figs. 7-9: one line per (x value, scheme)."""
    out.writerow(
        [
            kind,
            "scheme",
            "rate_req_bit_per_use",
            "mean_sum_harvest_w",
            "mean_energy_per_slot_j",
            "mean_served",
            "min_served",
            "fraction_all_served",
            "mean_feasible",
            "mean_iterations",
            "max_iterations",
            "median_wall_s",
            "n_slots",
        ]
    )
    for r in rows:
        out.writerow(
            [
                r["x"],
                r["scheme"],
                f"{r['rate_req']:.6f}",
                f"{np.mean(r['harvest_w']):.9e}",
                f"{np.mean(r['harvest_w']) * dt_s:.9e}",
                f"{np.mean(r['served']):.4f}",
                int(np.min(r["served"])),
                f"{np.mean(r['served'] == r['n_uas']):.4f}",
                f"{np.mean(r['feasible']):.4f}",
                f"{np.mean(r['iterations']):.3f}",
                int(np.max(r["iterations"])),
                f"{np.median(r['wall_s']):.6f}",
                len(r["harvest_w"]),
            ]
        )
