"""Per-process MCAP recording of a run: raw MAVLink, JSON channels, scenario metadata.

One run directory per run, one file per process (``gcs.mcap``, ``uas1.mcap``, ...).

Time: every message's ``log_time`` is a Unix time in ns: the log's epoch plus SIMULATION
time since the run's t = 0 (slot n starts at n * dt). The epoch is fixed,
:data:`DEFAULT_LOG_EPOCH_UTC` (2026-01-01T00:00:00Z) unless a caller gives another, and is
recorded in the ``run`` metadata (``log_time_epoch_ns``), so tools such as Foxglove show a
real date (not 1970) and runs of the same seed still have identical log times; readers
subtract it (:func:`log_epoch_ns`) and hand out simulation time, as they did when log_time
was sim time itself (files without the key: epoch 0). ``publish_time`` is the wall clock
(Unix ns) at write. Sim time is common to all processes and identical between runs of the
same seed, so the channels' content and their log times are deterministic and a replay paces
frames by sim time (or by ``publish_time`` to reproduce the original wall timing). Record
content never contains wall-clock readings (solver timings go to the separate timing channel);
the typed records keep their simulated time as a field too (``t_s``, ``slot``).

Channels (topics carry the process name so a merged run has unique topics):

* ``/<process>/mavlink/<tx|rx>/<peer>``: raw bytes of every datagram sent or received, exactly
  as on the wire (one or more MAVLink 2 frames), message encoding ``mavlink2``, no schema;
  channel metadata names the dialect, its XML hash and cache key, pymavlink's version,
  the direction, the process and the peer, so a reader decodes with pymavlink.
* ``/<process>/<kind>`` (``/gcs/decision``, ``/uas1/truth``, ...): the typed records of
  :mod:`logs.records`, JSON with the JSON Schema derived from each record kind (checked at
  write, :meth:`McapLog.write_record`); ``write_json`` for anything else. The ``run``
  metadata names the records version (``records_version``).

Crash safety: the file is written as ``<process>.mcap.partial`` with small chunks (64 KiB)
and the open chunk is written out and the stream flushed at least every ``flush_interval_s``
of wall time (on each write, and whenever the loop calls :meth:`McapLog.maybe_flush`); a
killed process therefore leaves a stream-readable file missing at most the last interval.
:meth:`McapLog.close` writes the summary and renames the file to ``<process>.mcap``.

Integrity: chunks carry their CRC, a finished file its data-section and summary CRCs, and the
``scenario`` metadata the sha256 of its YAML (``yaml_sha256``), which the reader checks.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import os
import re
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
import orjson
import yaml
from mcap.writer import CompressionType, IndexType, Writer

from logs.errors import LogError, LogUserError
from logs.records import RECORDS_VERSION, RECORDS_VERSION_KEY, JsonRecord
from logs.schemas import GENERIC_SCHEMA, RecordChecker, schema_of
from protocol.mavlink import DIALECT_NAME, DialectInfo, dialect_info
from protocol.scenario import Scenario
from protocol.scenario_load import dump_scenario

__all__ = [
    "DEFAULT_LOG_EPOCH_NS",
    "DEFAULT_LOG_EPOCH_UTC",
    "GCS_TX_TOPIC",
    "LOG_EPOCH_KEY",
    "MAVLINK_ENCODING",
    "PARTIAL_SUFFIX",
    "PROFILE",
    "SCENARIO_SHA256_KEY",
    "VEHICLE_TX_TOPIC",
    "Direction",
    "McapLog",
    "create_run_dir",
    "log_epoch_ns",
    "sim_time_ns",
    "to_jsonable",
]

MAVLINK_ENCODING = "mavlink2"
PROFILE = "lawn-swipt"
PARTIAL_SUFFIX = ".partial"
#: Key of the sha256 (hex) of the ``scenario`` metadata's UTF-8 ``yaml`` text: metadata records
#: lie outside MCAP's chunk CRCs, and a one-bit change (110.0 -> 111.0) still parses.
SCENARIO_SHA256_KEY = "yaml_sha256"
Direction = Literal["tx", "rx"]
#: The log_time of simulation time 0 (a fixed date, so the same seed gives the same log times)
DEFAULT_LOG_EPOCH_UTC = "2026-01-01T00:00:00Z"
DEFAULT_LOG_EPOCH_NS = 1_767_225_600 * 1_000_000_000
#: Key, in the ``run`` metadata, of the epoch (Unix ns) that every log_time of the file is offset by
LOG_EPOCH_KEY = "log_time_epoch_ns"


def log_epoch_ns(run_metadata: Mapping[str, str]) -> int:
    """The epoch of a file's log times from its ``run`` metadata (0 for files from before it was recorded)."""
    text = str(run_metadata.get(LOG_EPOCH_KEY, "0"))
    if not text.isdigit():
        raise LogUserError(f"run metadata {LOG_EPOCH_KEY} must be a non-negative integer, got {text[:40]!r}")
    return int(text)


