"""What every controller shares: the command it emits, the limits it honours, the error state.

A controller is stepped once per slot, ``controller.step(estimate_state, slot_index,
reference) -> Command``; it keeps the previous input in its own memory (``reset`` seeds it),
so the networked GCS runs one object per vehicle and calls exactly what the in-process
loop calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from gcs_bs.errors import GcsError
from gcs_bs.planner.reference import Reference
from protocol.scenario import ControlSettings

__all__ = [
    "Command",
    "ControlError",
    "Controller",
    "InputLimits",
    "check_estimate",
    "state_error",
    "wrap_pi",
]


class ControlError(GcsError):
    """A controller was given an invalid estimate, reference or setting."""


@dataclass(frozen=True, eq=False)
class Command:
    """One slot's control output.

    ``u`` is the acceleration setpoint (m/s^2, paper plane) to apply for the slot;
    ``delta_u`` its increment over the previous slot's input; ``r_st_bits`` the
    stabilizability rate of Theorem 1 at this slot's linearisation (bits per slot);
    ``cost`` the MPC cost ell at the optimum (LQR/PID: the one-step quadratic cost of the
    error); ``solve_time_s`` the wall time of the optimisation; ``status`` the solver's word.
    """

    slot_index: int
    u: np.ndarray
    delta_u: np.ndarray
    r_st_bits: float
    cost: float
    solve_time_s: float
    status: str


class Controller(Protocol):
    """The controller step API (MPC, LQR and PID all implement it)."""

    def step(self, estimate_state: ArrayLike, slot_index: int, reference: Reference) -> Command:
        """The command for slot ``slot_index`` given the state estimate at that slot."""
        ...

    def reset(self, u_prev: ArrayLike | None = None) -> None:
        """Forget the memory; seed the previous input (None: the reference input at the next step)."""
        ...

    def prime(self, reference: Reference) -> None:
        """Compute now what depends on ``reference`` alone (not on any state), so the first
        slot does not pay for it; the commands are the same either way."""
        ...


@dataclass(frozen=True)
class InputLimits:
    """The actuator box on u and the per-slot increment box on Delta u (m/s^2)."""

    u_min_mps2: np.ndarray
    u_max_mps2: np.ndarray
    du_min_mps2: np.ndarray
    du_max_mps2: np.ndarray
    min_speed_mps: float
    max_speed_mps: float

    @classmethod
    def from_control(cls, control: ControlSettings) -> InputLimits:
        """The limits a scenario's ``control`` section sets."""
        return cls(
            np.asarray(control.u_min_mps2, float),
            np.asarray(control.u_max_mps2, float),
            np.asarray(control.du_min_mps2, float),
            np.asarray(control.du_max_mps2, float),
            float(control.min_speed_mps),
            float(control.max_speed_mps),
        )

    def saturate(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """``u`` limited to the increment box around ``u_prev``, then to the actuator box."""
        du = np.clip(u - u_prev, self.du_min_mps2, self.du_max_mps2)
        return np.clip(u_prev + du, self.u_min_mps2, self.u_max_mps2)


def wrap_pi(angle_rad: ArrayLike) -> np.ndarray:
    """Angles wrapped to (-pi, pi] (vectorised)."""
    a = np.asarray(angle_rad, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def state_error(state: ArrayLike, ref_state: ArrayLike) -> np.ndarray:
    """``x - x_ref`` with the heading error wrapped to (-pi, pi] (NOTES 4)."""
    e = np.asarray(state, dtype=float) - np.asarray(ref_state, dtype=float)
    e[..., 2] = wrap_pi(e[..., 2])
    return e


def check_estimate(estimate_state: ArrayLike) -> np.ndarray:
    """The estimate as a finite float array of shape (4,), or a ControlError."""
    x = np.asarray(estimate_state, dtype=float)
    if x.shape != (4,) or not np.all(np.isfinite(x)):
        raise ControlError(f"state estimate must be 4 finite numbers [x, y, theta, v], got {x!r}")
    return x
