"""The one exception base of the ``logs`` package, and its user error.

:class:`LogUserError` says the user's input is at fault: a run directory that is missing,
not a lawn-swipt run or lacks what a command needs, a file that cannot be written, replay
options out of range. Commands show one line and exit 2. Any other :class:`LogError` (a
record that is not JSON, a write after close) is a bug and shows its traceback.
"""

from __future__ import annotations

__all__ = ["LogError", "LogUserError"]


class LogError(Exception):
    """Base of every error raised by ``logs`` (record, read, replay, export)."""


class LogUserError(LogError):
    """An unreadable or unsuitable log directory or file, or bad options to read, replay or export one."""
