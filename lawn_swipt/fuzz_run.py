"""Fly a lockstep SITL run while :mod:`lawn_swipt.fuzz` hits every port, and compare it with a clean one.

:func:`fly` launches a run (:class:`~lawn_swipt.launch.SitlRun`) and, at each progress report of
the GCS (every 10 slots), sends the round :class:`FuzzSchedule` asks for at the GCS's port and
every vehicle's, paced at ``rate_per_port_s`` so the receive queues (4 MiB) never overflow: the
processes drain their sockets every slot, and the test asserts the kernel dropped nothing.
:func:`changed_records` counts the records of the decision, truth and link channels that differ
between two runs (lockstep with the same seed: a clean run and a fuzzed one must agree exactly).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lawn_swipt.fuzz import FuzzCampaign, FuzzDatagram, PortRole, captured_frames
from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run
from protocol.keys import read_key_file
from protocol.scenario import Scenario

__all__ = ["FlightResult", "FuzzSchedule", "changed_records", "compared_topics", "fly"]


@dataclass(frozen=True)
class FuzzSchedule:
    """Which rounds to send: ``counts`` (datagrams per kind and port) at each progress report
    from slot ``first_slot`` on, until ``stop_before_end_slots`` before the run's last slot or
    until ``per_port`` datagrams went to each port (None: no such cap)."""

    counts: Mapping[str, int]
    first_slot: int = 10
    stop_before_end_slots: int = 10
    per_port: int | None = None
    rate_per_port_s: float = 20_000.0
    chunk: int = 50
    #: rounds made before the run starts (the rest are made after each is sent)
    rounds_ahead: int = 1


@dataclass
class FlightResult:
    """What a (fuzzed) flight did: each process's exit status and what the fuzzer sent (or None)."""

    run_dir: Path
    status: dict[str, int | None]
    campaign: FuzzCampaign | None
    replies: int = 0
    sent_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def _send_paced(campaign: FuzzCampaign, batch: list[tuple[str, FuzzDatagram]], schedule: FuzzSchedule) -> int:
    """A prepared round, in chunks, at most ``rate_per_port_s`` datagrams a second per port."""
    ports = max(1, len(campaign.fuzzers))
    start = time.monotonic()
    sent = 0
    for i in range(0, len(batch), schedule.chunk * ports):
        sent += campaign.send_prepared(batch[i : i + schedule.chunk * ports])
        ahead_s = sent / ports / schedule.rate_per_port_s - (time.monotonic() - start)
        if ahead_s > 0:
            time.sleep(ahead_s)
    return sent


def _round_counts(campaign: FuzzCampaign, schedule: FuzzSchedule, queued: int = 0) -> dict[str, int]:
    """The next round's counts: the schedule's, cut to what ``per_port`` still allows after what
    was sent and ``queued`` rounds made but not sent yet (empty: done)."""
    counts = {k: int(v) for k, v in schedule.counts.items() if v > 0}
    if schedule.per_port is None:
        return counts
    per_round = sum(counts.values())
    left = schedule.per_port - min(campaign.total(p) for p in campaign.fuzzers) - queued * per_round
    if left <= 0:
        return {}
    scale = min(1.0, left / max(1, sum(counts.values())))
    return counts if scale >= 1.0 else {k: max(1, int(math.ceil(v * scale))) for k, v in counts.items()}


def fly(
    scenario: Scenario,
    run_dir: Path,
    options: RunOptions,
    schedule: FuzzSchedule | None = None,
    rng: np.random.Generator | None = None,
    captured_run: Path | None = None,
    timeout_s: float = 600.0,
    on_progress: Callable[[int, int], None] | None = None,
) -> FlightResult:
    """Fly one run; with ``schedule`` (and ``rng``), fuzz every port during it. Replays, bit flips
    and cuts use the frames each port received in ``captured_run`` (same key: ``options.key_file``)."""
    campaign: FuzzCampaign | None = None
    sent_s = [0.0]
    ready: list[list[tuple[str, FuzzDatagram]]] = []
    if schedule is not None:  # everything made before the run: in lockstep it flies while we work
        if rng is None:
            raise ValueError("a fuzzed flight needs its numpy Generator")
        if options.key_file is None:
            raise ValueError("a fuzzed flight needs the run's key file (options.key_file)")
        ids = sorted(u.id for u in scenario.uas)
        roles = {"gcs": PortRole.gcs(ids), **{f"uas{k}": PortRole.vehicle(k) for k in ids}}
        captured = {p: captured_frames(captured_run, r) for p, r in roles.items()} if captured_run else {}
        campaign = FuzzCampaign(rng, read_key_file(Path(options.key_file)), roles, captured)
        ready = [campaign.prepare(_round_counts(campaign, schedule, i)) for i in range(schedule.rounds_ahead)]
    with SitlRun(scenario, run_dir, options) as run:
        if campaign is not None:
            assert run.gcs_address is not None  # set by the start
            campaign.attach({"gcs": run.gcs_address, **{f"uas{k}": a for k, a in run.vehicle_addresses.items()}})

        maker: list[threading.Thread] = []

        def make_next() -> None:
            assert campaign is not None and schedule is not None
            ready.append(campaign.prepare(_round_counts(campaign, schedule, len(ready))))

        def progress(n: int, total: int) -> None:
            if on_progress is not None:
                on_progress(n, total)
            if campaign is None or schedule is None or (maker and maker[0].is_alive()):
                return  # the next round is still being made (beside the run): this report passes
            if not ready or not ready[0] or n < schedule.first_slot or n > total - schedule.stop_before_end_slots:
                return
            t0 = time.monotonic()
            _send_paced(campaign, ready.pop(0), schedule)
            sent_s[0] += time.monotonic() - t0
            if not ready and n + 10 <= total - schedule.stop_before_end_slots:  # another round will be due
                maker[:] = [threading.Thread(target=make_next, name="fuzz-round", daemon=True)]
                maker[0].start()

        try:
            code = run.wait(progress, timeout_s=timeout_s)
        finally:
            for thread in maker:
                thread.join()
            replies = campaign.replies() if campaign is not None else 0
            if campaign is not None:
                campaign.close()
    status: dict[str, int | None] = {"gcs": code, **{f"uas{k}": p.returncode for k, p in run.vehicles.items()}}
    return FlightResult(run_dir, status, campaign, replies, sent_s[0])


def compared_topics(uas_ids: list[int]) -> list[str]:
    """The channels a flight is compared on: the GCS's decisions, each UAS's truth and link draws."""
    return ["/gcs/decision", *(f"/uas{k}/{c}" for k in uas_ids for c in ("truth", "link"))]


def changed_records(clean_dir: Path, fuzzed_dir: Path, uas_ids: list[int], n_slots: int) -> dict[str, int]:
    """Per compared topic, how many records of the commanded slots (< ``n_slots``) differ between
    the runs (a missing or extra record counts as one)."""
    a, b = open_run(clean_dir), open_run(fuzzed_dir)
    out: dict[str, int] = {}
    for topic in compared_topics(uas_ids):
        ra = [(r.log_time_ns, r.value) for r in a.messages([topic]) if r.value.get("slot", 0) < n_slots]
        rb = [(r.log_time_ns, r.value) for r in b.messages([topic]) if r.value.get("slot", 0) < n_slots]
        out[topic] = sum(x != y for x, y in zip(ra, rb, strict=False)) + abs(len(ra) - len(rb))
    return out
