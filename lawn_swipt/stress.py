"""Plan and fly a random scenario corpus and say how safe it was (issue 15's figures).

Each scenario seed of :mod:`protocol.scenario_random` is generated, planned once
(:func:`gcs_bs.planner.plan_references`) and flown for every flight seed (the wind and decode
draws of run ``seed_index``) and link, in process (:func:`lawn_swipt.loop.fly`, what
``lawn-swipt track`` runs) and optionally as a real SITL run (:class:`lawn_swipt.launch.SitlRun`,
what ``lawn-swipt run`` launches). Links: ``lossless`` is perfect delivery in process and a block
error target of 1e-9 over SITL; ``lossy`` is the scenario's own link (target 1e-3): in process
each command is lost with that probability (:func:`lawn_swipt.loop.fly`'s ``link_eps``, or
``loss`` if given: a harsher stand-in such as 5 %), over SITL the vehicles draw decodes from
the SINR they truly receive.

Every figure uses the project's one definition of it: NFZ clearance
(:meth:`protocol.scenario.NfzSet.min_clearance_m`, the planner's
:func:`gcs_bs.planner.reference_clearance`), arrival (:meth:`protocol.scenario.Scenario.has_arrived`,
as the loop and the log summary apply it), duration against the straight-line time
(:func:`lawn_swipt.cli.plan_cmd.reference_figures`, what ``plan`` prints) and, for SITL logs,
the flight's records (:func:`logs.summary.flight_records` through :func:`logs.summary.summarise_run`).
The table is :mod:`lawn_swipt.stress_table`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gcs_bs.errors import GcsUserError
from gcs_bs.planner import Reference, plan_references
from lawn_swipt.cli.plan_cmd import reference_figures
from lawn_swipt.loop import ControllerSpec, UasTrack, fly
from protocol.errors import ProtocolUserError
from protocol.scenario import Scenario
from protocol.scenario_load import with_overrides
from protocol.scenario_random import RandomScenarioOptions, generate_scenario

if TYPE_CHECKING:
    from logs.reader import RunLog

__all__ = [
    "LINKS",
    "LOSSLESS_EPS",
    "FlightOutcome",
    "FlightResult",
    "ReferenceOutcome",
    "ScenarioResult",
    "StressOptions",
    "fly_sitl",
    "link_scenario",
    "run_corpus",
    "sitl_outcome",
    "stress_scenario",
]

#: The link kinds a corpus is flown over.
LINKS: tuple[str, ...] = ("lossless", "lossy")
#: The block error target of a "lossless" SITL run: no command block fails in a flight (as
#: ``tests/test_sitl_vs_track.py``'s comparison needs).
LOSSLESS_EPS = 1e-9


@dataclass(frozen=True)
class ReferenceOutcome:
    """One planned reference: its clearance (to the physical edge and to the margin), arrival, duration."""

    uas_id: int
    arrived: bool
    min_edge_m: float  # inf with no NFZ
    min_margin_m: float
    zone: str
    t_s: float
    duration_s: float
    straight_line_s: float
    duration_ratio: float


@dataclass(frozen=True)
class FlightOutcome:
    """One UAS's flight: its smallest clearance (and to which zone), arrival, hold exposure, and why it missed."""

    uas_id: int
    min_clearance_m: float  # to the physical edge over the flight; inf with no NFZ
    zone: str
    arrived: bool
    hold_slots: int  # slots flown with no command (failsafe hold, or waiting after arrival): SITL only
    hold_min_clearance_m: float  # inf without hold slots
    lost_commands: int
    miss: str  # "" when it arrived


@dataclass(frozen=True)
class FlightResult:
    """One flight of a scenario: where (``track`` in process, ``sitl``), which link and flight seed."""

    mode: str
    link: str
    flight_seed: int
    uas: tuple[FlightOutcome, ...]
    run_dir: str = ""
    end_reason: str = ""


@dataclass(frozen=True)
class ScenarioResult:
    """One corpus scenario: its classes, or why it was refused; its references and flights."""

    seed: int
    classes: tuple[str, ...]
    n_uas: int
    n_nfz: int
    refused: str  # "" when it planned
    references: tuple[ReferenceOutcome, ...]
    flights: tuple[FlightResult, ...]

    def as_dict(self) -> dict:
        """JSON-ready (an infinite clearance, no NFZ, becomes null)."""
        out = _finite(asdict(self))
        assert isinstance(out, dict)
        return out

    @classmethod
    def from_dict(cls, row: dict) -> ScenarioResult:
        """The result :meth:`as_dict` wrote (null clearances read back as inf)."""

        def inf(x: float | None) -> float:
            return math.inf if x is None else float(x)

        refs = tuple(
            ReferenceOutcome(**{**r, "min_edge_m": inf(r["min_edge_m"]), "min_margin_m": inf(r["min_margin_m"])})
            for r in row["references"]
        )
        flights = tuple(
            FlightResult(
                **{
                    **f,
                    "uas": tuple(
                        FlightOutcome(
                            **{
                                **u,
                                "min_clearance_m": inf(u["min_clearance_m"]),
                                "hold_min_clearance_m": inf(u["hold_min_clearance_m"]),
                            }
                        )
                        for u in f["uas"]
                    ),
                }
            )
            for f in row["flights"]
        )
        return cls(row["seed"], tuple(row["classes"]), row["n_uas"], row["n_nfz"], row["refused"], refs, flights)


