"""The stream-function reference planner (paper Section IV, Algorithm 1)."""

from gcs_bs.planner.clearance import Clearance, Problem, find_problem, reference_clearance
from gcs_bs.planner.errors import PlannerError
from gcs_bs.planner.fallback import FallbackSettings
from gcs_bs.planner.field import FieldZone, GuidanceField
from gcs_bs.planner.plan import (
    NfzTrack,
    PlannerSettings,
    min_clearance,
    nfz_tracks,
    plan_reference,
    plan_references,
)
from gcs_bs.planner.reference import Reference

__all__ = [
    "Clearance",
    "FallbackSettings",
    "FieldZone",
    "GuidanceField",
    "NfzTrack",
    "PlannerError",
    "PlannerSettings",
    "Problem",
    "Reference",
    "find_problem",
    "min_clearance",
    "nfz_tracks",
    "plan_reference",
    "plan_references",
    "reference_clearance",
]
