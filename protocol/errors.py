"""The one exception base of the ``protocol`` package and its user-facing subclasses.

:class:`ProtocolUserError` (and its subclasses) says the user's input is at fault (a scenario
file, an endpoint string, a key file): a command shows it as one line and exits 2. A plain
:class:`ProtocolError` is a broken invariant of the code: a bug, shown with its traceback.
"""

from __future__ import annotations

__all__ = ["ProtocolError", "ProtocolUserError", "ScenarioError"]


class ProtocolError(Exception):
    """Base of every error raised by ``protocol``."""


class ProtocolUserError(ProtocolError):
    """Bad input to ``protocol`` (a file, a string or an option the user gave)."""


class ScenarioError(ProtocolUserError):
    """A scenario file or mapping is invalid.

    ``path`` is the dotted key path (``nfz[2].radius_m``) and ``str(err)`` is the one line
    shown to the user: ``nfz[2].radius_m: must be > 0, got -3``.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"{path}: {problem}" if path else problem)