_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
#: The raw-MAVLink topics of what vehicle ``uas<k>`` sent to the GCS, and the GCS to it
#: (``/<process>/mavlink/<direction>/<peer>``, with the peer labels the processes use).
VEHICLE_TX_TOPIC = re.compile(r"^/uas(\d+)/mavlink/tx/gcs$")
GCS_TX_TOPIC = re.compile(r"^/gcs/mavlink/tx/uas(\d+)$")


def sim_time_ns(t_s: float) -> int:
    """Simulation time in seconds -> integer ns (the log_time of every message)."""
    return int(round(t_s * 1e9))


def create_run_dir(root: str | Path, label: str, when: datetime | None = None) -> Path:
    """Make a new, unique ``root/<label>-<UTC time>[-n]`` directory and return it."""
    if not _NAME.match(label):
        raise LogUserError(f"run label {label!r}: use letters, digits, '.', '_' or '-'")
    stamp = (when or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root)
    base.mkdir(parents=True, exist_ok=True)
    for n in range(1000):
        candidate = base / (f"{label}-{stamp}" + (f"-{n}" if n else ""))
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise LogUserError(f"cannot create a new run directory under {base}")


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data from records with numpy values and tuples; NaN and inf become null."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            raise LogError("complex arrays are not JSON: log real and imaginary parts (w_re, w_im)")
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, complex):
        raise LogError("complex values are not JSON: log real and imaginary parts")
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise LogError(f"cannot log a {type(obj).__name__} as JSON")


