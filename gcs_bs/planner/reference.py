"""A sampled reference trajectory: what the planner produces and every controller tracks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Reference"]


@dataclass(frozen=True, eq=False)
class Reference:
    """Reference of one UAS sampled every ``dt_s``.

    ``state[n] = [x_m, y_m, theta_rad, v_mps]`` at ``t_s[n] = n * dt_s`` and
    ``u[n] = [x'', y'']`` (planar acceleration, m/s^2), consistent with the kinematics of
    eq. (nonlinear_model): ``u = [[cos, -v sin], [sin, v cos]] @ [v', omega]``. Past the last
    sample the reference holds its final state with zero acceleration.
    """

    uas_id: int
    dt_s: float
    t_s: np.ndarray
    state: np.ndarray
    u: np.ndarray
    arrived: bool

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Time of the last sample."""
        return float(self.t_s[-1]) if len(self) else 0.0

    def path_length_m(self) -> float:
        """Length of the sampled path (sum of the chords)."""
        return float(np.sum(np.hypot(np.diff(self.state[:, 0]), np.diff(self.state[:, 1]))))

    def window(self, n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
        """States and inputs for slots ``n .. n+length-1``, holding the last sample beyond the end."""
        idx = np.minimum(np.arange(n, n + length), len(self) - 1)
        state = self.state[idx].copy()
        u = self.u[idx].copy()
        u[np.arange(n, n + length) >= len(self) - 1] = 0.0
        return state, u

    def state_at(self, n: int) -> np.ndarray:
        """Reference state at slot ``n`` (the final state past the end)."""
        return self.state[min(n, len(self) - 1)].copy()

    def input_at(self, n: int) -> np.ndarray:
        """Reference input at slot ``n`` (zero past the end)."""
        return self.u[n].copy() if n < len(self) - 1 else np.zeros(2)