def _finite(value: object) -> object:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def link_scenario(scenario: Scenario, link: str) -> Scenario:
    """The scenario a SITL run of ``link`` flies: lossless sets the block error target to 1e-9."""
    if link == "lossless":
        return with_overrides(scenario, {"link.target_eps": LOSSLESS_EPS})
    return scenario


def _reference_outcome(scenario: Scenario, ref: Reference) -> ReferenceOutcome:
    fig = reference_figures(scenario, ref)
    edge, margin = fig["min_clearance_edge_m"], fig["min_clearance_margin_m"]
    return ReferenceOutcome(
        ref.uas_id,
        bool(ref.arrived),
        math.inf if edge is None else float(edge),
        math.inf if margin is None else float(margin),
        fig["nearest_nfz"],
        float(fig["nearest_t_s"]),
        float(ref.duration_s),
        float(fig["straight_line_s"]),
        float(fig["duration_ratio"]),
    )


def _nearest(clearance: dict[str, float]) -> tuple[float, str]:
    if not clearance:
        return math.inf, ""
    name = min(clearance, key=clearance.__getitem__)
    return clearance[name], name


def _track_miss(scenario: Scenario, ref: Reference, track: UasTrack) -> str:
    """Why an in-process flight did not arrive, in one line."""
    uas = scenario.uas_by_id(track.uas_id)
    dest = np.asarray(uas.destination_m, dtype=float)
    end = float(np.hypot(*(track.state[-1, :2] - dest)))
    if not ref.arrived:
        return f"its reference does not arrive (ends {math.dist(ref.state[-1, :2], dest):.1f} m from the destination)"
    err = np.hypot(track.state[:, 0] - track.ref_state[:, 0], track.state[:, 1] - track.ref_state[:, 1])
    worst = int(np.argmax(err))
    extra = f"; {track.failed_solves} fallback solves" if track.failed_solves else ""
    extra += f"; {track.lost_commands} commands lost" if track.lost_commands else ""
    return (
        f"not within {scenario.stream.arrival_radius_m:g} m of the destination by t = {track.t_s[-1]:.1f} s "
        f"(reference arrives at {ref.duration_s:.1f} s), {end:.1f} m away at the end; largest tracking error "
        f"{err[worst]:.1f} m at t = {track.t_s[worst]:.1f} s{extra}"
    )


def _track_flights(
    scenario: Scenario,
    refs: dict[int, Reference],
    spec: ControllerSpec,
    flight_seeds: int,
    links: tuple[str, ...],
    loss: float | None = None,
) -> list[FlightResult]:
    flights = []
    for link in links:
        eps = (scenario.link.target_eps if loss is None else loss) if link == "lossy" else None
        for j in range(flight_seeds):
            result = fly(scenario, refs, spec, j, link_eps=eps)
            uas = []
            for t in result.tracks:
                clear, zone = _nearest(t.clearance_m)
                miss = "" if t.arrived else _track_miss(scenario, refs[t.uas_id], t)
                uas.append(FlightOutcome(t.uas_id, clear, zone, t.arrived, 0, math.inf, t.lost_commands, miss))
            flights.append(FlightResult("track", link, j, tuple(uas)))
    return flights


def stress_scenario(
    seed: int, flight_seeds: int, links: tuple[str, ...], spec: ControllerSpec, loss: float | None = None
) -> tuple[ScenarioResult, Scenario | None]:
    """Generate, plan and fly (in process) corpus scenario ``seed``: a pool task (``loss``: the
    in-process lossy link's command loss probability, None for the scenario's block error target).

    Returns the result and the scenario (None when it could not be generated). A scenario the
    generator or the planner refuses is a user error of theirs: its one line is kept as the reason.
    """
    try:
        generated = generate_scenario(RandomScenarioOptions(seed=seed))
    except ProtocolUserError as exc:
        return ScenarioResult(seed, (), 0, 0, f"not generated: {exc}", (), ()), None
    scenario = generated.scenario
    head = (seed, generated.classes, len(scenario.uas), len(scenario.nfz))
    try:
        refs = plan_references(scenario)
    except GcsUserError as exc:
        return ScenarioResult(*head, f"plan: {exc}", (), ()), scenario
    references = tuple(_reference_outcome(scenario, refs[k]) for k in sorted(refs))
    flights = _track_flights(scenario, refs, spec, flight_seeds, links, loss)
    return ScenarioResult(*head, "", references, tuple(flights)), scenario


