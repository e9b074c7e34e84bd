"""The sampled-path fallback: a time-expanded grid search round the NFZs where they are over time.

Used where the stream field alone gives no clear reference (overlapping zones, a stagnation
point on an enlarged circle, a mover sweeping across the path). From a point ``p0`` at time
``t0`` (on the field reference, or the start) it finds the earliest arrival at the destination
on a grid of cells ``h`` apart in steps of ``tau`` (a whole number of control slots,
``h sqrt 2 <= V tau`` so every move of one cell, straight or diagonal, is flown at most at
cruise speed V and at least at ``h / tau`` >= the minimum speed). Staying is not a move: a
reference never stops; waiting is a small loop. A cell is free at step k when it keeps
``buffer_m`` + half a cell diagonal beyond every enlarged zone at ``t_k`` and ``t_k +- tau/2``.

The reachable sets are boolean grids dilated by the 8-neighbourhood (vectorised, one array per
step); the path is read back choosing, at each step, the predecessor that turns least. It is
then shortened greedily in space-time (a straight segment at constant velocity replaces several
moves when it keeps ``segment_buffer_m`` at every slot and its speed stays above the floor),
re-timed to cruise speed segment by segment where that stays clear, and interpolated by a C2 cubic spline through the remaining waypoints (clamped to the field's
velocity at ``p0``), whose first and second derivatives give the reference's velocity and input.
The caller verifies the result (:func:`gcs_bs.planner.clearance.find_problem`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from protocol.scenario import Scenario

__all__ = ["FallbackSettings", "SampledPath", "sampled_path"]


@dataclass(frozen=True)
class FallbackSettings:
    """Grid and margins of the fallback search."""

    cell_m: float = 5.0  # target cell size (grown for large airspaces, at most ``max_cells`` per side)
    max_cells: int = 200
    buffer_m: float = 1.5  # waypoint clearance beyond radius + margin (besides half a cell diagonal)
    segment_buffer_m: float = 2.0  # clearance of a shortened segment at every slot
    speed_floor: float = 1.5  # a shortened segment flies at >= this x the scenario's minimum speed


@dataclass(frozen=True, eq=False)
class SampledPath:
    """Samples from ``t0`` (exclusive) to the destination: times, ``[x, y, theta, v]`` and inputs."""

    t_s: np.ndarray
    state: np.ndarray
    u: np.ndarray


_MOVES = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = np.zeros_like(mask)
    nx, ny = mask.shape
    for di, dj in _MOVES:
        out[max(di, 0) : nx + min(di, 0), max(dj, 0) : ny + min(dj, 0)] |= mask[
            max(-di, 0) : nx + min(-di, 0), max(-dj, 0) : ny + min(-dj, 0)
        ]
    return out


class _Grid:
    def __init__(self, scenario: Scenario, settings: FallbackSettings) -> None:
        a, st, dt = scenario.airspace, scenario.stream, scenario.control.dt_s
        w, hgt = a.x_max_m - a.x_min_m, a.y_max_m - a.y_min_m
        target = max(settings.cell_m, max(w, hgt) / settings.max_cells)
        self.tau = dt * max(1, math.ceil(target * math.sqrt(2.0) / (st.cruise_speed_mps * dt) - 1e-9))
        side = st.cruise_speed_mps * self.tau / math.sqrt(2.0)  # the largest cell whose diagonal is V tau
        self.nx, self.ny = max(1, math.ceil(w / side)), max(1, math.ceil(hgt / side))
        self.hx, self.hy = w / self.nx, hgt / self.ny
        xs = a.x_min_m + (np.arange(self.nx) + 0.5) * self.hx
        ys = a.y_min_m + (np.arange(self.ny) + 0.5) * self.hy
        self.xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)  # (nx, ny, 2)
        self.need = settings.buffer_m + 0.5 * math.hypot(self.hx, self.hy)
        self.zones = scenario.nfz_set

    def free(self, t_s: float) -> np.ndarray:
        if not len(self.zones):
            return np.ones((self.nx, self.ny), dtype=bool)
        ok = np.ones((self.nx, self.ny), dtype=bool)
        for t in (t_s - 0.5 * self.tau, t_s, t_s + 0.5 * self.tau):
            gap = self.zones.clearance_m(self.xy, t) - self.zones.margin_m
            ok &= np.min(gap, axis=-1) >= self.need
        return ok


def _segment_clear(scenario: Scenario, a: np.ndarray, b: np.ndarray, ta: float, tb: float, need: float) -> bool:
    zones = scenario.nfz_set
    if not len(zones):
        return True
    n = max(2, int(round((tb - ta) / scenario.control.dt_s)) + 1)
    s = np.linspace(0.0, 1.0, n)
    p = a[None, :] + s[:, None] * (b - a)[None, :]
    gap = zones.clearance_m(p, ta + s * (tb - ta)) - zones.margin_m
    return bool(np.min(gap) >= need)


def _retimed(scenario: Scenario, pts: np.ndarray, times: np.ndarray, need: float) -> np.ndarray:
    """Waypoint times flown at cruise speed where the segment stays clear then, else at the grid's pace
    (from the new start); the grid's own times if a segment is clear at neither."""
    v = scenario.stream.cruise_speed_mps
    dt = scenario.control.dt_s
    out = [float(times[0])]
    for i in range(len(pts) - 1):
        fast = dt * math.ceil(float(np.linalg.norm(pts[i + 1] - pts[i])) / v / dt - 1e-9)
        for span in (fast, float(times[i + 1] - times[i])):
            if span > 0 and _segment_clear(scenario, pts[i], pts[i + 1], out[-1], out[-1] + span, need):
                out.append(out[-1] + span)
                break
        else:
            return times
    return np.array(out)


