"""PID baseline: a position loop producing the acceleration setpoint, with feedforward.

Per axis of the plane: ``u = u_ref + Kp e_p + Kd e_v + Ki int(e_p)``, where ``e_p`` is the
position error and ``e_v`` the velocity error (reference velocity minus the velocity of
the estimate, ``v [cos theta, sin theta]``), so the derivative acts on the measured
velocity rather than a differenced position. The plant from ``u`` to position is a double
integrator (``q'' = u``, eq. z_ddot), for which ``s^3 + Kd s^2 + Kp s + Ki = (s + w)^3``
places a triple closed-loop pole at ``-w``: ``Kd = 3w, Kp = 3w^2, Ki = w^3``. The default
``w = 1 rad/s`` is ten slots per radian at dt = 0.1 s (well inside the sampling limit) and
keeps the increments of a 1-2 m error within the increment box. Anti-windup: the integral
is clamped and frozen while the output saturates. The same limits as the MPC apply.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from gcs_bs.control.base import Command, InputLimits, check_estimate
from gcs_bs.control.linearise import ReferenceRates
from gcs_bs.planner.reference import Reference
from protocol.scenario import Scenario

__all__ = ["PidController", "PidGains"]


@dataclass(frozen=True)
class PidGains:
    """Per-axis gains (1/s^2, 1/s, 1/s^3) and the integral clamp (m s)."""

    kp: float
    kd: float
    ki: float
    integral_limit_ms: float = 5.0

    @classmethod
    def triple_pole(cls, omega_rad_s: float = 1.0) -> PidGains:
        """Gains placing the closed-loop poles of the double integrator at ``-omega`` (x3)."""
        w = float(omega_rad_s)
        return cls(kp=3.0 * w * w, kd=3.0 * w, ki=w**3)


class PidController:
    """PID for one UAS: ``step(estimate_state, slot_index, reference) -> Command``."""

    def __init__(self, scenario: Scenario, gains: PidGains | None = None) -> None:
        c = scenario.control
        self.dt_s = float(c.dt_s)
        self.limits = InputLimits.from_control(c)
        self._rates = ReferenceRates(self.dt_s, self.limits.min_speed_mps)
        self.gains = gains or PidGains.triple_pole()
        self._q = np.array(c.q, float)
        self._integral = np.zeros(2)
        self._u_prev: np.ndarray | None = None

    def prime(self, reference: Reference) -> None:
        """The reference's R_st table now (a batched eigenvalue pass over the whole reference,
        ~8 ms a UAS), not in the first slot."""
        self._rates.table(reference)

    def reset(self, u_prev: ArrayLike | None = None) -> None:
        """Forget the integral and previous input (None: start from the reference input)."""
        self._integral = np.zeros(2)
        self._u_prev = None if u_prev is None else np.asarray(u_prev, float).copy()

    def step(self, estimate_state: ArrayLike, slot_index: int, reference: Reference) -> Command:
        """The PID acceleration setpoint for this slot."""
        x = check_estimate(estimate_state)
        t0 = time.perf_counter()
        x_ref, u_ref = reference.state_at(slot_index), reference.input_at(slot_index)
        g = self.gains
        e_p = x_ref[:2] - x[:2]
        v_ref = x_ref[3] * np.array([np.cos(x_ref[2]), np.sin(x_ref[2])])
        v_est = x[3] * np.array([np.cos(x[2]), np.sin(x[2])])
        e_v = v_ref - v_est
        u_prev = (
            np.clip(u_ref, self.limits.u_min_mps2, self.limits.u_max_mps2) if self._u_prev is None else self._u_prev
        )
        candidate = np.clip(self._integral + e_p * self.dt_s, -g.integral_limit_ms, g.integral_limit_ms)
        raw = u_ref + g.kp * e_p + g.kd * e_v + g.ki * candidate
        u = self.limits.saturate(raw, u_prev)
        unsaturated = np.isclose(u, raw, rtol=0.0, atol=1e-12)
        self._integral = np.where(unsaturated, candidate, self._integral)
        elapsed = time.perf_counter() - t0
        self._u_prev = u
        r_st = self._rates(reference, slot_index)
        cost = float(np.r_[e_p, 0.0, 0.0] @ self._q @ np.r_[e_p, 0.0, 0.0])
        return Command(slot_index, u.copy(), u - u_prev, r_st, cost, elapsed, "solved")
