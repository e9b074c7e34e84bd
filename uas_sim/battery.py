"""The vehicle's energy store: harvested RF energy in, propulsion power out.

Harvested power at these ranges is microwatts against tens of watts of propulsion, so the
state of charge is dominated by propulsion; the harvested energy is kept as its own
cumulative figure so the SWIPT contribution stays visible in telemetry and logs.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.scenario import Battery as BatterySettings
from uas_sim.errors import UasSimError

__all__ = ["BatteryError", "BatteryModel", "BatteryState"]


class BatteryError(UasSimError):
    """An invalid step of the battery model."""


@dataclass(frozen=True)
class BatteryState:
    """One reading of the battery: stored and harvested energy, state of charge."""

    energy_j: float
    harvested_j: float
    consumed_j: float
    soc: float


class BatteryModel:
    """Integrates harvested and propulsion power over each slot (rectangle rule, exact for piecewise-constant power)."""

    def __init__(self, settings: BatterySettings) -> None:
        self._capacity_j = float(settings.capacity_j)
        self._propulsion_w = float(settings.propulsion_power_w)
        self._energy_j = float(settings.initial_soc) * self._capacity_j
        self._harvested_j = 0.0
        self._consumed_j = 0.0

    @property
    def capacity_j(self) -> float:
        return self._capacity_j

    def step(self, harvested_power_w: float, dt_s: float, propelling: bool = True) -> BatteryState:
        """Add ``harvested_power_w * dt_s``, remove the propulsion draw, clamp to [0, capacity]."""
        if not dt_s > 0.0:
            raise BatteryError(f"battery step must be > 0 s, got {dt_s!r}")
        if not harvested_power_w >= 0.0:
            raise BatteryError(f"harvested power must be >= 0 W, got {harvested_power_w!r}")
        gained = harvested_power_w * dt_s
        spent = self._propulsion_w * dt_s if propelling else 0.0
        self._harvested_j += gained
        self._consumed_j += spent
        self._energy_j = min(self._capacity_j, max(0.0, self._energy_j + gained - spent))
        return self.state()

    def state(self) -> BatteryState:
        """The current reading."""
        return BatteryState(self._energy_j, self._harvested_j, self._consumed_j, self._energy_j / self._capacity_j)
