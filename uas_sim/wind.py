"""Wind: a steady mean plus an Ornstein-Uhlenbeck gust per axis, added to ground velocity.

Each gust axis follows ``dg = -g/tau dt + sigma sqrt(2/tau) dW``, whose stationary law is
N(0, sigma^2) with autocorrelation ``exp(-|lag|/tau)``. It is advanced with the exact
discretisation ``g' = a g + sigma sqrt(1 - a^2) xi``, ``a = exp(-dt/tau)``, so the statistics
do not depend on the step length. The gust starts from its stationary law.
"""

from __future__ import annotations

import math

import numpy as np

from protocol.scenario import WindSettings
from uas_sim.errors import UasSimError

__all__ = ["WindError", "WindProcess"]


class WindError(UasSimError):
    """An invalid request to the wind process (a negative step, for instance)."""


class WindProcess:
    """The wind one vehicle feels; owns its gust state and its Generator."""

    def __init__(self, settings: WindSettings, rng: np.random.Generator) -> None:
        self._mean_mps = np.asarray(settings.mean_mps, dtype=float)
        self._sigma_mps = float(settings.gust_sigma_mps)
        self._tau_s = float(settings.gust_tau_s)
        self._rng = rng
        self._gust_mps = self._sigma_mps * rng.standard_normal(2)

    @property
    def mean_mps(self) -> np.ndarray:
        """The steady component (x east, y north), m/s."""
        return self._mean_mps.copy()

    @property
    def gust_mps(self) -> np.ndarray:
        """The current gust component, m/s."""
        return self._gust_mps.copy()

    def velocity_mps(self) -> np.ndarray:
        """Current wind velocity: mean plus gust, m/s."""
        return self._mean_mps + self._gust_mps

    def advance(self, dt_s: float) -> np.ndarray:
        """Advance the gust by ``dt_s`` (exact OU transition) and return the new wind velocity."""
        if not dt_s >= 0.0:
            raise WindError(f"wind step must be >= 0 s, got {dt_s!r}")
        a = math.exp(-dt_s / self._tau_s)
        self._gust_mps = a * self._gust_mps + self._sigma_mps * math.sqrt(
            max(0.0, 1.0 - a * a)
        ) * self._rng.standard_normal(2)
        return self.velocity_mps()

    def sample_path(self, dt_s: float, n_steps: int) -> np.ndarray:
        """Advance ``n_steps`` times and return the (n_steps, 2) wind velocities (for statistics)."""
        out = np.empty((n_steps, 2))
        for i in range(n_steps):
            out[i] = self.advance(dt_s)
        return out
