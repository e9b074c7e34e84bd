"""Truth dynamics of one UAS: the nonlinear kinematics of eq. (nonlinear_model) with RK4 and wind.

State ``[x_m, y_m, theta_rad, v_mps]`` (paper plane: x east, y north, theta CCW from x;
``v`` is the airspeed along the heading). Input ``u = [u1, u2]`` is the planar acceleration
(a MAVLink acceleration setpoint), turned into ``v' = u1 cos + u2 sin`` and
``omega = (-u1 sin + u2 cos) / v`` (eq. z_ddot inverted). The actuator box clips ``u``; the
speed is kept in ``[min_speed, max_speed]`` (the model is singular at ``v = 0``) by zeroing
``v'`` at a limit and clipping after each RK4 sub-step. Wind is added to the ground
velocity (it moves x, y but is not part of the kinematic state) and is held over each
call of :meth:`TruthModel.step` (zero-order hold; the gust correlation time is ~30 slots).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from protocol.scenario import ControlSettings, Scenario
from uas_sim.errors import UasSimError
from uas_sim.wind import WindProcess

__all__ = [
    "DynamicsError",
    "TruthModel",
    "VehicleLimits",
    "kinematics_rhs",
    "rk4_step",
    "truth_model_for",
]


class DynamicsError(UasSimError):
    """An invalid state, input or step for the truth model."""


@dataclass(frozen=True)
class VehicleLimits:
    """Actuator box on u (m/s^2) and the speed envelope (m/s)."""

    u_min_mps2: tuple[float, float]
    u_max_mps2: tuple[float, float]
    min_speed_mps: float
    max_speed_mps: float

    @classmethod
    def from_control(cls, control: ControlSettings) -> VehicleLimits:
        """The limits a scenario's ``control`` section sets."""
        return cls(
            (float(control.u_min_mps2[0]), float(control.u_min_mps2[1])),
            (float(control.u_max_mps2[0]), float(control.u_max_mps2[1])),
            float(control.min_speed_mps),
            float(control.max_speed_mps),
        )

    def clip_input(self, u: ArrayLike) -> np.ndarray:
        """``u`` clipped to the actuator box."""
        return np.clip(np.asarray(u, dtype=float), self.u_min_mps2, self.u_max_mps2)


def kinematics_rhs(
    state: ArrayLike, u: ArrayLike, limits: VehicleLimits | None = None, wind_mps: ArrayLike | None = None
) -> np.ndarray:
    """Time derivative of the state (eq. nonlinear_model), vectorised over leading axes.

    Without ``limits`` it is the paper's model exactly (``v`` must be non-zero); with them,
    ``omega`` divides by ``max(v, min_speed)`` and ``v'`` is zeroed where it would push the
    speed out of the envelope. ``wind_mps`` (shape (..., 2)) adds to the ground velocity.
    """
    x = np.asarray(state, dtype=float)
    uu = np.asarray(u, dtype=float)
    theta, v = x[..., 2], x[..., 3]
    c, s = np.cos(theta), np.sin(theta)
    u1, u2 = uu[..., 0], uu[..., 1]
    vdot = u1 * c + u2 * s
    if limits is None:
        v_div = v
    else:
        v_div = np.maximum(v, limits.min_speed_mps)
        stuck = ((v <= limits.min_speed_mps) & (vdot < 0.0)) | ((v >= limits.max_speed_mps) & (vdot > 0.0))
        vdot = np.where(stuck, 0.0, vdot)
    out = np.empty(np.broadcast_shapes(x.shape, uu.shape[:-1] + (4,)))
    out[..., 0] = v * c
    out[..., 1] = v * s
    out[..., 2] = (-u1 * s + u2 * c) / v_div
    out[..., 3] = vdot
    if wind_mps is not None:
        w = np.asarray(wind_mps, dtype=float)
        out[..., 0] += w[..., 0]
        out[..., 1] += w[..., 1]
    return out


def rk4_step(
    state: ArrayLike,
    u: ArrayLike | Callable[[np.ndarray], np.ndarray],
    dt_s: float,
    substeps: int = 10,
    limits: VehicleLimits | None = None,
    wind_mps: ArrayLike | None = None,
) -> np.ndarray:
    """Integrate ``dt_s`` with ``substeps`` classical RK4 steps, ``u`` and wind held constant.

    ``u`` may also be a function of the state (a feedback law evaluated at every stage),
    which is how the analytic constant-turn solution is checked.

    With ``limits`` the speed is clipped to the envelope after each sub-step (RK4's stages
    can overshoot a limit by O(h^2)).
    """
    if substeps < 1:
        raise DynamicsError(f"substeps must be >= 1, got {substeps}")
    x = np.array(state, dtype=float)
    h = dt_s / substeps
    if limits is not None and not callable(u) and x.shape == (4,):
        return _rk4_scalar(
            x,
            np.asarray(u, dtype=float),
            h,
            substeps,
            limits,
            np.zeros(2) if wind_mps is None else np.asarray(wind_mps, dtype=float),
        )
    law = u if callable(u) else (lambda _x: u)
    for _ in range(substeps):
        k1 = kinematics_rhs(x, law(x), limits, wind_mps)
        x2 = x + 0.5 * h * k1
        k2 = kinematics_rhs(x2, law(x2), limits, wind_mps)
        x3 = x + 0.5 * h * k2
        k3 = kinematics_rhs(x3, law(x3), limits, wind_mps)
        x4 = x + h * k3
        k4 = kinematics_rhs(x4, law(x4), limits, wind_mps)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if limits is not None:
            x[..., 3] = np.clip(x[..., 3], limits.min_speed_mps, limits.max_speed_mps)
    return x


