"""A scenario's fleet resized and repositioned from the command line (``run -n K --start X,Y --goal X,Y``).

:func:`resize_fleet` keeps the first ``K`` UAS of the scenario (in file order); beyond the file's
fleet it adds UAS ``max id + 1, + 2, ...`` that copy the last UAS's altitude, harvesting
efficiency and battery and take a start and a destination drawn from
:func:`protocol.seeding.fleet_rng` (the run's seed): the start inside the airspace's inner 90 %
or on its edge (half and half, as the random scenarios' entry points), the destination inside,
at least 0.4 of the airspace's smaller side from the start, clear of every zone (moving ones
over the run) and 5 m from every other start; so one seed and one ``K`` give one fleet.
``starts`` / ``goals`` then set the first UAS's positions in order (the i-th ``--start`` is the
i-th UAS's). The result is re-checked as a scenario file is (:mod:`protocol.scenario_load`):
anything it refuses is a :class:`ScenarioError` naming the UAS and the field.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from protocol.errors import ScenarioError
from protocol.scenario import Scenario
from protocol.scenario_checks import destination_conflict, start_conflict
from protocol.scenario_load import parse_scenario, scenario_to_dict
from protocol.seeding import fleet_rng

__all__ = ["MAX_FLEET", "resize_fleet"]

#: the most UAS a fleet may have (system ids 1..250, the scenario schema's bound)
MAX_FLEET = 250
_DRAW_ATTEMPTS = 2000
_START_GAP_M = 5.0


def _draw(
    scenario: Scenario, rng: np.random.Generator, starts: list[tuple[float, float]]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """One start and destination for an added UAS (module doc); ScenarioError if none fits."""
    a, zones, horizon = scenario.airspace, scenario.nfz, scenario.stream.max_duration_s
    w, h = a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m
    min_gap = 0.4 * min(w, h)

    def inside() -> tuple[float, float]:
        return (
            round(float(a.x_min_m + rng.uniform(0.05, 0.95) * w), 1),
            round(float(a.y_min_m + rng.uniform(0.05, 0.95) * h), 1),
        )

    for _ in range(_DRAW_ATTEMPTS):
        if rng.random() < 0.5:
            start = inside()
        else:
            edge, f = int(rng.integers(4)), float(rng.uniform(0.0, 1.0))
            x, y = a.x_min_m + f * w, a.y_min_m + f * h
            start = [(a.x_min_m, y), (a.x_max_m, y), (x, a.y_min_m), (x, a.y_max_m)][edge]
            start = (round(float(start[0]), 1), round(float(start[1]), 1))
        dest = inside()
        if math.hypot(dest[0] - start[0], dest[1] - start[1]) < min_gap:
            continue
        if start_conflict(zones, start) or destination_conflict(zones, dest, horizon):
            continue
        if any(math.hypot(start[0] - o[0], start[1] - o[1]) < _START_GAP_M for o in starts):
            continue
        return start, dest
    raise ScenarioError("uas", f"no clear start and destination found for an added UAS in {_DRAW_ATTEMPTS} draws")


def resize_fleet(
    scenario: Scenario,
    n_uas: int | None = None,
    starts: Sequence[tuple[float, float]] = (),
    goals: Sequence[tuple[float, float]] = (),
    seed: int | None = None,
) -> Scenario:
    """``scenario`` with ``n_uas`` UAS (None: as many as it has) and the given starts and goals (module doc)."""
    n = len(scenario.uas) if n_uas is None else n_uas
    if not 1 <= n <= MAX_FLEET:
        raise ScenarioError("uas", f"-n must be 1..{MAX_FLEET}, got {n}")
    for option, points in (("--start", starts), ("--goal", goals)):
        if len(points) > n:
            raise ScenarioError("uas", f"{len(points)} {option} positions for {n} UAS")
    fleet = list(scenario.uas[:n])
    if n > len(fleet):
        rng = fleet_rng(scenario.seed if seed is None else seed)
        template, next_id = fleet[-1], max(u.id for u in fleet) + 1
        if next_id + n - len(fleet) - 1 > MAX_FLEET:
            raise ScenarioError("uas", f"system ids beyond {MAX_FLEET} needed for {n} UAS")
        taken = [u.start_m for u in fleet]
        while len(fleet) < n:
            start, dest = _draw(scenario, rng, taken)
            fleet.append(replace(template, id=next_id, start_m=start, destination_m=dest))
            taken.append(start)
            next_id += 1
    for i, point in enumerate(starts):
        fleet[i] = replace(fleet[i], start_m=(float(point[0]), float(point[1])))
    for i, point in enumerate(goals):
        fleet[i] = replace(fleet[i], destination_m=(float(point[0]), float(point[1])))
    if fleet == list(scenario.uas):
        return scenario
    return parse_scenario(scenario_to_dict(replace(scenario, uas=tuple(fleet))))
