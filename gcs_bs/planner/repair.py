"""Repair of a field reference that breaks a guarantee: splice the sampled-path fallback in before it.

A reference that keeps the margin, the minimum speed and the airspace and arrives is returned
unchanged (the default scenario's references are). Otherwise the earliest broken guarantee
(:func:`~gcs_bs.planner.clearance.find_problem`) is located and the reference is kept up to a
splice point some time before it, where it is clear of every enlarged zone by a few metres;
from there the fallback (:func:`~gcs_bs.planner.fallback.sampled_path`) flies to the
destination round the zones where they are over time, detouring or looping while a mover
passes. Splice points are tried from the latest back to the start, first with path
shortening, then without; the first result that passes every check is returned. If none does, a
:class:`PlannerError` names the UAS, the zone and the time.
"""

from __future__ import annotations

import numpy as np

from gcs_bs.planner.clearance import Problem, find_problem
from gcs_bs.planner.errors import PlannerError
from gcs_bs.planner.fallback import FallbackSettings, sampled_path
from gcs_bs.planner.reference import Reference
from protocol.scenario import Scenario, Uas

__all__ = ["reference_problem", "repair_reference"]


def reference_problem(
    scenario: Scenario, uas: Uas, ref: Reference, stall_fraction: float, stall_s: float
) -> Problem | None:
    """The earliest broken guarantee of ``ref`` (see :func:`find_problem`), or None."""
    return find_problem(
        scenario, ref.t_s, ref.state, uas.destination_m, ref.arrived, stall_fraction=stall_fraction, stall_s=stall_s
    )


def _splice_points(scenario: Scenario, ref: Reference, index: int, lead_s: float, clear_m: float) -> list[int]:
    """Latest-first sample indices before ``index`` (by ``lead_s``, 3 ``lead_s``, ...) clear by ``clear_m``."""
    dt = scenario.control.dt_s
    zones = scenario.nfz_set
    if len(zones):
        gap = np.min(zones.clearance_m(ref.state[:, :2], ref.t_s) - zones.margin_m, axis=-1)
    else:
        gap = np.full(len(ref), np.inf)
    ok = gap >= clear_m
    out: list[int] = []
    for back_s in (lead_s, 3.0 * lead_s, 9.0 * lead_s):
        n = min(index, len(ref) - 1) - int(round(back_s / dt))
        while n > 0 and not ok[n]:
            n -= 1
        if n > 0 and n not in out:
            out.append(n)
    out.append(0)
    return out


def _spliced(scenario: Scenario, uas: Uas, ref: Reference, n: int, tail_t, tail_state, tail_u) -> Reference:
    state = np.concatenate([ref.state[: n + 1], tail_state])
    state[:, 2] = np.unwrap(state[:, 2])
    end = state[-1, :2]
    return Reference(
        uas_id=ref.uas_id,
        dt_s=ref.dt_s,
        t_s=np.arange(len(state)) * ref.dt_s,
        state=state,
        u=np.concatenate([ref.u[: n + 1], tail_u]),
        arrived=bool(scenario.has_arrived(uas, (end[0], end[1]))),
    )


def repair_reference(
    scenario: Scenario,
    uas: Uas,
    ref: Reference,
    *,
    stall_fraction: float,
    stall_s: float,
    lead_s: float,
    fallback: FallbackSettings,
) -> Reference:
    """``ref`` itself when it keeps every guarantee, else a repaired reference; PlannerError if none is found."""
    problem = reference_problem(scenario, uas, ref, stall_fraction, stall_s)
    if problem is None:
        return ref
    clear_m = fallback.buffer_m + fallback.cell_m
    points = _splice_points(scenario, ref, problem.index, lead_s, clear_m)
    dead: set[int] = set()  # splice points from which the grid reaches no path
    for shorten in (True, False):
        for n in points:
            if n in dead:
                continue
            x, y, th, v = ref.state[n]
            tail = sampled_path(
                scenario,
                uas.destination_m,
                float(ref.t_s[n]),
                (float(x), float(y)),
                (float(v * np.cos(th)), float(v * np.sin(th))),
                fallback,
                shorten=shorten,
            )
            if tail is None:
                dead.add(n)
                continue
            new = _spliced(scenario, uas, ref, n, tail.t_s, tail.state, tail.u)
            if reference_problem(scenario, uas, new, stall_fraction, stall_s) is None:
                return new
    t = float(ref.t_s[problem.index])
    zone = f"NFZ {problem.zone!r}" if problem.zone else "no NFZ"
    raise PlannerError(
        f"UAS {uas.id}: no clear reference: {problem.kind} ({problem.detail}) near {zone} at t = {t:.1f} s, "
        f"and the sampled-path fallback found no clear path to the destination within {scenario.stream.max_duration_s:g} s"
    )
