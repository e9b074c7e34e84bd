"""The one exception base of the ``protocol`` package and its user-facing subclasses."""

from __future__ import annotations

__all__ = ["ProtocolError", "ScenarioError"]


class ProtocolError(Exception):
    """Base of every error raised by ``protocol``."""


class ScenarioError(ProtocolError):
    """A scenario file or mapping is invalid.

    ``path`` is the dotted key path (``nfz[2].radius_m``) and ``str(err)`` is the one line
    shown to the user: ``nfz[2].radius_m: must be > 0, got -3``.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"{path}: {problem}" if path else problem)