def _package_version() -> str:
    try:
        return importlib.metadata.version("lawn-swipt")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class McapLog:
    """The MCAP file of one process of a run. Use as a context manager, or call ``close``."""

    def __init__(
        self,
        run_dir: str | Path,
        process: str,
        *,
        scenario: Scenario | Mapping[str, Any] | None = None,
        dialect: DialectInfo | None = None,
        extra_metadata: Mapping[str, str] | None = None,
        chunk_size_bytes: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        wall_clock_ns: Callable[[], int] = time.time_ns,
        monotonic_s: Callable[[], float] = time.monotonic,
        log_epoch_ns: int = DEFAULT_LOG_EPOCH_NS,
    ) -> None:
        if not _NAME.match(process):
            raise LogError(f"process name {process!r}: use letters, digits, '.', '_' or '-'")
        self.process = process
        self.run_dir = Path(run_dir)
        self.final_path = self.run_dir / f"{process}.mcap"
        self.partial_path = self.run_dir / f"{process}.mcap{PARTIAL_SUFFIX}"
        if self.final_path.exists():
            raise LogUserError(f"{self.final_path} already exists: one file per process and run")
        self._dialect = dialect if dialect is not None else dialect_info()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        try:
            self._stream = open(self.partial_path, "xb")  # noqa: SIM115 - open for the writer's lifetime, closed by close()
        except FileExistsError:
            raise LogUserError(f"{self.partial_path} exists: another {process} is writing this run") from None
        self._wall = wall_clock_ns
        self._epoch_ns = int(log_epoch_ns)
        if self._epoch_ns < 0:
            raise LogError(f"log_epoch_ns must be >= 0, got {log_epoch_ns}")
        self._mono = monotonic_s
        self._flush_interval_s = float(flush_interval_s)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        # No per-chunk message indexes: the writer keeps every chunk's index in memory until
        # the summary is written, and with ~100 channels and a chunk closed at every flush
        # that grew a 20-vehicle GCS by ~3 MiB/min. Chunk indexes (time ranges) stay, so a
        # reader still seeks by time; within a chunk it scans, as our reader does anyway.
        # The data-section CRC (checked at DataEnd when a finished file is read) covers what the
        # chunk CRCs do not: the metadata and attachment records and the chunks' headers.
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size_bytes,
            compression=comp,
            index_types=IndexType.ALL & ~IndexType.MESSAGE,
            enable_data_crcs=True,
        )
        self._writer.start(profile=PROFILE, library=f"lawn-swipt {_package_version()}")
        self._schemas: dict[str, int] = {}
        self._check = RecordChecker()
        self._kind_schemas: dict[type, dict[str, Any]] = {}
        self._checked_topics: set[str] = set()
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._closed = False
        self.messages_written = 0
        self._writer.add_metadata("run", self._run_metadata(scenario, extra_metadata))
        if scenario is not None:
            self._writer.add_metadata("scenario", self._scenario_metadata(scenario))
        xml = Path(self._dialect.xml_path)
        if xml.is_file():
            self._writer.add_attachment(0, 0, xml.name, "application/xml", xml.read_bytes())
        self.flush()

    # ------------------------------------------------------------------ metadata

    def _run_metadata(self, scenario: Any, extra: Mapping[str, str] | None) -> dict[str, str]:
        meta = {
            "process": self.process,
            "log_time": f"{LOG_EPOCH_KEY} + simulation time since run start, ns (Unix time)",
            LOG_EPOCH_KEY: str(self._epoch_ns),
            "publish_time": "wall clock at write, Unix ns",
            "started_unix_ns": str(self._wall()),
            "dialect": self._dialect.name,
            "dialect_xml_sha256": self._dialect.xml_sha256,
            "dialect_cache_key": self._dialect.cache_key,
            "pymavlink_version": self._dialect.pymavlink_version,
            "lawn_swipt_version": _package_version(),
            RECORDS_VERSION_KEY: str(RECORDS_VERSION),
        }
        if isinstance(scenario, Scenario):
            meta["fbl_formula"] = scenario.link.fbl_formula
        elif isinstance(scenario, Mapping):
            meta["fbl_formula"] = str(scenario.get("link", {}).get("fbl_formula", "unknown"))
        for key, value in (extra or {}).items():
            meta[str(key)] = str(value)
        return meta

    @staticmethod
    def _scenario_metadata(scenario: Scenario | Mapping[str, Any]) -> dict[str, str]:
        if isinstance(scenario, Scenario):
            text = dump_scenario(scenario)
            name, seed = scenario.name, scenario.seed
        else:
            text = yaml.safe_dump(to_jsonable(dict(scenario)), sort_keys=False, default_flow_style=None)
            name, seed = str(scenario.get("name", "")), scenario.get("seed", "")
        digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
        return {"yaml": text, SCENARIO_SHA256_KEY: digest, "name": str(name), "seed": str(seed)}

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An extra MCAP metadata record (string keys and values)."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    # ------------------------------------------------------------------ channels

    def _schema_id(self, schema: Mapping[str, Any]) -> int:
        title = str(schema.get("title", "lawn_swipt.Generic"))
        if title not in self._schemas:
            data = json.dumps(schema, sort_keys=True).encode("utf-8")
            self._schemas[title] = self._writer.register_schema(title, "jsonschema", data)
        return self._schemas[title]

    def _channel(self, topic: str, encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._writer.register_channel(topic, encoding, schema_id, dict(metadata))
            self._channels[topic] = cid
            self._sequence[cid] = 0
        return cid

    def _add(self, cid: int, data: bytes, log_time_ns: int) -> None:
        self._check_open()
        if not isinstance(log_time_ns, (int, np.integer)) or log_time_ns < 0:
            raise LogError(f"log_time_ns must be a non-negative integer (sim time), got {log_time_ns!r}")
        seq = self._sequence[cid]
        self._sequence[cid] = (seq + 1) & 0xFFFFFFFF
        self._writer.add_message(cid, self._epoch_ns + int(log_time_ns), data, self._wall(), seq)
        self.messages_written += 1
        self.maybe_flush()

    # ------------------------------------------------------------------ writes

    def write_mavlink(self, direction: Direction, peer: str, data: bytes, log_time_ns: int) -> None:
        """Record one datagram (one or more MAVLink 2 frames) sent to or received from ``peer``."""
        if direction not in ("tx", "rx"):
            raise LogError(f"direction must be 'tx' or 'rx', got {direction!r}")
        if not _NAME.match(peer):
            raise LogError(f"peer name {peer!r}: use letters, digits, '.', '_' or '-'")
        topic = f"/{self.process}/mavlink/{direction}/{peer}"
        meta = {
            "dialect": DIALECT_NAME,
            "dialect_xml_sha256": self._dialect.xml_sha256,
            "dialect_cache_key": self._dialect.cache_key,
            "pymavlink_version": self._dialect.pymavlink_version,
            "mavlink_version": "2",
            "direction": direction,
            "process": self.process,
            "peer": peer,
        }
        cid = self._channel(topic, MAVLINK_ENCODING, 0, meta)
        self._add(cid, bytes(data), log_time_ns)

    def write_json(
        self,
        topic: str,
        record: Mapping[str, Any],
        log_time_ns: int,
        schema: Mapping[str, Any] | None = None,
        *,
        check_every: bool = True,
    ) -> None:
        """Record a JSON object on ``topic`` (checked against ``schema``; a generic object schema if None).

        ``check_every=False`` checks only the topic's first record: for records a fixed builder
        makes (the Foxglove channels, whose every message the tests validate with jsonschema),
        where the per-record check would cost more than the rest of the write."""
        schema = GENERIC_SCHEMA if schema is None else schema
        record = record if type(record) is dict else dict(record)
        text = None
        trusted = not check_every and topic in self._checked_topics
        if trusted or self._check.matches(record, schema):  # plain data: straight to the encoder
            try:
                text = orjson.dumps(record, option=orjson.OPT_SORT_KEYS)
            except orjson.JSONEncodeError:  # numpy values, or non-string keys, under keys the schema leaves open
                text = None
            if text is not None and b"null" in text:
                # orjson writes NaN/inf as null: let the full walk decide whether a null is allowed
                # here (a record's own None values take that path too; it gives the same bytes)
                text = None
        if text is None:  # the full walk: numpy and tuples converted, NaN/inf to null, then checked
            data = to_jsonable(record)
            self._check(data, schema)
            text = orjson.dumps(data, option=orjson.OPT_SORT_KEYS)
        self._checked_topics.add(topic)
        cid = self._channel(topic, "json", self._schema_id(schema), {"process": self.process})
        self._add(cid, text, log_time_ns)

    def write_record(self, record: JsonRecord, log_time_ns: int) -> None:
        """A typed record (:mod:`logs.records`) on ``/<process>/<its TOPIC>``, checked against the
        schema derived from its kind."""
        kind = type(record)
        schema = self._kind_schemas.get(kind)
        if schema is None:
            schema = self._kind_schemas[kind] = schema_of(kind)
        self.write_json(f"/{self.process}/{kind.TOPIC}", record.to_record(), log_time_ns, schema)

    # ------------------------------------------------------------------ lifecycle

    def maybe_flush(self) -> None:
        """Flush if ``flush_interval_s`` of wall time passed since the last flush; call it each loop."""
        if not self._closed and self._mono() - self._last_flush_s >= self._flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write out the open chunk and flush the file (a crash after this loses nothing before it)."""
        self._check_open()
        self._writer.flush()
        self._last_flush_s = self._mono()

    def close(self, status: str = "ok") -> Path:
        """Finish the file (summary, indexes) and rename it to ``<process>.mcap``; returns that path."""
        if self._closed:
            return self.final_path
        self._writer.add_metadata("end", {"status": status, "messages": str(self.messages_written)})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._closed = True
        os.replace(self.partial_path, self.final_path)
        return self.final_path

    def _check_open(self) -> None:
        if getattr(self, "_closed", False):
            raise LogError(f"log {self.final_path} is closed")

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close("ok" if exc_type is None else f"error: {exc_type.__name__}")
