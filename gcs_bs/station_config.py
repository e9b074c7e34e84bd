"""The station's settings (:class:`StationConfig`), the run's outcome (:class:`StationResult`)
and the real-time slot's schedule and beamforming budget: the values ``gcs_bs.station`` runs on,
apart from the loop itself."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcs_bs.beamforming.budget import SlotBudget
from protocol.mavlink import SigningConfig
from protocol.scenario import Scenario

__all__ = ["MIN_BEAM_FRACTION", "StationConfig", "StationResult", "beam_budget", "next_realtime_slot"]


@dataclass(frozen=True)
class StationConfig:
    """How the station runs."""

    scenario: Scenario
    seed: int
    scheme: str = "exact"
    controller: str = "mpc"
    lockstep: bool = True
    duration_s: float | None = None
    report_timeout_s: float = 2.0
    lost_after_s: float = 3.0
    start_timeout_s: float = 60.0
    signing: SigningConfig | None = None
    keepalive_s: float = 0.5
    resume_margin_s: float = 1.0
    #: run the controllers in a worker process beside the beamforming (identical commands)
    controller_worker: bool = False
    #: lockstep no faster than this many times real time (None: as fast as the vehicles answer)
    speedup: float | None = None
    #: real time only: a slot's beamforming stops refining this fraction of dt after it starts,
    #: on its best certified point (``gcs_bs.beamforming.budget``; None: never)
    beam_budget_fraction: float | None = 0.5
    #: real time only: and stops at this fraction of dt even before a certified point, on the
    #: safe decision (the previous slot's beams at the new channels; None: never). The rest of
    #: dt is for the solve in progress, the commands, their datagrams and the log
    beam_deadline_fraction: float | None = 0.7
    #: tests only: the first beamforming solver call of every N-th slot fails (0: never)
    inject_solver_failure_every: int = 0
    #: tests only: at slot ``inject_stall[0]`` the station computes (holding the CPU) for
    #: ``inject_stall[1]`` s of wall clock inside the slot's decision, as a slow solve does
    inject_stall: tuple[int, float] = (0, 0.0)


#: a real-time slot that starts late still gets this fraction of dt for its beamforming (so a
#: station behind its schedule catches up on cheap slots but still decides afresh)
MIN_BEAM_FRACTION = 0.2


def next_realtime_slot(n: int, elapsed_s: float, dt_s: float) -> int:
    """The real-time slot after ``n`` at ``elapsed_s`` from slot 0's start: ``n + 1``, or the
    slot whose period holds that instant when it is later (so its deadline is still ahead)."""
    return max(n + 1, math.floor(elapsed_s / dt_s))


def beam_budget(config: StationConfig, dt_s: float, left_s: float | None = None) -> SlotBudget | None:
    """The real-time slot's beamforming budget: ``StationConfig.beam_*_fraction`` of dt, less
    what the slot started late (``left_s``: wall seconds to its deadline; None: dt), at least
    :data:`MIN_BEAM_FRACTION` of dt. The deadline preempts a solve in progress (the station's
    loop runs in its main thread)."""
    soft, hard = config.beam_budget_fraction, config.beam_deadline_fraction
    if soft is None and hard is None:
        return None
    left = dt_s if left_s is None else left_s

    def until(fraction: float) -> float:
        return max(MIN_BEAM_FRACTION * dt_s, left - (1.0 - fraction) * dt_s)

    return SlotBudget(
        wall_s=None if soft is None else until(soft),
        deadline_s=None if hard is None else until(hard),
        preempt=hard is not None,
    )


@dataclass
class StationResult:
    """What the run did, for the summary."""

    slots: int = 0
    done: dict[int, int] = field(default_factory=dict)
    first_arrival: dict[int, int] = field(default_factory=dict)
    commands_sent: dict[int, int] = field(default_factory=dict)
    lost: list[int] = field(default_factory=list)
    missed_deadlines: int = 0
    slot_times_s: list[float] = field(default_factory=list)
    #: the station's CPU seconds of each slot, over the span of ``slot_times_s``
    slot_cpu_s: list[float] = field(default_factory=list)
    end_reason: str = ""
    start_slot: int = 0
    reacquired: list[int] = field(default_factory=list)
    #: the UAS that acknowledged the end of the run (landed), see :meth:`Station.end_run`
    end_acknowledged: list[int] = field(default_factory=list)
    #: lockstep resynchronisations after the vehicles flew hold past a stalled slot
    resyncs: int = 0
    #: real time: slots skipped after a stall of a whole slot or more (counted as missed deadlines too)
    skipped_slots: int = 0
