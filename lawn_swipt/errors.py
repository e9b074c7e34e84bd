"""The one exception base of the ``lawn_swipt`` composition package, and its user errors.

:class:`LawnSwiptUserError` and its subclasses say the user's input or environment is at fault
(:class:`UsageError`: options; :class:`LaunchError`: a run that could not start or whose
process failed, naming the file that says why). ``lawn-swipt`` shows one line for these and
exits 2; any other exception is a bug and shows its traceback (exit 1).
"""

from __future__ import annotations

__all__ = ["LaunchError", "LawnSwiptError", "LawnSwiptUserError", "UsageError"]


class LawnSwiptError(Exception):
    """Base of every error raised by ``lawn_swipt`` (CLI, launcher, testing kit, in-process loop, benches)."""


class LawnSwiptUserError(LawnSwiptError):
    """The user's input or environment is at fault: one line, exit 2."""


class UsageError(LawnSwiptUserError):
    """A command's options or inputs are invalid (out of range, inconsistent with the scenario)."""


class LaunchError(LawnSwiptUserError):
    """A SITL run could not be started, or one of its processes failed."""
