"""The one exception base of the ``gcs_bs`` package, and its user error.

:class:`GcsUserError` says the user's input is at fault (an option, a scenario the planner
cannot fly, a log to verify): commands show one line and exit 2. Any other :class:`GcsError`
is a broken invariant (a bug) and shows its traceback.
"""

from __future__ import annotations

__all__ = ["GcsError", "GcsUserError"]


class GcsError(Exception):
    """Base of every error raised by ``gcs_bs`` (planner, controllers, optimiser, station)."""


class GcsUserError(GcsError):
    """Bad input to the base station (options, a scenario it cannot plan, a run to verify)."""
