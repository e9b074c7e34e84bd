"""SWIPT beamforming and power splitting per slot (paper Section V-B, Algorithm 2)."""

from gcs_bs.beamforming.decision import SCHEMES, BeamformingDecision, BeamformingError, Scheme, SlotRequest
from gcs_bs.beamforming.optimiser import SlotOptimiser, solve_slot

__all__ = [
    "SCHEMES",
    "BeamformingDecision",
    "BeamformingError",
    "Scheme",
    "SlotOptimiser",
    "SlotRequest",
    "solve_slot",
]
