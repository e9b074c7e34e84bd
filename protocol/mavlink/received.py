"""What the codec hands out: a received frame as a value, and the shape of a pymavlink message.

:class:`Received` is one accepted frame of a datagram: the decoded message with what the
frame said about it (ids, sequence, whether its signature was verified and on which link).
The codec fills it in while it parses; no one attaches private attributes to pymavlink
objects or reads them back with ``getattr``.

:class:`MavMessage` is the structural type of a pymavlink message object (decoded or built by
:meth:`~protocol.mavlink.codec.MavCodec.message`): the methods the project calls, and the
generated fields as attributes. The fields are generated per message from the dialect XML,
so attribute access is typed ``Any``: that part is dynamic by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["MavMessage", "Received"]


class MavMessage(Protocol):
    """A pymavlink message object (only :mod:`protocol.mavlink` imports pymavlink)."""

    def get_type(self) -> str: ...

    def get_msgId(self) -> int: ...

    def get_srcSystem(self) -> int: ...

    def get_srcComponent(self) -> int: ...

    def get_seq(self) -> int: ...

    def get_fieldnames(self) -> list[str]: ...

    def get_msgbuf(self) -> bytearray: ...

    def format_attr(self, field: str) -> object: ...

    def __getattr__(self, name: str) -> Any: ...  # the message's generated fields


@dataclass(frozen=True, slots=True)
class Received:
    """One accepted frame: the message and what its header and signature said."""

    message: MavMessage
    msg_id: int
    #: the message name, e.g. "LAWN_SLOT_COMMAND"
    name: str
    system_id: int
    component_id: int
    seq: int
    #: the frame carried a signature the codec accepted (verified under signing; unchecked with signing off)
    signed: bool
    #: the signature's link id (None for an unsigned frame)
    link_id: int | None
    #: the signature's 48-bit timestamp in 10 us ticks since 2015-01-01 (None for an unsigned frame)
    signature_timestamp_ticks: int | None
