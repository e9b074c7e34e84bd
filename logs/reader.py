"""Read a run directory back: every process's MCAP file, merged in time order.

Each file is read with mcap's sequential stream reader (no seeking, no summary needed), so a
``.mcap.partial`` left by a killed process, or a file cut at any byte, yields every record
up to its last complete chunk; :class:`FileSummary` says how many messages and bytes were
read, whether the file was finished, and what stopped the reading. Messages are merged
across files by (log_time, publish_time, file, position in file): simulation time first,
the wall clock breaking ties so a frame's send precedes its receive in lockstep runs.
JSON channels decode to dicts, ``mavlink2`` channels to pymavlink messages via
:class:`protocol.mavlink.MavCodec` (signatures are not checked when reading);
:meth:`RunLog.records` reads a channel as its typed record kind (:mod:`logs.records`), the
names of older records versions mapped to this release's.
"""

from __future__ import annotations

import heapq
import json
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

import yaml
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from logs.errors import LogError, LogUserError
from logs.recorder import MAVLINK_ENCODING, PARTIAL_SUFFIX
from logs.records import file_records_version
from protocol.mavlink import MavCodec, ParseStats

__all__ = ["DAMAGED_FILE_ERRORS", "FileSummary", "LogRecord", "RunLog", "open_run", "read_mcap_file"]


def _decompression_errors() -> tuple[type[Exception], ...]:
    try:
        import zstandard
    except ImportError:  # mcap then refuses zstd chunks with an McapError
        return ()
    return (zstandard.ZstdError,)


#: What reading a cut or damaged MCAP file raises: mcap's own errors (bad magic, end of file,
#: record too long), a failed CRC or undecodable text (ValueError), a short record (struct.error),
#: a corrupt compressed chunk (zstandard.ZstdError; lz4 raises RuntimeError), an I/O error, a
#: message on a channel never defined (LogError). Anything else is a bug and propagates.
DAMAGED_FILE_ERRORS: tuple[type[Exception], ...] = (
    McapError,
    ValueError,
    struct.error,
    EOFError,
    MemoryError,
    OSError,
    RuntimeError,
    LogError,
    *_decompression_errors(),
)


_R = TypeVar("_R", covariant=True)


class _RecordKind(Protocol[_R]):
    """A record class of :mod:`logs.records`, as an object: its topic suffix and its reader."""

    @property
    def TOPIC(self) -> str: ...  # the class constant

    def from_record(self, d: Mapping[str, Any], version: int = ...) -> _R: ...


@dataclass(frozen=True)
class LogRecord:
    """One message of a run. ``value``: dict (json), list of pymavlink messages (mavlink2), else bytes."""

    log_time_ns: int
    publish_time_ns: int
    process: str
    topic: str
    message_encoding: str
    sequence: int
    data: bytes
    value: Any
    channel_metadata: dict[str, str] = field(default_factory=dict)

    @property
    def t_s(self) -> float:
        return self.log_time_ns * 1e-9


@dataclass(frozen=True)
class FileSummary:
    """What could be read from one process's file."""

    path: Path
    process: str
    finished: bool  # footer read and the file carries its final name
    messages_read: int
    bytes_read: int  # offset just past the last record read completely
    file_size_bytes: int
    error: str | None  # why reading stopped early (None when the whole file was read)
    metadata: dict[str, dict[str, str]]
    topics: dict[str, str]  # topic -> message encoding
    attachments: dict[str, bytes]
    dialect_mismatch: bool  # a mavlink2 channel was written with a different dialect
    mavlink_stats: ParseStats


@dataclass(frozen=True)
class _Raw:
    msg: Message
    channel: Channel


def _process_name(path: Path) -> str:
    name = path.name
    if name.endswith(PARTIAL_SUFFIX):
        name = name[: -len(PARTIAL_SUFFIX)]
    return name[: -len(".mcap")] if name.endswith(".mcap") else name


def _scan(path: Path) -> tuple[list[_Raw], dict[str, Any]]:
    """Every message of ``path`` with its channel, plus what else was found, tolerating truncation."""
    raws: list[_Raw] = []
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    info: dict[str, Any] = {"finished_footer": False, "error": None, "bytes_read": 0}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, validate_crcs=True, record_size_limit=1 << 30)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise LogError(f"message on unknown channel {record.channel_id}")
                    raws.append(_Raw(record, channel))
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    attachments[record.name] = bytes(record.data)
                elif isinstance(record, Footer):
                    info["finished_footer"] = True
                info["bytes_read"] = stream.tell()
            info["bytes_read"] = stream.tell()  # the closing magic after the footer
        except DAMAGED_FILE_ERRORS as exc:  # truncated or corrupt input: keep what was read, say why it stopped
            info["error"] = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    info.update(metadata=metadata, attachments=attachments, schemas=schemas)
    return raws, info


def _decode(raw: _Raw, process: str, codec: MavCodec) -> tuple[LogRecord, ParseStats | None]:
    ch, msg = raw.channel, raw.msg
    stats = None
    data = bytes(msg.data)
    if ch.message_encoding == "json":
        try:
            value: Any = json.loads(data)
        except ValueError:
            value = data
    elif ch.message_encoding == MAVLINK_ENCODING:
        result = codec.parse_datagram(data)
        value, stats = result.messages, result.stats
    else:
        value = data
    record = LogRecord(
        log_time_ns=int(msg.log_time),
        publish_time_ns=int(msg.publish_time),
        process=process,
        topic=ch.topic,
        message_encoding=ch.message_encoding,
        sequence=int(msg.sequence),
        data=data,
        value=value,
        channel_metadata=dict(ch.metadata),
    )
    return record, stats


