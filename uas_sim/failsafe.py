"""What a vehicle cut off from its GCS does (as ArduPilot's FS_GCS_ENABLE): hold, land or return.

Every action flies the hold law (:func:`uas_sim.vehicle.hold_input`: brake to the hold speed,
circle a centre) through the geofence; this module only says *which* centre and *when* to touch
down, so all three keep the zones as the hold does (:mod:`uas_sim.loiter`):

* ``hold``: circle the loiter centre (where the failsafe began if clear, moved when a mover
  comes near); never touches down.
* ``land``: as hold, and touch down at the first slot where the vehicle has braked (speed within
  :attr:`FailsafeSettings.braked_margin_mps` of the hold speed) and its position stays clear of
  every zone (moving ones at their position at each time) by the loiter buffer for
  :attr:`FailsafeSettings.ground_horizon_s`; a 2-D sim lands as the end of the run does (stop,
  landed and disarmed, no descent simulated).
* ``rtl``: circle a *home* centre (the start, moved to the nearest point whose circle and
  straight transit are clear); while the transit from here is not clear, circle a detour
  waypoint instead (the grid point around the vehicle with a clear transit that is shortest via
  it, re-planned every second and on reaching it); land as ``land`` once on the home circle.
  Farther than :attr:`FailsafeSettings.transit_radii` loiter radii from the home centre (or
  heading for a waypoint) it flies straight at it (:func:`goto_input`) at the transit speed
  (the scenario's cruise speed, as ArduPilot's RTL speed), the transits checked at that speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.scenario import Airspace, NfzSet
from uas_sim.loiter import LoiterSettings, loiter_clearance_m, pick_loiter_centre

__all__ = ["FAILSAFE_ACTIONS", "FailsafeGuide", "FailsafeSettings", "goto_input"]

#: What a vehicle does when the GCS goes silent (``--failsafe-action``).
FAILSAFE_ACTIONS = ("hold", "land", "rtl")


def goto_input(
    state: np.ndarray, target_m: tuple[float, float], speed_mps: float, max_accel_mps2: float, gain_per_s: float = 1.0
) -> np.ndarray:
    """Planar acceleration that flies straight at ``target_m`` at ``speed_mps`` (rtl's transit): the
    hold law's structure (:func:`uas_sim.vehicle.hold_input`) with the bearing as the course; the
    along-track demand first, both inside the disc of ``max_accel_mps2``."""
    x, y, theta, v = (float(a) for a in state)
    course = math.atan2(target_m[1] - y, target_m[0] - x)
    err = (course - theta + math.pi) % (2.0 * math.pi) - math.pi
    a_t = min(max_accel_mps2, max(-max_accel_mps2, gain_per_s * (speed_mps - v)))
    a_n_max = math.sqrt(max(0.0, max_accel_mps2 * max_accel_mps2 - a_t * a_t))
    a_n = min(a_n_max, max(-a_n_max, v * gain_per_s * err))
    c, s = math.cos(theta), math.sin(theta)
    return np.array([a_t * c - a_n * s, a_t * s + a_n * c])


@dataclass(frozen=True)
class FailsafeSettings:
    """When a landing vehicle may touch down, and how the return is re-planned."""

    braked_margin_mps: float = 0.5
    ground_horizon_s: float = 120.0
    replan_s: float = 1.0
    #: on the home (or waypoint) circle: within this of its radius
    circle_tolerance_m: float = 3.0
    #: rtl flies at the transit speed while farther than this many loiter radii from home
    transit_radii: float = 3.0


class FailsafeGuide:
    """One failsafe episode: the centre to circle each slot and whether to touch down now."""

    def __init__(
        self,
        action: str,
        airspace: Airspace,
        zones: NfzSet,
        home_m: tuple[float, float],
        radius_m: float,
        speed_mps: float,
        loiter: LoiterSettings,
        transit_speed_mps: float | None = None,
        settings: FailsafeSettings | None = None,
    ) -> None:
        if action not in FAILSAFE_ACTIONS:
            raise ValueError(f"failsafe action {action!r}: expected one of {', '.join(FAILSAFE_ACTIONS)}")
        self.action = action
        self.airspace = airspace
        self.zones = zones
        self.home_m = home_m
        self.radius_m = radius_m
        self.speed_mps = speed_mps
        self.loiter = loiter
        self.transit_speed_mps = max(speed_mps, transit_speed_mps if transit_speed_mps is not None else speed_mps)
        self.settings = settings if settings is not None else FailsafeSettings()
        #: the home circle's centre (rtl), chosen on the first return step
        self.home_centre_m: tuple[float, float] | None = None
        #: a detour waypoint (rtl) while the straight transit home is not clear
        self.waypoint_m: tuple[float, float] | None = None
        self._next_plan_s = -math.inf

    def _clearance(self, here: np.ndarray, centres: np.ndarray, t_s: float) -> np.ndarray:
        return loiter_clearance_m(
            self.airspace, self.zones, here, centres, t_s, self.radius_m, self.transit_speed_mps, self.loiter
        )

    def in_transit(self, state: np.ndarray) -> bool:
        """Whether rtl flies straight at :meth:`centre` at the transit speed this slot (else it circles it)."""
        if self.action != "rtl" or self.home_centre_m is None:
            return False
        d = math.hypot(float(state[0]) - self.home_centre_m[0], float(state[1]) - self.home_centre_m[1])
        return self.waypoint_m is not None or d > self.settings.transit_radii * self.radius_m

    def centre(self, state: np.ndarray, t_s: float, hold_centre_m: tuple[float, float]) -> tuple[float, float]:
        """The centre to circle this slot (``hold_centre_m``: the hold's own loiter centre)."""
        if self.action != "rtl":
            return hold_centre_m
        here = np.asarray(state[:2], dtype=float)
        if self.home_centre_m is None or t_s >= self._next_plan_s or self._reached(here, self.waypoint_m):
            self._plan(here, t_s)
        if self.waypoint_m is not None:
            return self.waypoint_m
        assert self.home_centre_m is not None
        return self.home_centre_m

    def _reached(self, here: np.ndarray, centre: tuple[float, float] | None) -> bool:
        if centre is None:
            return False
        d = math.hypot(here[0] - centre[0], here[1] - centre[1])
        return d <= self.radius_m + self.settings.circle_tolerance_m

    def _plan(self, here: np.ndarray, t_s: float) -> None:
        """Home centre (moved when a mover would come near it) and, if the way there is not clear, a waypoint."""
        self._next_plan_s = t_s + self.settings.replan_s
        args = (self.radius_m, self.speed_mps, self.loiter)
        home = self.home_centre_m
        if home is None or self._clearance(here, np.array([home]), t_s)[0] < 0.5 * self.loiter.buffer_m:
            home = pick_loiter_centre(self.airspace, self.zones, self.home_m, t_s, *args)
            self.home_centre_m = home
        if self._clearance(here, np.array([home]), t_s)[0] >= 0.5 * self.loiter.buffer_m:
            self.waypoint_m = None  # the straight transit home is clear
            return
        s = self.loiter
        rings = np.arange(1, s.rings + 1) * s.ring_step_m
        bear = np.linspace(0.0, 2 * np.pi, 2 * s.bearings, endpoint=False)
        grid = (here + rings[:, None, None] * np.stack([np.cos(bear), np.sin(bear)], axis=1)).reshape(-1, 2)
        clr = self._clearance(here, grid, t_s)
        ok = clr >= self.loiter.buffer_m
        if not np.any(ok):  # nowhere clear to go: circle where the hold would
            self.waypoint_m = None
            return
        cost = np.hypot(*(grid - here).T) + np.hypot(*(grid - np.asarray(home)).T)
        i = int(np.argmin(np.where(ok, cost, np.inf)))
        self.waypoint_m = (float(grid[i, 0]), float(grid[i, 1]))

    def touchdown(self, state: np.ndarray, t_s: float) -> bool:
        """Whether to land now (``land``, and ``rtl`` on its home circle): braked, and the spot clear for long."""
        if self.action == "hold" or float(state[3]) > self.speed_mps + self.settings.braked_margin_mps:
            return False
        here = np.asarray(state[:2], dtype=float)
        if self.action == "rtl" and (self.waypoint_m is not None or not self._reached(here, self.home_centre_m)):
            return False
        ground = LoiterSettings(self.settings.ground_horizon_s, self.loiter.sample_s, self.loiter.buffer_m)
        clr = loiter_clearance_m(self.airspace, self.zones, here, here[None, :], t_s, 0.0, self.speed_mps, ground)
        return bool(clr[0] >= self.loiter.buffer_m)
