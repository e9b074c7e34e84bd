"""How far a planned reference stays from the NFZs over time, and where it fails the planner's promise.

Every sample is checked against every NFZ where that NFZ is at that sample's time
(:meth:`protocol.scenario.NfzSet.clearance_m`, the one definition of NFZ motion). Overlapping
zones count as one union: the gap to the union of enlarged circles (radius + margin) is the
smallest gap to any of them, negative exactly when the point is inside the union.

Between samples (<= v dt apart) a path bending round a circle of radius R sags at most
(v dt)^2 / (8 R) inside the chord: 3.6 mm for v dt = 1 m and R = 35 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from protocol.scenario import NfzSet, Scenario

__all__ = ["Clearance", "Problem", "find_problem", "reference_clearance"]


@dataclass(frozen=True)
class Clearance:
    """A reference's clearance to the NFZs over time.

    ``per_zone_m``: per NFZ name, the smallest distance to its physical edge (centre at that
    time - radius). ``min_margin_m``: the smallest gap to the union of enlarged zones (>= 0: the
    margin is kept), reached at ``t_s`` / ``position_m`` next to ``zone`` ("" with no NFZ).
    ``min_edge_m``: the smallest distance to any physical edge.
    """

    per_zone_m: dict[str, float]
    min_edge_m: float
    min_margin_m: float
    zone: str
    t_s: float
    position_m: tuple[float, float]


def reference_clearance(t_s: ArrayLike, position_m: ArrayLike, zones: NfzSet) -> Clearance:
    """The :class:`Clearance` of positions ``(N, 2)`` sampled at times ``t_s`` ``(N,)``."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.asarray(position_m, dtype=float).reshape(-1, 2)
    if not len(zones) or not t.size:
        first = (float(p[0, 0]), float(p[0, 1])) if t.size else (0.0, 0.0)
        return Clearance({}, np.inf, np.inf, "", float(t[0]) if t.size else 0.0, first)
    edge = zones.clearance_m(p, t)  # (N, M)
    gap = edge - zones.margin_m  # to the enlarged circle
    n, m = np.unravel_index(int(np.argmin(gap)), gap.shape)
    return Clearance(
        per_zone_m={name: float(np.min(edge[:, k])) for k, name in enumerate(zones.names)},
        min_edge_m=float(np.min(edge)),
        min_margin_m=float(gap[n, m]),
        zone=zones.names[m],
        t_s=float(t[n]),
        position_m=(float(p[n, 0]), float(p[n, 1])),
    )


@dataclass(frozen=True)
class Problem:
    """The first sample where a reference breaks a guarantee: what, when (sample index) and near which NFZ."""

    kind: str  # "margin", "slow", "fast", "stagnation", "airspace", "not arrived"
    index: int
    zone: str
    detail: str


def find_problem(
    scenario: Scenario,
    t_s: np.ndarray,
    state: np.ndarray,
    destination_m: tuple[float, float],
    arrived: bool,
    *,
    stall_fraction: float,
    stall_s: float,
) -> Problem | None:
    """The earliest broken guarantee of a sampled reference (``state`` rows ``[x, y, theta, v]``), or None.

    Guarantees: gap to the union of enlarged zones >= 0 at every sample; speed (declared, and
    along the chord to the next sample) >= the scenario's minimum outside the arrival radius
    and <= its maximum; no stagnation (speed below ``stall_fraction`` x cruise for more than
    ``stall_s`` outside the arrival radius); inside the airspace; arrival.
    """
    xy = state[:, :2]
    # the speed flown: the declared one, or the chord to the next sample if slower (an integrator
    # can stall at a stagnation point while the flight law still reports cruise speed)
    chord = np.hypot(np.diff(xy[:, 0]), np.diff(xy[:, 1])) / scenario.control.dt_s
    v = np.minimum(state[:, 3], np.append(chord, np.inf))
    zones = scenario.nfz_set
    found: list[Problem] = []

    def nearest(n: int) -> str:
        if not len(zones):
            return ""
        return zones.names[int(np.argmin(zones.clearance_m(xy[n], t_s[n]) - zones.margin_m))]

    if len(zones):
        gap = np.min(zones.clearance_m(xy, t_s) - zones.margin_m, axis=-1)
        bad = np.flatnonzero(gap < 0.0)
        if bad.size:
            n = int(bad[0])
            found.append(Problem("margin", n, nearest(n), f"{-float(np.min(gap)):.2f} m inside the margin"))
    d = np.hypot(xy[:, 0] - destination_m[0], xy[:, 1] - destination_m[1])
    away = d > scenario.stream.arrival_radius_m
    away[-1] = False  # the last sample is the destination (or the horizon)
    slow = np.flatnonzero(away & (v < scenario.control.min_speed_mps * (1.0 - 1e-9)))
    if slow.size:
        n = int(slow[0])
        found.append(Problem("slow", n, nearest(n), f"{v[n]:.2f} m/s below the minimum"))
    fast = np.flatnonzero(state[:, 3] > scenario.control.max_speed_mps)
    if fast.size:
        n = int(fast[0])
        found.append(Problem("fast", n, nearest(n), f"{state[n, 3]:.2f} m/s above the maximum"))
    stall = away & (v < stall_fraction * scenario.stream.cruise_speed_mps)
    if stall.any():
        run_len = max(1, int(round(stall_s / scenario.control.dt_s)))
        csum = np.concatenate([[0], np.cumsum(stall)])
        long_runs = np.flatnonzero(csum[run_len:] - csum[:-run_len] >= run_len)
        if long_runs.size:
            n = int(long_runs[0])
            found.append(Problem("stagnation", n, nearest(n), f"below {stall_fraction:g} x cruise for > {stall_s:g} s"))
    a = scenario.airspace
    out = np.flatnonzero(
        (xy[:, 0] < a.x_min_m) | (xy[:, 0] > a.x_max_m) | (xy[:, 1] < a.y_min_m) | (xy[:, 1] > a.y_max_m)
    )
    if out.size:
        found.append(Problem("airspace", int(out[0]), nearest(int(out[0])), "outside the airspace"))
    if not found and not arrived:
        n = len(t_s) - 1
        found.append(Problem("not arrived", n, nearest(n), f"not at the destination after {t_s[-1]:.1f} s"))
    return min(found, key=lambda p: p.index) if found else None
