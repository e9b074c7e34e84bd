"""SWIPT beamforming and power splitting per slot (paper Section V-B, Algorithm 2)."""

from gcs_bs.beamforming.decision import SCHEMES, BeamformingDecision, BeamformingError, Scheme, SlotRequest
from gcs_bs.beamforming.optimiser import SlotOptimiser, solve_slot
from gcs_bs.beamforming.probe import ProbePolicy
from gcs_bs.beamforming.problem import FblFormulaError, SlotProblem

__all__ = [
    "SCHEMES",
    "BeamformingDecision",
    "BeamformingError",
    "FblFormulaError",
    "ProbePolicy",
    "Scheme",
    "SlotOptimiser",
    "SlotProblem",
    "SlotRequest",
    "solve_slot",
]
