"""Replay a recorded run's MAVLink: the datagrams the vehicles sent, re-sent with their timing.

Which frames: every datagram on a vehicle's ``/uas<k>/mavlink/tx/gcs`` channel (what the
vehicle sent to the GCS: its telemetry streams, LAWN_LINK_REPORTs and replies), optionally
of one vehicle only, byte for byte as on the wire (datagram boundaries kept).

Timing: by SIMULATION time (``log_time``). A lockstep run advances as fast as the vehicles
answer, so its wall timing (``publish_time``) is compressed and uneven; sim time is the
flight's own clock, so at ``speed = 1`` the flight plays at real speed (10 slots a second at
dt = 0.1 s). Send instants are scheduled against one start instant (``t0 + (t - t_first) /
speed``), so late wake-ups never accumulate into drift. Datagrams of one slot share a log
time and go out back to back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from logs.errors import LogUserError
from logs.reader import RunLog
from logs.recorder import VEHICLE_TX_TOPIC

__all__ = ["ReplayFrame", "ReplayResult", "replay", "select_frames", "vehicle_tx_topics"]


@dataclass(frozen=True)
class ReplayFrame:
    """One recorded datagram: sim time, wall time at write, the vehicle, the bytes, its frame count."""

    log_time_ns: int
    publish_time_ns: int
    uas_id: int
    data: bytes
    frames: int


@dataclass(frozen=True)
class ReplayResult:
    """What a replay sent."""

    datagrams_sent: int
    frames_sent: int
    datagrams_total: int
    wall_time_s: float
    sim_span_s: float
    max_late_s: float  # worst lateness of a send against its scheduled instant
    interrupted: bool
    send_failures: int


def vehicle_tx_topics(run: RunLog) -> dict[int, str]:
    """UAS id -> the topic of what it sent to the GCS."""
    out = {}
    for topic in run.topics():
        m = VEHICLE_TX_TOPIC.match(topic)
        if m:
            out[int(m.group(1))] = topic
    return dict(sorted(out.items()))


def select_frames(
    run: RunLog, vehicle: int | None = None, start_s: float | None = None, end_s: float | None = None
) -> list[ReplayFrame]:
    """The vehicles' datagrams in time order, of one ``vehicle`` if given, with sim time in [start, end]."""
    topics = vehicle_tx_topics(run)
    if not topics:
        raise LogUserError(f"{run.run_dir}: no vehicle MAVLink channel (/uas<k>/mavlink/tx/gcs) in the log")
    if vehicle is not None:
        if vehicle not in topics:
            raise LogUserError(
                f"{run.run_dir}: no vehicle {vehicle} in the log (vehicles: {', '.join(map(str, topics))})"
            )
        topics = {vehicle: topics[vehicle]}
    if start_s is not None and end_s is not None and end_s < start_s:
        raise LogUserError(f"--end {end_s} is before --start {start_s}")
    lo = -math.inf if start_s is None else start_s * 1e9
    hi = math.inf if end_s is None else end_s * 1e9
    by_topic = {t: k for k, t in topics.items()}
    out = []
    for rec in run.messages(list(by_topic)):
        if lo <= rec.log_time_ns <= hi:
            n = len(rec.value) if isinstance(rec.value, list) else 0
            out.append(ReplayFrame(rec.log_time_ns, rec.publish_time_ns, by_topic[rec.topic], rec.data, n))
    return out


def replay(
    frames: Sequence[ReplayFrame],
    send: Callable[[bytes], object],
    speed: float = 1.0,
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    progress: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ReplayResult:
    """Send ``frames`` at their sim-time instants divided by ``speed`` (inf: as fast as possible).

    ``send`` returns False for a datagram the OS refused (counted). Ctrl-C (KeyboardInterrupt)
    or ``should_stop()`` ends the replay cleanly; the result says how far it got.
    """
    if not speed > 0:
        raise LogUserError(f"speed must be > 0 (inf for as fast as possible), got {speed}")
    sent = frames_sent = failures = 0
    max_late = 0.0
    interrupted = False
    t0 = clock()
    base = frames[0].log_time_ns if frames else 0
    try:
        for f in frames:
            target = t0 + (f.log_time_ns - base) * 1e-9 / speed if math.isfinite(speed) else t0
            while True:
                if should_stop is not None and should_stop():
                    raise KeyboardInterrupt
                wait = target - clock()
                if wait <= 0:
                    break
                sleep(min(wait, 0.05))
            max_late = max(max_late, clock() - target)
            if send(f.data) is False:
                failures += 1
            sent += 1
            frames_sent += f.frames
            if progress is not None:
                progress(sent)
    except KeyboardInterrupt:
        interrupted = True
    span = (frames[-1].log_time_ns - base) * 1e-9 if frames else 0.0
    return ReplayResult(sent, frames_sent, len(frames), clock() - t0, span, max_late, interrupted, failures)
