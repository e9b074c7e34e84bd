"""The one exception base of the ``logs`` package."""

from __future__ import annotations

__all__ = ["LogError"]


class LogError(Exception):
    """Base of every error raised by ``logs`` (record, read, replay, export)."""
