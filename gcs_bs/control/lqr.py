"""Discrete LQR baseline on the same linearisation as the MPC (eqs. mata, matb, spacestate).

At each slot the gain comes from the discrete algebraic Riccati equation for
``(A~_n, B~_n, Q, R)`` at the reference point ``(x_ref[n], u_ref[n])`` (scipy's
``solve_discrete_are``), recomputed only when that point moves (heading, speed or
reference input changed by more than a small tolerance); ``u = u_ref[n] - K x~`` with the
heading error wrapped, then limited to the same increment and actuator boxes the MPC
honours. The same Q and R as the MPC: the scenario's weights, not retuned either way.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_discrete_are

from gcs_bs.control.base import Command, ControlError, InputLimits, check_estimate, state_error
from gcs_bs.control.linearise import discretise, jacobians, stabilizability_rate_bits
from gcs_bs.planner.reference import Reference
from protocol.scenario import Scenario

__all__ = ["LqrController", "lqr_gain"]


def lqr_gain(a_tilde: np.ndarray, b_tilde: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Infinite-horizon discrete LQR gain ``K = (R + B'PB)^-1 B'PA`` (2 x 4)."""
    try:
        p = solve_discrete_are(a_tilde, b_tilde, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ControlError(f"discrete Riccati equation has no stabilising solution: {exc}") from None
    return np.linalg.solve(r + b_tilde.T @ p @ b_tilde, b_tilde.T @ p @ a_tilde)


class LqrController:
    """LQR for one UAS: ``step(estimate_state, slot_index, reference) -> Command``."""

    #: Re-solve the Riccati equation when the linearisation point moves by more than this
    #: (rad, m/s, m/s^2 in the max-norm). K is smooth in the point; 0.02 rad of heading is
    #: ~1 deg, and re-solving scipy's DARE every slot would dominate the loop.
    relinearise_tol = 2e-2

    def __init__(self, scenario: Scenario) -> None:
        c = scenario.control
        self.dt_s = float(c.dt_s)
        self.limits = InputLimits.from_control(c)
        self._q = np.array(c.q, float)
        self._r = np.array(c.r, float)
        if np.linalg.eigvalsh(self._r).min() <= 0.0:
            raise ControlError("LQR needs R positive definite")
        self._point: np.ndarray | None = None
        self._gain = np.zeros((2, 4))
        self._r_st = 0.0
        self._u_prev: np.ndarray | None = None

    def prime(self, reference: Reference) -> None:
        """Nothing to compute ahead: the LQR relinearises about the state it is given."""

    def reset(self, u_prev: ArrayLike | None = None) -> None:
        """Forget the previous input (None: start from the reference input)."""
        self._u_prev = None if u_prev is None else np.asarray(u_prev, float).copy()

    @property
    def gain(self) -> np.ndarray:
        """The gain in force (2 x 4)."""
        return self._gain.copy()

    def step(self, estimate_state: ArrayLike, slot_index: int, reference: Reference) -> Command:
        """``u = u_ref - K x~`` at this slot's linearisation, limited to the boxes."""
        x = check_estimate(estimate_state)
        x_ref, u_ref = reference.state_at(slot_index), reference.input_at(slot_index)
        t0 = time.perf_counter()
        point = np.array([x_ref[2], max(x_ref[3], self.limits.min_speed_mps), u_ref[0], u_ref[1]])
        if self._point is None or np.max(np.abs(point - self._point)) > self.relinearise_tol:
            a, b = jacobians(x_ref, u_ref, self.limits.min_speed_mps)
            ad, bd = discretise(a, b, self.dt_s)
            self._gain = lqr_gain(ad, bd, self._q, self._r)
            self._r_st = stabilizability_rate_bits(ad)
            self._point = point
        err = state_error(x, x_ref)
        u_prev = (
            np.clip(u_ref, self.limits.u_min_mps2, self.limits.u_max_mps2) if self._u_prev is None else self._u_prev
        )
        u = self.limits.saturate(u_ref - self._gain @ err, u_prev)
        elapsed = time.perf_counter() - t0
        self._u_prev = u
        u_tilde = u - u_ref
        cost = float(err @ self._q @ err + u_tilde @ self._r @ u_tilde)
        return Command(slot_index, u.copy(), u - u_prev, self._r_st, cost, elapsed, "solved")