def _rk4_scalar(
    x: np.ndarray, u: np.ndarray, h: float, substeps: int, limits: VehicleLimits, wind: np.ndarray
) -> np.ndarray:
    """:func:`rk4_step` for one vehicle in plain floats (numpy's per-call overhead dominates at size 4).

    The same arithmetic as the vectorised path (same stages, limits and clipping).
    """
    u1, u2 = float(u[0]), float(u[1])
    wx, wy = float(wind[0]), float(wind[1])
    vmin, vmax = limits.min_speed_mps, limits.max_speed_mps
    cos, sin = math.cos, math.sin

    def f(th: float, v: float) -> tuple[float, float, float, float]:
        c, s = cos(th), sin(th)
        vdot = u1 * c + u2 * s
        if (v <= vmin and vdot < 0.0) or (v >= vmax and vdot > 0.0):
            vdot = 0.0
        return v * c + wx, v * s + wy, (-u1 * s + u2 * c) / max(v, vmin), vdot

    px, py, th, v = (float(val) for val in x)
    for _ in range(substeps):
        a1, b1, c1, d1 = f(th, v)
        a2, b2, c2, d2 = f(th + 0.5 * h * c1, v + 0.5 * h * d1)
        a3, b3, c3, d3 = f(th + 0.5 * h * c2, v + 0.5 * h * d2)
        a4, b4, c4, d4 = f(th + h * c3, v + h * d3)
        px += (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        py += (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        th += (h / 6.0) * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        v += (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        v = min(max(v, vmin), vmax)
    return np.array([px, py, th, v])


class TruthModel:
    """One simulated vehicle: its true state, its actuator limits and the wind it feels.

    ``step(u, dt)`` clips ``u`` to the actuator box, integrates the kinematics with the
    current wind held over the step, then advances the wind. Same Generator seed, same
    inputs -> the same trajectory, bit for bit.
    """

    def __init__(
        self, initial_state: ArrayLike, limits: VehicleLimits, wind: WindProcess | None, substeps: int = 10
    ) -> None:
        x0 = np.array(initial_state, dtype=float)
        if x0.shape != (4,) or not np.all(np.isfinite(x0)):
            raise DynamicsError(f"initial state must be 4 finite numbers [x, y, theta, v], got {x0!r}")
        if substeps < 1:
            raise DynamicsError(f"substeps must be >= 1, got {substeps}")
        x0[3] = np.clip(x0[3], limits.min_speed_mps, limits.max_speed_mps)
        self._state = x0
        self._limits = limits
        self._wind = wind
        self._substeps = int(substeps)
        self._t_s = 0.0
        self._last_u = np.zeros(2)

    @property
    def state(self) -> np.ndarray:
        """Current true state [x_m, y_m, theta_rad, v_mps] (theta unwrapped)."""
        return self._state.copy()

    @property
    def t_s(self) -> float:
        """Simulated time since construction, s."""
        return self._t_s

    @property
    def limits(self) -> VehicleLimits:
        return self._limits

    @property
    def last_input(self) -> np.ndarray:
        """The (clipped) input applied in the last step."""
        return self._last_u.copy()

    def wind_mps(self) -> np.ndarray:
        """The wind velocity that the next step will feel."""
        return np.zeros(2) if self._wind is None else self._wind.velocity_mps()

    def ground_velocity_mps(self) -> np.ndarray:
        """Current ground velocity: airspeed along the heading plus wind."""
        th, v = self._state[2], self._state[3]
        return np.array([v * np.cos(th), v * np.sin(th)]) + self.wind_mps()

    def observed_state(self) -> np.ndarray:
        """What the vehicle reports (as MAVLink LOCAL_POSITION_NED would): ``[x, y, course, ground speed]``.

        A GNSS/INS measures ground velocity, not airspeed, so the estimate a GCS receives
        carries the course ``atan2(vy, vx)`` and the ground speed; with no wind these equal
        the kinematic heading and speed. The course is unwrapped to stay within pi of the
        heading, so it is continuous along a flight.
        """
        vg = self.ground_velocity_mps()
        speed = float(np.hypot(vg[0], vg[1]))
        heading = self._state[2]
        course = (
            heading if speed < 1e-9 else heading + float(np.angle(np.exp(1j * (np.arctan2(vg[1], vg[0]) - heading))))
        )
        return np.array([self._state[0], self._state[1], course, speed])

    def step(self, u: ArrayLike, dt_s: float) -> np.ndarray:
        """Apply ``u`` (clipped to the box) for ``dt_s`` seconds; returns the new state."""
        uu = np.asarray(u, dtype=float)
        if uu.shape != (2,) or not np.all(np.isfinite(uu)):
            raise DynamicsError(f"input must be 2 finite numbers [u1, u2], got {uu!r}")
        if not dt_s > 0.0:
            raise DynamicsError(f"step must be > 0 s, got {dt_s!r}")
        uu = self._limits.clip_input(uu)
        self._state = rk4_step(self._state, uu, dt_s, self._substeps, self._limits, self.wind_mps())
        if self._wind is not None:
            self._wind.advance(dt_s)
        self._t_s += dt_s
        self._last_u = uu
        return self._state.copy()


def truth_model_for(
    scenario: Scenario, initial_state: ArrayLike, rng: np.random.Generator, substeps: int = 10
) -> TruthModel:
    """The truth model a scenario defines: its actuator box, speed envelope and wind (drawn from ``rng``)."""
    return TruthModel(
        initial_state, VehicleLimits.from_control(scenario.control), WindProcess(scenario.wind, rng), substeps
    )
