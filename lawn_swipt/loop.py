"""The in-process closed loop: every UAS flown by its controller with perfect command delivery.

It is written as the two steps the networked processes run: a controller step
(``controller.step(estimate, n, reference) -> Command``, the GCS side) and a vehicle step
(:func:`vehicle_step`, the vehicle side: command in, next state out). The estimate the GCS
receives is what the vehicle reports (:meth:`uas_sim.dynamics.TruthModel.observed_state`).

Time alignment: the flown position at slot n (before the slot's command acts) is compared
with the reference at slot n. A UAS is done at the first slot at which its reference has
ended and it lies within the arrival radius of its destination; its metrics cover slots
0..done. The run ends when every UAS is done, or ``grace_s`` after the longest reference.
Random draws: the wind of UAS k in run ``seed_index`` and the run's entry points come from
:mod:`protocol.seeding` (``wind_rng``, ``entry_point_rng``), so every controller of one seed
sees the same wind and entries (common random numbers) and each task is reproducible on its own.

A lossy link (``fly(..., link_eps=eps)``): each command is lost with probability ``eps`` (the
block error target the slot optimiser meets when it serves a UAS, g = g_min), drawn from the
vehicle receiver's own stream (``decode_uniform``); as in the networked run the vehicle then
flies its last decoded input (``link.decode_failure_policy`` hold; zero_increment: none) and
the controller's memory is reset to what was flown (``SlotDecider.absorb``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gcs_bs.control import Command, Controller, make_controller
from gcs_bs.planner import PlannerError, Reference, plan_reference
from lawn_swipt.errors import UsageError
from protocol.scenario import Scenario
from protocol.seeding import decode_uniform, entry_point_rng, wind_rng
from uas_sim.dynamics import TruthModel, truth_model_for

__all__ = [
    "PAPER_SPECS",
    "ControllerSpec",
    "TrackResult",
    "UasTrack",
    "fly",
    "plan_for_seed",
    "random_entry_points",
    "run_seed",
    "vehicle_step",
]

GRACE_S = 20.0


@dataclass(frozen=True)
class ControllerSpec:
    """Which controller to build: kind (mpc, lqr, pid), MPC horizon and keep-out rows."""

    kind: str
    horizon: int | None = None
    keep_out: bool | None = None

    @property
    def label(self) -> str:
        if self.kind != "mpc":
            return self.kind
        tag = f"mpc-N{self.horizon}" if self.horizon is not None else "mpc"
        return tag + ("-nokeepout" if self.keep_out is False else "")

    def build(self, scenario: Scenario) -> Controller:
        return make_controller(self.kind, scenario, horizon=self.horizon, keep_out=self.keep_out)


#: Fig. 4's controllers: MPC with Nc = 10 and 20, LQR and PID.
PAPER_SPECS: tuple[ControllerSpec, ...] = (
    ControllerSpec("mpc", 10),
    ControllerSpec("mpc", 20),
    ControllerSpec("lqr"),
    ControllerSpec("pid"),
)


@dataclass(frozen=True, eq=False)
class UasTrack:
    """One UAS's flight: states and references at slots 0..done, and its metrics."""

    uas_id: int
    t_s: np.ndarray
    state: np.ndarray
    ref_state: np.ndarray
    u: np.ndarray
    r_st_bits: np.ndarray
    solve_time_s: np.ndarray
    rmse_m: float
    max_error_m: float
    clearance_m: dict[str, float]
    arrived: bool
    arrival_time_s: float
    failed_solves: int
    lost_commands: int = 0

    @property
    def min_clearance_m(self) -> float:
        """Smallest clearance to any NFZ (inf with none)."""
        return min(self.clearance_m.values(), default=math.inf)

    def summary(self) -> dict:
        """JSON-ready metrics."""
        return {
            "uas_id": self.uas_id,
            "rmse_m": self.rmse_m,
            "max_error_m": self.max_error_m,
            "min_clearance_m": self.min_clearance_m,
            "clearance_m": self.clearance_m,
            "arrived": self.arrived,
            "arrival_time_s": self.arrival_time_s,
            "slots": int(self.t_s.shape[0]),
            "failed_solves": self.failed_solves,
            "lost_commands": self.lost_commands,
            "median_solve_time_s": float(np.median(self.solve_time_s)) if self.solve_time_s.size else 0.0,
            "max_r_st_bits": float(np.max(self.r_st_bits)) if self.r_st_bits.size else 0.0,
        }


