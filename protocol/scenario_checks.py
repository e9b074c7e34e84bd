"""Geometry that admits no safe mission: refuse the scenario before anything runs.

A mission is refused (one :class:`~protocol.errors.ScenarioError` naming the key path, the
zone and the time) when

* a start or destination lies outside the airspace;
* a start lies within a zone's radius + margin at t = 0 (the UAS is there then);
* a destination lies within a zone's radius + margin at any time of the scenario's horizon
  ``[0, stream.max_duration_s]``: a static zone always, a moving one when its track passes
  over the destination, where the UAS arrives and then stays (a mover that will sit on it);
* two starts lie closer than :data:`MIN_START_SEPARATION_M`: two vehicles cannot take off
  from one spot. Destinations may coincide (the paper's three UAS share one) and there is no
  other inter-UAS separation rule: the planner and the controllers have no UAS-UAS avoidance.

Touching radius + margin counts as inside, as the loader always had it. The point-level
functions (:func:`start_conflict`, :func:`destination_conflict`) are what the scenario
generator uses to place its UAS, so it never emits a refused scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.errors import ScenarioError
from protocol.scenario import Nfz, Scenario

__all__ = [
    "MIN_START_SEPARATION_M",
    "Conflict",
    "check_geometry",
    "destination_conflict",
    "start_conflict",
]

#: Two starts closer than this are one launch spot (a small multirotor's span plus GNSS error).
MIN_START_SEPARATION_M = 1.0


@dataclass(frozen=True)
class Conflict:
    """A zone covering a point: which zone and from when (s after the start of the run)."""

    zone: Nfz
    t_s: float


def start_conflict(zones: tuple[Nfz, ...], point_m: tuple[float, float]) -> Conflict | None:
    """The first zone whose radius + margin covers ``point_m`` at t = 0, or None."""
    for zone in zones:
        if math.hypot(point_m[0] - zone.centre_m[0], point_m[1] - zone.centre_m[1]) <= zone.enlarged_radius_m:
            return Conflict(zone, 0.0)
    return None


def destination_conflict(zones: tuple[Nfz, ...], point_m: tuple[float, float], horizon_s: float) -> Conflict | None:
    """The first zone (file order) whose radius + margin covers ``point_m`` at some time of
    ``[0, horizon_s]``, with the first such time, or None."""
    for zone in zones:
        t_in = _first_cover_s(zone, point_m, horizon_s)
        if t_in is not None:
            return Conflict(zone, t_in)
    return None


def _first_cover_s(zone: Nfz, point_m: tuple[float, float], horizon_s: float) -> float | None:
    """First t in [0, horizon_s] with |point - c(t)| <= radius + margin (c(t) = centre + v t)."""
    dx, dy = point_m[0] - zone.centre_m[0], point_m[1] - zone.centre_m[1]
    vx, vy = zone.velocity_mps
    reach = zone.enlarged_radius_m
    if math.hypot(dx, dy) <= reach:
        return 0.0
    speed2 = vx * vx + vy * vy
    if speed2 == 0.0:
        return None
    t_near = min(max((dx * vx + dy * vy) / speed2, 0.0), horizon_s)  # closest approach in the horizon
    if math.hypot(dx - vx * t_near, dy - vy * t_near) > reach:
        return None
    # |d - v t|^2 = reach^2: the smaller root is the entry (the point is outside at t = 0)
    b = dx * vx + dy * vy
    disc = max(b * b - speed2 * (dx * dx + dy * dy - reach * reach), 0.0)
    return max((b - math.sqrt(disc)) / speed2, 0.0)


def _describe(zone: Nfz) -> str:
    kind = f"moving at {math.hypot(*zone.velocity_mps):.3g} m/s" if zone.is_mobile else "static"
    return f"NFZ {zone.name!r} (radius + margin {zone.enlarged_radius_m:g} m, {kind})"


def check_geometry(scenario: Scenario) -> None:
    """Refuse ``scenario`` (ScenarioError) if its geometry admits no safe mission (module doc)."""
    a, zones, horizon = scenario.airspace, scenario.nfz, scenario.stream.max_duration_s
    for i, vehicle in enumerate(scenario.uas):
        for key in ("start_m", "destination_m"):
            x, y = getattr(vehicle, key)
            if not a.contains(x, y):
                raise ScenarioError(f"uas[{i}].{key}", f"outside the airspace, got [{x:g}, {y:g}]")
        x, y = vehicle.start_m
        hit = start_conflict(zones, vehicle.start_m)
        if hit is not None:
            raise ScenarioError(f"uas[{i}].start_m", f"inside {_describe(hit.zone)} at t = 0 s, got [{x:g}, {y:g}]")
        x, y = vehicle.destination_m
        hit = destination_conflict(zones, vehicle.destination_m, horizon)
        if hit is not None:
            when = f" (within stream.max_duration_s = {horizon:g} s)" if hit.zone.is_mobile else ""
            raise ScenarioError(
                f"uas[{i}].destination_m",
                f"inside {_describe(hit.zone)} at t = {hit.t_s:.3g} s{when}, got [{x:g}, {y:g}]",
            )
        for j in range(i):
            other = scenario.uas[j].start_m
            gap = math.hypot(vehicle.start_m[0] - other[0], vehicle.start_m[1] - other[1])
            if gap < MIN_START_SEPARATION_M:
                raise ScenarioError(
                    f"uas[{i}].start_m",
                    f"{gap:.3g} m from uas[{j}].start_m (starts must be >= {MIN_START_SEPARATION_M:g} m "
                    f"apart), got [{vehicle.start_m[0]:g}, {vehicle.start_m[1]:g}]",
                )