def _hold_exposure(run: RunLog, scenario: Scenario, uas_id: int) -> tuple[int, float]:
    """Slots UAS ``uas_id`` flew with no command received (failsafe hold, or waiting after its last
    command until the run ended), and its smallest NFZ clearance over them (inf: none)."""
    from logs.records import LinkDrawRecord, TruthRecord

    commanded = {d.slot for d in run.records(LinkDrawRecord, f"uas{uas_id}")}
    rows = sorted(run.records(TruthRecord, f"uas{uas_id}"), key=lambda r: r.slot)
    held = [i for i, r in enumerate(rows) if r.slot not in commanded]
    # an uncommanded slot n is flown from row n to row n + 1: both ends are the hold's
    ends = sorted({j for i in held for j in (i, i + 1) if j < len(rows)})
    if not ends:
        return 0, math.inf
    xy = np.array([[rows[j].x_m, rows[j].y_m] for j in ends])
    t = np.array([rows[j].t_s for j in ends])
    clear, _ = _nearest(scenario.nfz_set.min_clearance_m(xy, t))
    return len(held), clear


def fly_sitl(scenario: Scenario, seed: int, link: str, controller: str, scheme: str, run_dir: Path) -> FlightResult:
    """Fly ``scenario`` (corpus seed ``seed``) as a lockstep SITL run over ``link``; its outcome from the logs."""
    from lawn_swipt.launch import LaunchError, RunOptions, SitlRun

    flown = link_scenario(scenario, link)
    options = RunOptions(lockstep=True, scheme=scheme, controller=controller)
    with SitlRun(flown, run_dir, options) as run:
        status = run.wait()
    if status != 0:
        raise LaunchError(f"corpus seed {seed}: the GCS exited with status {status}; see {run_dir / 'gcs.stderr'}")
    return sitl_outcome(flown, run_dir)


def sitl_outcome(flown: Scenario, run_dir: Path) -> FlightResult:
    """A finished SITL run's outcome from its logs (``flown``: the scenario it flew, link included)."""
    from logs.reader import open_run
    from logs.summary import summarise_run

    link = "lossless" if flown.link.target_eps <= LOSSLESS_EPS else "lossy"
    summary = summarise_run(run_dir)
    log = open_run(run_dir)
    uas = []
    for u in summary.uas:
        clear, zone = _nearest(u.clearance_m)
        hold_slots, hold_clear = _hold_exposure(log, flown, u.uas_id)
        miss = ""
        if not u.arrived:
            miss = (
                f"never within {flown.stream.arrival_radius_m:g} m of the destination in {u.slots} slots "
                f"(run: {summary.end_reason}); max tracking error {u.max_error_m:.1f} m, "
                f"{u.decode_failures} decode failures{', lost' if u.lost else ''}"
            )
        uas.append(FlightOutcome(u.uas_id, clear, zone, u.arrived, hold_slots, hold_clear, u.decode_failures, miss))
    return FlightResult("sitl", link, 0, tuple(uas), str(run_dir), summary.end_reason)


@dataclass(frozen=True)
class StressOptions:
    """What ``lawn-swipt stress`` was asked for."""

    scenarios: int
    seed_start: int = 0
    flight_seeds: int = 1
    links: tuple[str, ...] = LINKS
    controller: str = "mpc"
    sitl: int = 0
    sitl_scheme: str = "exact"
    workers: int = 1
    #: the in-process lossy link's command loss probability (None: the scenario's target eps)
    loss: float | None = None


def run_corpus(
    options: StressOptions, sitl_dir: Path | None = None, progress: Callable[[ScenarioResult], None] | None = None
) -> list[ScenarioResult]:
    """Every scenario of ``options`` planned and flown in process on ``workers`` processes (inline
    with one), then the first ``sitl`` planned ones (by seed) as SITL runs under ``sitl_dir``;
    the results in seed order. ``progress`` is called with each scenario's result once it is flown
    in process, and again with its SITL flights added."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    spec = ControllerSpec(options.controller)
    seeds = range(options.seed_start, options.seed_start + options.scenarios)
    done: dict[int, tuple[ScenarioResult, Scenario | None]] = {}
    if options.workers <= 1:
        for seed in seeds:
            done[seed] = stress_scenario(seed, options.flight_seeds, options.links, spec, options.loss)
            if progress is not None:
                progress(done[seed][0])
    else:
        with ProcessPoolExecutor(max_workers=options.workers) as pool:
            futures = {
                pool.submit(stress_scenario, s, options.flight_seeds, options.links, spec, options.loss): s
                for s in seeds
            }
            for fut in as_completed(futures):
                done[futures[fut]] = fut.result()
                if progress is not None:
                    progress(done[futures[fut]][0])
    results = [done[s][0] for s in seeds]
    if options.sitl:
        if sitl_dir is None:
            raise ValueError("SITL runs need a directory")  # a bug of the caller
        flown = 0
        for i, seed in enumerate(seeds):
            result, scenario = done[seed]
            if flown >= options.sitl:
                break
            if result.refused or scenario is None:
                continue
            runs = tuple(
                fly_sitl(scenario, seed, link, options.controller, options.sitl_scheme, sitl_dir / f"{seed}-{link}")
                for link in options.links
            )
            results[i] = replace(result, flights=result.flights + runs)
            flown += 1
            if progress is not None:
                progress(results[i])
    return results
