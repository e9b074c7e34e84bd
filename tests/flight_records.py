"""Helpers shared by the integration tests that compare two flights record by record."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["FLUSH_INTERVAL_S", "commanded_records", "first_seen_ns", "lost_to_a_kill_s"]


def commanded_records(log: Any, topic: str, duration_s: float, dt_s: float = 0.1) -> list[tuple[int, Any]]:
    """(log time, record) of ``topic`` for the slots the GCS commanded in a ``duration_s`` run.

    After the GCS ends, the launcher takes a moment to stop the vehicles, which may fly a slot
    of failsafe hold meanwhile: those records are not part of the compared flight.
    """
    n = int(round(duration_s / dt_s))
    return [(r.log_time_ns, r.value) for r in log.messages([topic]) if r.value.get("slot", 0) < n]


#: the recorder's default: the open chunk is written out at least this often (wall clock)
FLUSH_INTERVAL_S = 0.5


def first_seen_ns(records: Any, kind: str, **match: int) -> dict[int, int]:
    """slot -> publish time (wall clock of the write) of the first MAVLink record holding a
    ``kind`` message of that slot whose fields equal ``match``."""
    out: dict[int, int] = {}
    for r in records:
        for m in r.value:
            if m.get_type() == kind and all(getattr(m, f) == v for f, v in match.items()):
                out.setdefault(int(m.slot), r.publish_time_ns)
    return out


def lost_to_a_kill_s(last_on_disk: int, seen_ns: dict[int, int]) -> float:
    """How long before its last flush a SIGKILLed process's peer had seen its last datagrams,
    minus one flush interval: <= 0 when the kill lost at most one flush interval of its log.

    The process logs slot n's records after sending slot n's datagram, and at the end of each
    poll flushes once ``FLUSH_INTERVAL_S`` passed since the last flush. ``seen_ns[n]`` is when
    the lockstep peer logged slot n's first datagram from it (logged on receipt by a GCS, right
    after it by a vehicle), up to the kill; c is its last slot. In lockstep:

    * slot ``last_on_disk + 1`` is not on disk, so it was written after the last flush F, and
      before the process sent slot ``last_on_disk + 2``: ``seen(last_on_disk + 2) > F``;
    * the process then sent slot c, so it completed the poll of slot c - 1, which began after
      the peer logged slot c - 2 (the peer answered it first): ``F >= seen(c - 2) - interval``.

    Both are orderings of logged instants, whatever the machine's load; 10 ms of slack covers
    the wall clock (publish times) against the monotonic one (flushes).
    """
    last = max(seen_ns)
    nxt = min((n for n in seen_ns if n >= last_on_disk + 2), default=last)  # any later slot bounds it too
    bound = max((n for n in seen_ns if n <= last - 2), default=nxt)  # and any earlier one
    if nxt >= bound:
        return -math.inf  # it lost at most the last few slots: nothing to check
    return (seen_ns[bound] - seen_ns[nxt]) * 1e-9 - FLUSH_INTERVAL_S - 0.01
