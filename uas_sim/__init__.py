"""The simulated vehicle: truth dynamics with wind, SWIPT receiver, vehicle loop."""

from uas_sim.errors import UasSimError

__all__ = ["UasSimError"]
