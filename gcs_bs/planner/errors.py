"""Planner errors."""

from __future__ import annotations

from gcs_bs.errors import GcsUserError

__all__ = ["PlannerError"]


class PlannerError(GcsUserError):
    """A reference cannot be planned (start inside an NFZ, no field direction, ...): the scenario's fault."""
