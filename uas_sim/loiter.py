"""Where a vehicle in failsafe hold loiters: a point whose loiter circle stays clear of every zone over time.

The hold circles a centre at radius ``R`` (:class:`uas_sim.vehicle.HoldSettings`). A centre is
*clear* from time ``t0`` for ``T`` seconds when the circle, widened by ``buffer_m``, stays inside
the airspace and off every NFZ at its position at each time (moving zones included), and the
straight transit to it at the hold speed is clear too. :func:`pick_loiter_centre` keeps the
current position when it is clear, else takes the nearest clear point of a polar grid around
it (else the grid point whose worst clearance is largest); the vehicle re-checks its centre
every second and moves when a mover would come near (:func:`centre_still_clear`). The geofence
remains the last line of defence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.scenario import Airspace, NfzSet
from uas_sim.geofence import airspace_clearance_m

__all__ = ["LoiterSettings", "centre_still_clear", "loiter_clearance_m", "pick_loiter_centre"]


@dataclass(frozen=True)
class LoiterSettings:
    """How far ahead a loiter centre must stay clear, how finely time is sampled, and the search grid."""

    horizon_s: float = 30.0
    sample_s: float = 0.5
    buffer_m: float = 3.0
    ring_step_m: float = 10.0
    rings: int = 20
    bearings: int = 16


def loiter_clearance_m(
    airspace: Airspace,
    zones: NfzSet,
    here_m: np.ndarray,
    centres_m: np.ndarray,
    t0_s: float,
    radius_m: float,
    speed_mps: float,
    settings: LoiterSettings,
) -> np.ndarray:
    """Per candidate centre ``(K, 2)``: the smallest clearance (m) of the transit from ``here_m`` and of
    the loiter circle over the horizon after arrival, less ``radius_m`` for the circle."""
    c = np.asarray(centres_m, dtype=float)
    dist = np.hypot(c[:, 0] - here_m[0], c[:, 1] - here_m[1])
    arrive = dist / max(speed_mps, 1e-6)
    # transit: 16 points along each straight path, at the time the vehicle passes them
    f = np.linspace(0.0, 1.0, 16)
    path = here_m + (c - here_m)[:, None, :] * f[None, :, None]  # (K, 16, 2)
    path_t = t0_s + arrive[:, None] * f[None, :]
    worst = airspace_clearance_m(airspace, path).min(axis=1)
    ts = np.arange(0.0, settings.horizon_s + 1e-9, settings.sample_s)
    circle_t = t0_s + arrive[:, None] + ts[None, :]  # (K, S)
    worst = np.minimum(worst, airspace_clearance_m(airspace, c) - radius_m)
    if len(zones):
        worst = np.minimum(worst, zones.clearance_m(path, path_t).min(axis=(1, 2)))
        circ = zones.clearance_m(np.broadcast_to(c[:, None, :], circle_t.shape + (2,)), circle_t)
        worst = np.minimum(worst, circ.min(axis=(1, 2)) - radius_m)
    return worst


def pick_loiter_centre(
    airspace: Airspace,
    zones: NfzSet,
    here_m: tuple[float, float],
    t0_s: float,
    radius_m: float,
    speed_mps: float,
    settings: LoiterSettings,
) -> tuple[float, float]:
    """The loiter centre for a hold begun at ``here_m`` at ``t0_s``: here if clear, else the nearest clear grid point."""
    h = np.asarray(here_m, dtype=float)
    rings = np.arange(0, settings.rings + 1) * settings.ring_step_m
    bear = np.linspace(0.0, 2 * np.pi, settings.bearings, endpoint=False)
    grid = np.concatenate(
        [h[None, :], (h + rings[1:, None, None] * np.stack([np.cos(bear), np.sin(bear)], axis=1)).reshape(-1, 2)]
    )
    clr = loiter_clearance_m(airspace, zones, h, grid, t0_s, radius_m, speed_mps, settings)
    ok = np.nonzero(clr >= settings.buffer_m)[0]
    i = int(ok[0]) if ok.size else int(np.argmax(clr))  # grid is ordered nearest first
    return (float(grid[i, 0]), float(grid[i, 1]))


def centre_still_clear(
    airspace: Airspace,
    zones: NfzSet,
    here_m: tuple[float, float],
    centre_m: tuple[float, float],
    t0_s: float,
    radius_m: float,
    speed_mps: float,
    settings: LoiterSettings,
) -> bool:
    """Whether ``centre_m`` is still clear from now (a shorter look-ahead: a third of the horizon)."""
    short = LoiterSettings(
        settings.horizon_s / 3.0, settings.sample_s, settings.buffer_m, settings.ring_step_m, settings.rings
    )
    clr = loiter_clearance_m(
        airspace, zones, np.asarray(here_m, dtype=float), np.array([centre_m]), t0_s, radius_m, speed_mps, short
    )
    return bool(clr[0] >= 0.5 * settings.buffer_m)
