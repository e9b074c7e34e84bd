"""Flying a stored mission: the planar acceleration toward the current waypoint, slot by slot.

:class:`MissionFollower` is the interface a flight mode (AUTO.MISSION) calls once a slot with
the vehicle's state: it returns the input to fly (straight at the waypoint at the cruise speed,
:func:`uas_sim.failsafe.goto_input`, inside the acceleration cap) and which item was reached, if
any. A waypoint counts as reached within its acceptance radius (the item's param2, else
NAV_ACC_RAD); after the last one the follower circles it (:func:`uas_sim.vehicle`'s hold law is
the vehicle's; here a circle of the hold radius around the last waypoint, so the follower never
stops a vehicle that cannot hover). The geofence still checks every input the vehicle flies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import wrap_angle_rad
from uas_sim.failsafe import goto_input
from uas_sim.mission import Mission

__all__ = ["FollowSettings", "FollowStep", "MissionFollower"]


@dataclass(frozen=True)
class FollowSettings:
    """How the follower flies: cruise speed, acceleration cap, default acceptance radius, end circle."""

    cruise_mps: float
    max_accel_mps2: float
    acceptance_m: float
    circle_radius_m: float
    circle_speed_mps: float


@dataclass(frozen=True)
class FollowStep:
    """One slot's input and what happened: the item reached (None: none), and whether the mission is done."""

    u_mps2: np.ndarray
    reached: int | None
    done: bool


def _circle_input(state: np.ndarray, centre: tuple[float, float], s: FollowSettings) -> np.ndarray:
    """Circle ``centre`` counter-clockwise at the circle speed (the hold's loiter vector field)."""
    x, y, theta, v = (float(a) for a in state)
    d = math.hypot(x - centre[0], y - centre[1])
    r = s.circle_radius_m
    course = math.atan2(y - centre[1], x - centre[0]) + math.pi / 2 + math.atan((d - r) / r)
    a_max = s.max_accel_mps2
    a_t = min(a_max, max(-a_max, s.circle_speed_mps - v))
    a_n_max = math.sqrt(max(0.0, a_max * a_max - a_t * a_t))
    a_n = min(a_n_max, max(-a_n_max, v * (wrap_angle_rad(course - theta) + v / r)))
    c, sn = math.cos(theta), math.sin(theta)
    return np.array([a_t * c - a_n * sn, a_t * sn + a_n * c])


class MissionFollower:
    """Follows ``mission`` from item ``current``; :meth:`step` once a slot."""

    def __init__(self, mission: Mission, current: int = 0) -> None:
        self.mission = mission
        self.current = min(max(current, 0), len(mission.items))

    @property
    def done(self) -> bool:
        return self.current >= len(self.mission.items)

    def step(self, state: np.ndarray, settings: FollowSettings) -> FollowStep:
        """The input for this slot from ``state`` (x, y, theta, v), advancing past reached waypoints."""
        wps = self.mission.waypoints
        if not wps:
            return FollowStep(np.zeros(2), None, True)
        reached = None
        here = (float(state[0]), float(state[1]))
        while not self.done:
            wp = wps[self.current]
            radius = wp.acceptance_m if wp.acceptance_m > 0 else settings.acceptance_m
            if math.hypot(wp.x_m - here[0], wp.y_m - here[1]) > radius:
                break
            reached = self.current
            self.current += 1
        if self.done:
            last = wps[-1]
            return FollowStep(_circle_input(state, (last.x_m, last.y_m), settings), reached, True)
        wp = wps[self.current]
        u = goto_input(state, (wp.x_m, wp.y_m), settings.cruise_mps, settings.max_accel_mps2)
        return FollowStep(u, reached, False)
