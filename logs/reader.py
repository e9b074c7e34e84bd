"""Read a run directory back: every process's MCAP file, merged in time order.

Each file is read with mcap's sequential stream reader (no seeking, no summary needed), so a
``.mcap.partial`` left by a killed process, or a file cut at any byte, yields every record
up to its last complete chunk; :class:`FileSummary` says how many messages and bytes were
read, whether the file was finished, and what stopped the reading. Messages are merged
across files by (log_time, publish_time, file, position in file): simulation time first,
the wall clock breaking ties so a frame's send precedes its receive in lockstep runs.
Damage is told from a cut: reading that stops at the end of the file (a killed writer's
``.partial``, a copy cut short) keeps what was read and says so; a chunk or data-section
CRC that fails, a summary whose CRC fails, an undecodable record with bytes still after it,
or a finished file (footer and closing magic in place) that cannot be read to its footer is
a :class:`~logs.errors.LogUserError` naming the file and the byte offset. The scenario
recorded in a file's metadata is checked against its sha256 (when the writer recorded one)
and read back through :mod:`protocol.scenario_load`, never used unchecked.
JSON channels decode to dicts, ``mavlink2`` channels to pymavlink messages via
:class:`protocol.mavlink.MavCodec` (signatures are not checked when reading);
:meth:`RunLog.records` reads a channel as its typed record kind (:mod:`logs.records`), the
names of older records versions mapped to this release's.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol, TypeVar

from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader

from logs.errors import LogError, LogUserError
from logs.recorder import MAVLINK_ENCODING, PARTIAL_SUFFIX, SCENARIO_SHA256_KEY, log_epoch_ns
from logs.records import file_records_version
from protocol.errors import ScenarioError
from protocol.mavlink import MavCodec, ParseStats
from protocol.scenario import Scenario
from protocol.scenario_load import parse_scenario, scenario_data_from_text, scenario_to_dict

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

    #: simulation time (ns since the run's t = 0): the MCAP log_time less the file's epoch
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


_FOOTER_FIELDS_BYTES = 1 + 8 + 8 + 8  # opcode, record length, summary_start, summary_offset_start


def _ends_finished(stream: Any, size: int) -> bool:
    """Whether the file's last bytes are the MCAP closing magic (a finished file, not a cut one)."""
    if size < 2 * MAGIC_SIZE:
        return False
    stream.seek(size - MAGIC_SIZE)
    tail = stream.read(MAGIC_SIZE)
    return bool(tail == b"\x89MCAP0\r\n")


def _check_summary_crc(stream: Any, footer: Footer, footer_start: int, path: Path) -> None:
    """The footer's CRC of the summary section (mcap's stream reader does not check this one)."""
    if not footer.summary_crc:
        return
    start = footer.summary_start or footer_start
    end = footer_start + _FOOTER_FIELDS_BYTES
    if not 0 <= start <= footer_start:
        raise LogUserError(f"{path}: damaged at byte {footer_start}: footer points outside the file")
    position = stream.tell()
    stream.seek(start)
    crc = zlib.crc32(stream.read(end - start))
    stream.seek(position)
    if crc != footer.summary_crc:
        raise LogUserError(
            f"{path}: damaged summary at byte {start}: CRC {crc:#010x}, footer says {footer.summary_crc:#010x}"
        )


def _scan(path: Path) -> tuple[list[_Raw], dict[str, Any]]:
    """Every message of ``path`` with its channel, plus what else was found, tolerating truncation.

    A cut (reading ran into the end of a file that is not closed by its magic) stops quietly
    with ``info["error"]`` set; damage anywhere else is a :class:`LogUserError`."""
    raws: list[_Raw] = []
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    info: dict[str, Any] = {"finished_footer": False, "error": None, "bytes_read": 0}
    with open(path, "rb") as stream:
        size = path.stat().st_size
        # no record is longer than the file: a flipped length bit is refused, not allocated
        reader = StreamReader(stream, validate_crcs=True, record_size_limit=max(size, 1))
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
                    _check_summary_crc(stream, record, int(info["bytes_read"]), path)
                info["bytes_read"] = stream.tell()
            info["bytes_read"] = stream.tell()  # the closing magic after the footer
        except DAMAGED_FILE_ERRORS as exc:  # truncated or corrupt input: which one decides what follows
            why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            at_end = stream.tell() >= size or isinstance(exc, RecordLengthLimitExceeded)
            if not at_end or _ends_finished(stream, size):
                raise LogUserError(f"{path}: damaged at byte {info['bytes_read']}: {why}") from None
            info["error"] = why
    info.update(metadata=metadata, attachments=attachments, schemas=schemas)
    return raws, info


def _check_scenario_digest(path: Path, metadata: Mapping[str, Mapping[str, str]]) -> None:
    """The recorded scenario text against its recorded sha256 (logs written before it have none)."""
    meta = metadata.get("scenario", {})
    digest, text = meta.get(SCENARIO_SHA256_KEY), meta.get("yaml")
    if digest is None or text is None:
        return
    actual = hashlib.sha256(text.encode("utf-8")).hexdigest()
    if actual != digest:
        raise LogUserError(
            f"{path}: scenario metadata damaged: its sha256 is {actual[:16]}..., recorded {digest[:16]}..."
        )


def _decode(raw: _Raw, process: str, codec: MavCodec, epoch_ns: int = 0) -> tuple[LogRecord, ParseStats | None]:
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
        log_time_ns=int(msg.log_time) - epoch_ns,  # simulation time: the file's epoch taken off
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
    _check_scenario_digest(path, info["metadata"])
    epoch = log_epoch_ns(info["metadata"].get("run", {}))
    records: list[LogRecord] = []
    stats = ParseStats()
    mismatch = False
    key = codec.dialect_info.cache_key
    topics: dict[str, str] = {}
    for raw in raws:
        record, st = _decode(raw, process, codec, epoch)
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

    def _scenario_source(self) -> tuple[FileSummary, str] | None:
        for f in self.files:
            text = f.metadata.get("scenario", {}).get("yaml")
            if text:
                return f, text
        return None

    @property
    def scenario_yaml(self) -> str | None:
        """The resolved scenario YAML recorded by the first file that has one (its sha256 checked)."""
        found = self._scenario_source()
        return found[1] if found else None

    @property
    def scenario(self) -> dict[str, Any] | None:
        """The recorded scenario as a plain mapping, checked by ``protocol``'s loader (a recorded
        scenario that does not load is a :class:`LogUserError` naming the file)."""
        scenario = self.scenario_value
        return None if scenario is None else scenario_to_dict(scenario)

    @cached_property
    def scenario_value(self) -> Scenario | None:
        """The recorded scenario, read through ``protocol.scenario_load`` (None: no scenario recorded)."""
        found = self._scenario_source()
        if found is None:
            return None
        f, text = found
        try:
            return parse_scenario(scenario_data_from_text(text, f"{f.path} scenario metadata"))
        except ScenarioError as exc:
            raise LogUserError(f"{f.path}: recorded scenario does not load: {exc}") from None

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
    if folder.is_file() and folder.name.endswith((".mcap", ".mcap" + PARTIAL_SUFFIX)):
        raise LogUserError(
            f"{folder} is one file of a run: give its run directory {folder.parent} (every file of a run is read together)"
        )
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
