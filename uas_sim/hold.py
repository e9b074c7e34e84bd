"""The failsafe hold law: the hold settings for a scenario and the loiter vector field that flies them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import wrap_angle_rad
from protocol.scenario import Scenario

__all__ = ["HoldSettings", "hold_input"]


@dataclass(frozen=True)
class HoldSettings:
    """How a vehicle in failsafe hold flies: airspeed, loiter radius and gains.

    The paper's minimum speed (1 m/s) is below the scenario's wind, so a vehicle braked to
    it would drift away: the hold airspeed is the minimum speed plus the mean wind plus
    three gust sigmas, and the radius makes the circle's centripetal acceleration half the
    lateral bound at that speed. ``max_accel_mps2`` is the radius of the largest disc inside
    the actuator box: a demand within it is applied unchanged by the box clip.
    """

    speed_mps: float
    radius_m: float
    speed_gain_per_s: float = 1.0
    course_gain_per_s: float = 1.0
    max_accel_mps2: float = math.inf

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> HoldSettings:
        c, w = scenario.control, scenario.wind
        speed = min(c.max_speed_mps, c.min_speed_mps + math.hypot(*w.mean_mps) + 3.0 * w.gust_sigma_mps)
        a_box = min(abs(c.u_min_mps2[0]), abs(c.u_max_mps2[0]), abs(c.u_min_mps2[1]), abs(c.u_max_mps2[1]))
        a_lat = 0.5 * a_box
        radius = max(speed * speed / max(a_lat, 1e-6), scenario.stream.arrival_radius_m)
        return cls(speed, radius, max_accel_mps2=a_box)


def hold_input(state: np.ndarray, centre_m: tuple[float, float], hold: HoldSettings) -> np.ndarray:
    """Planar acceleration that brakes to the hold speed and circles ``centre_m`` counter-clockwise.

    A loiter vector field: the desired course is the circle's tangent turned toward the
    circle by ``atan(d - R) / R``; along-track acceleration closes the speed error, cross-track
    acceleration is the turn rate toward that course times the speed. Braking comes first:
    ``a_t`` is limited to ``max_accel_mps2`` and ``a_n`` to what the disc of that radius leaves,
    so the truth model's box clip never changes the demand. (Clipped per world axis, a hard
    turn's demand rotated the vector: at some headings a vehicle at 14 m/s sped up to the
    16 m/s bound instead of braking.)
    """
    x, y, theta, v = (float(a) for a in state)
    dx, dy = x - centre_m[0], y - centre_m[1]
    d = math.hypot(dx, dy)
    phi = math.atan2(dy, dx)
    course = phi + math.pi / 2 + math.atan((d - hold.radius_m) / hold.radius_m)
    a_max = hold.max_accel_mps2
    a_t = min(a_max, max(-a_max, hold.speed_gain_per_s * (hold.speed_mps - v)))
    a_n_max = math.sqrt(max(0.0, a_max * a_max - a_t * a_t)) if math.isfinite(a_max) else math.inf
    a_n = min(a_n_max, max(-a_n_max, v * (hold.course_gain_per_s * wrap_angle_rad(course - theta) + v / hold.radius_m)))
    c, s = math.cos(theta), math.sin(theta)
    return np.array([a_t * c - a_n * s, a_t * s + a_n * c])
