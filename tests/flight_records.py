"""Helpers shared by the integration tests that compare two flights record by record."""

from __future__ import annotations

from typing import Any

__all__ = ["commanded_records"]


def commanded_records(log: Any, topic: str, duration_s: float, dt_s: float = 0.1) -> list[tuple[int, Any]]:
    """(log time, record) of ``topic`` for the slots the GCS commanded in a ``duration_s`` run.

    After the GCS ends, the launcher takes a moment to stop the vehicles, which may fly a slot
    of failsafe hold meanwhile: those records are not part of the compared flight.
    """
    n = int(round(duration_s / dt_s))
    return [(r.log_time_ns, r.value) for r in log.messages([topic]) if r.value.get("slot", 0) < n]