def sampled_path(
    scenario: Scenario,
    destination_m: tuple[float, float],
    t0_s: float,
    p0_m: tuple[float, float],
    v0_mps: tuple[float, float],
    settings: FallbackSettings = FallbackSettings(),
    *,
    shorten: bool = True,
) -> SampledPath | None:
    """The fallback from ``p0_m`` at ``t0_s`` (flying ``v0_mps`` there) to ``destination_m``; None if
    the grid reaches no clear path within the scenario's ``max_duration_s``."""
    g = _Grid(scenario, settings)
    dt, st = scenario.control.dt_s, scenario.stream
    reach_m = st.cruise_speed_mps * g.tau
    p0, dest = np.array(p0_m, dtype=float), np.array(destination_m, dtype=float)
    d0 = np.hypot(*(g.xy - p0).transpose(2, 0, 1))
    dd = np.hypot(*(g.xy - dest).transpose(2, 0, 1))
    goal = dd <= reach_m
    n_steps = int(math.floor((st.max_duration_s - t0_s) / g.tau + 1e-9)) - 1
    first = (d0 <= reach_m) & (d0 >= scenario.control.min_speed_mps * g.tau)
    v0 = np.asarray(v0_mps, dtype=float)
    if np.linalg.norm(v0) > 0:  # the first move keeps within 60 deg of the heading at p0 (no hairpin)
        along = np.tensordot(g.xy - p0, v0 / np.linalg.norm(v0), axes=([-1], [0]))
        first &= along >= 0.5 * d0
    reach = [first]
    hit = None
    for k in range(1, n_steps + 1):
        t_k = t0_s + k * g.tau
        cur = (reach[-1] if k == 1 else _dilate(reach[-1])) & g.free(t_k)
        if k == 1:
            reach[0] = cur
        else:
            reach.append(cur)
        if not cur.any():
            return None
        cand = np.argwhere(cur & goal)
        for i, j in cand[np.argsort(dd[cur & goal])]:
            if _segment_clear(scenario, g.xy[i, j], dest, t_k, t_k + g.tau, settings.segment_buffer_m):
                hit = (int(i), int(j))
                break
        if hit is not None:
            break
    if hit is None:
        return None
    # read back: the predecessor that turns least
    cells = [hit]
    nxt = dest
    for k in range(len(reach) - 2, -1, -1):
        i, j = cells[-1]
        here = g.xy[i, j]
        heading = nxt - here
        best, best_cos = None, -np.inf
        for di, dj in _MOVES:
            pi, pj = i - di, j - dj
            if 0 <= pi < g.nx and 0 <= pj < g.ny and reach[k][pi, pj]:
                step = here - g.xy[pi, pj]
                c = float(np.dot(step, heading)) / (
                    float(np.linalg.norm(step)) * max(float(np.linalg.norm(heading)), 1e-12)
                )
                if c > best_cos:
                    best, best_cos = (pi, pj), c
        assert best is not None  # reach[k + 1] was built from reach[k]'s dilation
        cells.append(best)
        nxt = here
    pts = np.array([p0] + [g.xy[i, j] for i, j in reversed(cells)] + [dest])
    times = t0_s + np.arange(len(pts)) * g.tau
    if shorten:
        keep = [0]
        floor = settings.speed_floor * scenario.control.min_speed_mps
        i = 0
        while i < len(pts) - 1:
            j = i + 1
            while j + 1 < len(pts) - 1:
                span = times[j + 1] - times[i]
                if np.linalg.norm(pts[j + 1] - pts[i]) / span < floor or not _segment_clear(
                    scenario, pts[i], pts[j + 1], times[i], times[j + 1], settings.segment_buffer_m
                ):
                    break
                j += 1
            keep.append(j)
            i = j
        pts, times = pts[keep], times[keep]
        times = _retimed(scenario, pts, times, settings.segment_buffer_m)
    last = pts[-1] - pts[-2]
    v_end = scenario.control.min_speed_mps * last / max(float(np.linalg.norm(last)), 1e-12)
    spline = CubicSpline(times, pts, bc_type=((1, v0), (1, v_end)))
    n_out = int(round((times[-1] - t0_s) / dt))
    t = t0_s + np.arange(1, n_out + 1) * dt
    pos, vel, acc = spline(t), spline(t, 1), spline(t, 2)
    pos[-1] = dest
    state = np.column_stack([pos, np.angle(vel[:, 0] + 1j * vel[:, 1]), np.hypot(vel[:, 0], vel[:, 1])])
    return SampledPath(t, state, acc)
