"""The one exception base of the ``lawn_swipt`` composition package."""

from __future__ import annotations

__all__ = ["LaunchError", "LawnSwiptError"]


class LawnSwiptError(Exception):
    """Base of every error raised by ``lawn_swipt`` (CLI, launcher, testing kit, in-process loop, benches)."""


class LaunchError(LawnSwiptError):
    """A SITL run could not be started, or one of its processes failed."""
