"""Errors of the MAVLink adapter: subclasses of :class:`protocol.errors.ProtocolError`."""

from __future__ import annotations

from protocol.errors import ProtocolError, ProtocolUserError

__all__ = ["EndpointError", "MavlinkError"]


class MavlinkError(ProtocolError):
    """The dialect cannot be generated or loaded, or a message cannot be encoded."""


class EndpointError(MavlinkError, ProtocolUserError):
    """A ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` string is malformed or cannot be bound (a user error)."""