@dataclass(frozen=True, eq=False)
class TrackResult:
    """One closed-loop run of all UAS with one controller."""

    label: str
    seed_index: int
    starts_m: dict[int, tuple[float, float]]
    tracks: tuple[UasTrack, ...]

    def summary(self) -> dict:
        return {
            "controller": self.label,
            "seed_index": self.seed_index,
            "starts_m": {str(k): list(v) for k, v in self.starts_m.items()},
            "uas": [t.summary() for t in self.tracks],
        }


def vehicle_step(vehicle: TruthModel, command: Command, dt_s: float) -> np.ndarray:
    """The vehicle side of a slot: apply the command's setpoint for ``dt_s``; returns the new state."""
    return vehicle.step(command.u, dt_s)


def fly(
    scenario: Scenario,
    references: dict[int, Reference],
    spec: ControllerSpec,
    seed_index: int = 0,
    grace_s: float = GRACE_S,
    starts_m: dict[int, tuple[float, float]] | None = None,
    link_eps: float | None = None,
) -> TrackResult:
    """Fly every UAS of ``references`` from its reference's first state; returns states and metrics.

    ``link_eps``: None for perfect command delivery, else each command's loss probability (module doc).
    """
    dt = scenario.control.dt_s
    ids = sorted(references)
    ctrl = {k: spec.build(scenario) for k in ids}
    veh = {k: truth_model_for(scenario, references[k].state[0], wind_rng(scenario.seed, k, seed_index)) for k in ids}
    fleet = {k: scenario.uas_by_id(k) for k in ids}
    n_max = max(len(references[k]) for k in ids) + int(math.ceil(grace_s / dt))
    rec: dict[int, dict[str, list]] = {k: {"x": [], "u": [], "rst": [], "ts": []} for k in ids}
    first_arrival: dict[int, int | None] = {k: None for k in ids}
    failed = {k: 0 for k in ids}
    lost = {k: 0 for k in ids}
    applied = {k: np.zeros(2) for k in ids}  # the vehicle's last decoded input (lossy link)
    hold = scenario.link.decode_failure_policy == "hold"
    active = set(ids)
    for n in range(n_max):
        for k in sorted(active):
            state = veh[k].state
            rec[k]["x"].append(state)
            near = bool(scenario.has_arrived(fleet[k], state[:2]))
            if near and first_arrival[k] is None:
                first_arrival[k] = n
            if near and n >= len(references[k]) - 1:
                active.discard(k)
                rec[k]["u"].append(np.zeros(2))
                rec[k]["rst"].append(0.0)
                rec[k]["ts"].append(0.0)
                continue
            command = ctrl[k].step(veh[k].observed_state(), n, references[k])
            failed[k] += command.status.startswith("fallback")
            if link_eps is not None:
                if decode_uniform(scenario.seed, k, n, seed_index) < link_eps:
                    lost[k] += 1
                    applied[k] = applied[k] if hold else np.zeros(2)
                    ctrl[k].reset(applied[k])
                    command = replace(command, u=applied[k])
                else:
                    applied[k] = np.asarray(command.u, dtype=float)
            vehicle_step(veh[k], command, dt)
            rec[k]["u"].append(command.u)
            rec[k]["rst"].append(command.r_st_bits)
            rec[k]["ts"].append(command.solve_time_s)
        if not active:
            break
    tracks = []
    for k in ids:
        x = np.array(rec[k]["x"])
        n_slots = x.shape[0]
        t = np.arange(n_slots) * dt
        ref = references[k]
        ref_state = np.array([ref.state_at(n) for n in range(n_slots)])
        err = np.hypot(x[:, 0] - ref_state[:, 0], x[:, 1] - ref_state[:, 1])
        fa = first_arrival[k]
        tracks.append(
            UasTrack(
                k,
                t,
                x,
                ref_state,
                np.array(rec[k]["u"]),
                np.array(rec[k]["rst"]),
                np.array(rec[k]["ts"]),
                float(np.sqrt(np.mean(err**2))),
                float(err.max()),
                scenario.nfz_set.min_clearance_m(x[:, :2], t),
                fa is not None,
                math.nan if fa is None else fa * dt,
                failed[k],
                lost[k],
            )
        )
    starts = starts_m or {k: (float(references[k].state[0, 0]), float(references[k].state[0, 1])) for k in ids}
    return TrackResult(spec.label, seed_index, starts, tuple(tracks))


