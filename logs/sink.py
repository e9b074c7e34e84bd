"""The record sink the station and the vehicle write to: a ``typing.Protocol`` of their calls.

:class:`~logs.recorder.McapLog` is the sink the processes use; the loops are typed against
:class:`RecordSink` so that what they need of a log is written down in one place.
``JsonObject`` is a JSON record as the loops build it: plain data, numpy arrays and tuples
(converted by :func:`logs.recorder.to_jsonable`); its values are dynamic by nature.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal, Protocol, TypeAlias

if TYPE_CHECKING:
    from logs.record_version import JsonRecord

__all__ = ["JsonObject", "JsonValue", "RecordSink"]

#: A value of a JSON record (plain data, numpy values and tuples allowed): dynamic by nature.
JsonValue: TypeAlias = Any
#: A JSON record as the loops build it.
JsonObject: TypeAlias = Mapping[str, JsonValue]


class RecordSink(Protocol):
    """What the station and the vehicle write to a process's log."""

    def write_mavlink(self, direction: Literal["tx", "rx"], peer: str, data: bytes, log_time_ns: int) -> None:
        """One datagram sent to or received from ``peer``."""
        ...

    def write_json(
        self,
        topic: str,
        record: JsonObject,
        log_time_ns: int,
        schema: Mapping[str, JsonValue] | None = None,
        *,
        check_every: bool = True,
    ) -> None:
        """A JSON record on ``topic``, checked against ``schema``."""
        ...

    def write_record(self, record: JsonRecord, log_time_ns: int) -> None:
        """A typed record (:mod:`logs.records`) on its kind's topic, checked against its derived schema."""
        ...

    def maybe_flush(self) -> None:
        """Flush when the flush interval passed; called every loop."""
        ...
