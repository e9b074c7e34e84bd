"""The one exception base of the ``gcs_bs`` package."""

from __future__ import annotations

__all__ = ["GcsError"]


class GcsError(Exception):
    """Base of every error raised by ``gcs_bs`` (planner, controllers, optimiser, station)."""