def random_entry_points(
    scenario: Scenario,
    rng: np.random.Generator,
    clear_m: float = 20.0,
    min_distance_m: float = 150.0,
    max_draws: int = 10000,
) -> dict[int, tuple[float, float]]:
    """One entry point per UAS, uniform on the airspace boundary (as Section VI's random entries).

    A draw is kept when it lies more than ``clear_m`` outside every NFZ's radius + margin
    (at t = 0) and at least ``min_distance_m`` from the UAS's destination (no trivial flights).
    """
    a = scenario.airspace
    w, h = a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m
    zones = scenario.nfz_set
    out: dict[int, tuple[float, float]] = {}
    for vehicle in scenario.uas:
        for _ in range(max_draws):
            s = rng.uniform(0.0, 2.0 * (w + h))
            if s < w:
                p = (a.x_min_m + s, a.y_min_m)
            elif s < w + h:
                p = (a.x_max_m, a.y_min_m + s - w)
            elif s < 2 * w + h:
                p = (a.x_max_m - (s - w - h), a.y_max_m)
            else:
                p = (a.x_min_m, a.y_max_m - (s - 2 * w - h))
            ok = bool(np.all(zones.clearance_m(p, 0.0) > zones.margin_m + clear_m))
            if ok and math.hypot(p[0] - vehicle.destination_m[0], p[1] - vehicle.destination_m[1]) >= min_distance_m:
                out[vehicle.id] = (float(p[0]), float(p[1]))
                break
        else:
            raise UsageError(f"no admissible boundary entry point for UAS {vehicle.id} in {max_draws} draws")
    return out


def plan_for_seed(
    scenario: Scenario, seed_index: int, max_attempts: int = 20
) -> tuple[dict[int, tuple[float, float]], dict[int, Reference]]:
    """Entry points and references of run ``seed_index``: the scenario's starts for 0, random ones after.

    A random entry whose reference does not arrive (or cannot be planned) is redrawn from
    the same Generator, so the result is still a function of the seed alone.
    """
    if seed_index == 0:
        starts = {u.id: (float(u.start_m[0]), float(u.start_m[1])) for u in scenario.uas}
        return starts, {u.id: plan_reference(scenario, u) for u in scenario.uas}
    rng = entry_point_rng(scenario.seed, seed_index)
    starts, refs = {}, {}
    for vehicle in scenario.uas:
        for _ in range(max_attempts):
            p = random_entry_points(scenario, rng)[vehicle.id]
            try:
                ref = plan_reference(scenario, vehicle, start_override=p)
            except PlannerError:
                continue
            if ref.arrived:
                starts[vehicle.id], refs[vehicle.id] = p, ref
                break
        else:
            raise UsageError(f"no plannable entry point for UAS {vehicle.id} in {max_attempts} attempts")
    return starts, refs


def run_seed(
    scenario: Scenario, seed_index: int, specs: tuple[ControllerSpec, ...], keep_tracks: bool = False
) -> list[TrackResult]:
    """Plan run ``seed_index`` once and fly it with every controller in ``specs`` (a pool task)."""
    starts, refs = plan_for_seed(scenario, seed_index)
    results = []
    for spec in specs:
        res = fly(scenario, refs, spec, seed_index, starts_m=starts)
        if not keep_tracks:
            res = TrackResult(
                res.label,
                res.seed_index,
                res.starts_m,
                tuple(
                    UasTrack(
                        t.uas_id,
                        t.t_s[:0],
                        t.state[:0],
                        t.ref_state[:0],
                        t.u[:0],
                        t.r_st_bits,
                        t.solve_time_s,
                        t.rmse_m,
                        t.max_error_m,
                        t.clearance_m,
                        t.arrived,
                        t.arrival_time_s,
                        t.failed_solves,
                        t.lost_commands,
                    )
                    for t in res.tracks
                ),
            )
        results.append(res)
    return results
