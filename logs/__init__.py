"""MCAP recording, reading, replay and export of lawn-swipt runs."""

from logs.errors import LogError

__all__ = ["LogError"]
