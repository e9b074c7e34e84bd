"""The one exception base of the ``uas_sim`` package."""

from __future__ import annotations

__all__ = ["UasSimError"]


class UasSimError(Exception):
    """Base of every error raised by ``uas_sim`` (truth dynamics, receiver, vehicle loop)."""
