"""Planner errors."""

from __future__ import annotations

from gcs_bs.errors import GcsError

__all__ = ["PlannerError"]


class PlannerError(GcsError):
    """A reference cannot be planned (start inside an NFZ, no field direction, ...)."""