def read_mcap_file(path: str | Path, codec: MavCodec | None = None) -> tuple[FileSummary, list[LogRecord]]:
    """One file's summary and its records sorted by (log_time, publish_time, file order)."""
    path = Path(path)
    if not path.is_file():
        raise LogUserError(f"no log file {path}")
    codec = codec if codec is not None else MavCodec(0, 0)
    process = _process_name(path)
    raws, info = _scan(path)
    records: list[LogRecord] = []
    stats = ParseStats()
    mismatch = False
    key = codec.dialect_info.cache_key
    topics: dict[str, str] = {}
    for raw in raws:
        record, st = _decode(raw, process, codec)
        records.append(record)
        topics[record.topic] = record.message_encoding
        if st is not None:
            stats = stats + st
            mismatch = mismatch or record.channel_metadata.get("dialect_cache_key", key) != key
    order = sorted(range(len(records)), key=lambda i: (records[i].log_time_ns, records[i].publish_time_ns, i))
    summary = FileSummary(
        path=path,
        process=process,
        finished=bool(info["finished_footer"]) and not path.name.endswith(PARTIAL_SUFFIX),
        messages_read=len(records),
        bytes_read=int(info["bytes_read"]),
        file_size_bytes=path.stat().st_size,
        error=info["error"],
        metadata=info["metadata"],
        topics=topics,
        attachments=info["attachments"],
        dialect_mismatch=mismatch,
        mavlink_stats=stats,
    )
    return summary, [records[i] for i in order]


class RunLog:
    """A run directory read back: per-file summaries, the scenario, and the merged messages."""

    def __init__(self, run_dir: Path, files: list[FileSummary], per_file: list[list[LogRecord]]) -> None:
        self.run_dir = run_dir
        self.files = files
        self._per_file = per_file

    @property
    def finished(self) -> bool:
        """True when every process closed its file cleanly."""
        return all(f.finished for f in self.files)

    @property
    def message_count(self) -> int:
        return sum(f.messages_read for f in self.files)

    @property
    def scenario_yaml(self) -> str | None:
        """The resolved scenario YAML recorded by the first file that has one."""
        for f in self.files:
            text = f.metadata.get("scenario", {}).get("yaml")
            if text:
                return text
        return None

    @property
    def scenario(self) -> dict[str, Any] | None:
        """The resolved scenario as a plain mapping (feed it to ``protocol.parse_scenario``)."""
        text = self.scenario_yaml
        return yaml.safe_load(text) if text else None

    def file(self, process: str) -> FileSummary:
        for f in self.files:
            if f.process == process:
                return f
        raise LogUserError(f"run {self.run_dir} has no file of process {process!r}")

    def topics(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for f in self.files:
            out.update(f.topics)
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogRecord]:
        """All records of all files merged in time order (optionally only ``topics``)."""
        wanted = set(topics) if topics is not None else None

        def keyed(index: int, records: list[LogRecord]) -> Iterator[tuple[tuple[int, int, int, int], LogRecord]]:
            for pos, rec in enumerate(records):
                if wanted is None or rec.topic in wanted:
                    yield (rec.log_time_ns, rec.publish_time_ns, index, pos), rec

        streams = [keyed(i, recs) for i, recs in enumerate(self._per_file)]
        for _, rec in heapq.merge(*streams, key=lambda item: item[0]):
            yield rec

    def records(self, kind: _RecordKind[_R], process: str) -> list[_R]:
        """Every ``kind`` record of ``process`` (topic ``/<process>/<kind.TOPIC>``) in time order.

        Records of an older records version are read with their old field names mapped; a file
        of a newer version, or a record missing a field, is a :class:`LogError` (one line)."""
        topic = f"/{process}/{kind.TOPIC}"
        versions: dict[str, int] = {}
        out: list[_R] = []
        for rec in self.messages([topic]):
            version = versions.get(rec.process)
            if version is None:
                f = self.file(rec.process)
                version = versions[rec.process] = file_records_version(f.metadata.get("run", {}), str(f.path))
            if not isinstance(rec.value, dict):
                continue  # undecodable JSON: not a record
            try:
                out.append(kind.from_record(rec.value, version))
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                raise LogError(
                    f"{self.run_dir}: {topic} record at t = {rec.t_s:.3f} s is malformed ({type(exc).__name__}: {exc})"
                ) from None
        return out


def open_run(run_dir: str | Path, codec: MavCodec | None = None) -> RunLog:
    """Read every ``*.mcap`` and ``*.mcap.partial`` of ``run_dir`` (sorted by name)."""
    folder = Path(run_dir)
    if not folder.is_dir():
        raise LogUserError(f"no run directory {folder}")
    paths = sorted(
        p
        for p in folder.iterdir()
        if p.is_file() and (p.name.endswith(".mcap") or p.name.endswith(".mcap" + PARTIAL_SUFFIX))
    )
    if not paths:
        raise LogUserError(f"run directory {folder} holds no MCAP files")
    codec = codec if codec is not None else MavCodec(0, 0)
    files: list[FileSummary] = []
    per_file: list[list[LogRecord]] = []
    for path in paths:
        summary, records = read_mcap_file(path, codec)
        files.append(summary)
        per_file.append(records)
    return RunLog(folder, files, per_file)
