"""Export a run's MAVLink as a telemetry log (``.tlog``), the format MAVProxy and QGC write.

A tlog is a bare sequence of records ``[8-byte big-endian uint64 microseconds since the Unix
epoch][one raw MAVLink frame]``, read by pymavlink's ``mavutil.mavlink_connection(file)``,
``mavlogdump.py`` and MAVExplorer. Each recorded datagram is split into its frames (by the
MAVLink 1/2 header's length and signature flag) and every frame gets the datagram's time.

Timestamps: the run's start (the earliest ``started_unix_ns`` in the files' run metadata)
plus the SIMULATION time of the datagram, so the log plays at the flight's real speed (see
:mod:`logs.replay` for why not the compressed lockstep wall clock).

Which frames: what the vehicles sent to the GCS (``/uas<k>/mavlink/tx/gcs``) and, unless
``vehicles_only``, what the GCS sent (``/gcs/mavlink/tx/uas<k>``), i.e. both directions of
the link as a GCS-side tlog holds them. Our own messages (LAWN_*) decode with the
``lawn_swipt`` dialect; the standard ones with any dialect that includes common.xml.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from logs.errors import LogUserError
from logs.reader import RunLog
from logs.recorder import GCS_TX_TOPIC, VEHICLE_TX_TOPIC

__all__ = ["TlogResult", "read_tlog", "split_frames", "tlog_records", "write_tlog"]

_V2, _V1 = 0xFD, 0xFE
_STAMP = struct.Struct(">Q")


@dataclass(frozen=True)
class TlogResult:
    """What an export wrote."""

    path: Path
    frames: int
    bytes_written: int
    first_usec: int
    last_usec: int
    skipped_bytes: int  # bytes of datagrams that did not split into whole frames


def _frame_length(data: bytes, i: int) -> int:
    """Length of the frame starting at ``data[i]`` (0 if the header is not a MAVLink magic)."""
    magic = data[i]
    if magic == _V2 and i + 3 <= len(data):
        return 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
    if magic == _V1 and i + 2 <= len(data):
        return 8 + data[i + 1]
    return 0


def split_frames(data: bytes) -> tuple[list[bytes], int]:
    """The whole frames of a datagram, and how many bytes were left over (garbage or a cut frame)."""
    frames, i, skipped = [], 0, 0
    while i < len(data):
        n = _frame_length(data, i)
        if n == 0 or i + n > len(data):
            skipped += 1 if n == 0 else len(data) - i
            i += 1 if n == 0 else len(data) - i
            continue
        frames.append(bytes(data[i : i + n]))
        i += n
    return frames, skipped


def _run_start_ns(run: RunLog) -> int:
    starts = []
    for f in run.files:
        text = f.metadata.get("run", {}).get("started_unix_ns")
        if text and text.isdigit():
            starts.append(int(text))
    if starts:
        return min(starts)
    first = next(iter(run.messages()), None)
    return first.publish_time_ns - first.log_time_ns if first is not None else 0


def tlog_records(
    run: RunLog,
    vehicle: int | None = None,
    vehicles_only: bool = False,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Iterator[tuple[int, bytes, int]]:
    """(microseconds since the epoch, frame, skipped bytes) of the selected frames, in time order."""
    topics = []
    for topic in run.topics():
        m = VEHICLE_TX_TOPIC.match(topic) or (None if vehicles_only else GCS_TX_TOPIC.match(topic))
        if m and (vehicle is None or int(m.group(1)) == vehicle):
            topics.append(topic)
    if not topics:
        which = f"vehicle {vehicle}" if vehicle is not None else "any vehicle"
        raise LogUserError(f"{run.run_dir}: no MAVLink channel of {which} in the log")
    start_ns = _run_start_ns(run)
    lo = -math.inf if start_s is None else start_s * 1e9
    hi = math.inf if end_s is None else end_s * 1e9
    for rec in run.messages(topics):
        if not lo <= rec.log_time_ns <= hi:
            continue
        usec = (start_ns + rec.log_time_ns) // 1000
        frames, skipped = split_frames(rec.data)
        for i, frame in enumerate(frames):
            yield usec, frame, skipped if i == 0 else 0
        if not frames and skipped:
            yield usec, b"", skipped


def write_tlog(
    run: RunLog,
    path: str | Path,
    vehicle: int | None = None,
    vehicles_only: bool = False,
    start_s: float | None = None,
    end_s: float | None = None,
) -> TlogResult:
    """Write the selected frames of ``run`` to ``path`` as a tlog (written to a temporary name, then renamed)."""
    target = Path(path)
    if target.is_dir():
        raise LogUserError(f"{target} is a directory: give the .tlog file name")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".part")
    frames = written = skipped = 0
    first = last = 0
    try:
        with open(tmp, "wb") as out:
            for usec, frame, skip in tlog_records(run, vehicle, vehicles_only, start_s, end_s):
                skipped += skip
                if not frame:
                    continue
                out.write(_STAMP.pack(usec))
                out.write(frame)
                written += _STAMP.size + len(frame)
                first = usec if frames == 0 else first
                last = usec
                frames += 1
        tmp.replace(target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise LogUserError(f"cannot write {target}: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return TlogResult(target, frames, written, first, last, skipped)


def read_tlog(path: str | Path) -> list[tuple[int, bytes]]:
    """(microseconds, frame) of every record of a tlog; a LogUserError naming the offset of a bad record."""
    data = Path(path).read_bytes()
    out, i = [], 0
    while i < len(data):
        if i + _STAMP.size >= len(data):
            raise LogUserError(f"{path}: truncated record at byte {i}")
        (usec,) = _STAMP.unpack_from(data, i)
        n = _frame_length(data, i + _STAMP.size)
        if n == 0 or i + _STAMP.size + n > len(data):
            raise LogUserError(f"{path}: no whole MAVLink frame after the timestamp at byte {i}")
        out.append((usec, data[i + _STAMP.size : i + _STAMP.size + n]))
        i += _STAMP.size + n
    return out
