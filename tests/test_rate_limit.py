"""Per-source rate limits, the rejected-datagram log budget and the stale-estimate marks.

The limiter runs on the receiver's two clocks (wall seconds and its slot counter), given here
explicitly, so a genuine peer's worst traffic pattern can be replayed over thousands of slots
in microseconds; the sizes are the module's (``protocol/mavlink/ratelimit.py`` derives them).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from gcs_bs.station import Station, StationConfig
from logs.records import DecisionRecord
from logs.summary import RunSummary, format_summary
from protocol.mavlink import UdpTransport, side_channel_datagram_bytes
from protocol.mavlink.ratelimit import (
    BURST_DATAGRAMS,
    LOGGED_REJECT_BYTES,
    MAX_SOURCES,
    REJECT_LOG_BYTES_PER_SOURCE,
    RejectLogBudget,
    SourceRateLimiter,
    peer_rate_limit,
)
from protocol.scenario_load import load_scenario

GCS = ("127.0.0.1", 14550)
ATTACKER = ("127.0.0.1", 40000)


@pytest.mark.parametrize("dt_s", [0.1, 1e-3])
@pytest.mark.parametrize("slots_per_wall_s", [5.0, 2000.0])
def test_a_genuine_peers_worst_traffic_is_never_limited(dt_s: float, slots_per_wall_s: float) -> None:
    """Per slot the slot datagram and a HEARTBEAT, both of the largest size; per wall second two
    keepalives; five end-of-run repeats at the end; in between 1 s of failsafe hold (one
    datagram per dt of wall clock) with the slot clock stopped."""
    size = side_channel_datagram_bytes(16, 255)  # the largest a GCS sends
    limiter = SourceRateLimiter(peer_rate_limit(dt_s, size))
    wall, refused = 0.0, 0
    for slot in range(5000):
        wall += 1.0 / slots_per_wall_s
        refused += not limiter.allow(GCS, size, wall, slot)
        refused += not limiter.allow(GCS, size, wall, slot)
        if int(wall * 2) != int((wall - 1.0 / slots_per_wall_s) * 2):  # a keepalive every 0.5 s
            refused += not limiter.allow(GCS, 60, wall, slot)
        if slot == 2500:  # hold: the slot clock stops, one datagram per dt of wall clock
            for _ in range(int(1.0 / dt_s)):
                wall += dt_s
                refused += not limiter.allow(GCS, size, wall, slot)
    for _ in range(5):
        refused += not limiter.allow(GCS, 60, wall, 5000)
    assert refused == 0 and limiter.limited_datagrams == 0


def test_a_flood_from_one_source_is_cut_at_its_burst_and_spends_no_one_elses() -> None:
    limiter = SourceRateLimiter(peer_rate_limit(0.1, 0))
    admitted = sum(limiter.allow(ATTACKER, 20, 1.0, 7) for _ in range(10_000))
    assert admitted == BURST_DATAGRAMS and limiter.limited_datagrams == 10_000 - BURST_DATAGRAMS
    assert limiter.allow(GCS, 20, 1.0, 7)  # another source: its own bucket
    # one slot later the flooder has 16 datagrams more (and 8 x (12 + 10) per wall second)
    assert sum(limiter.allow(ATTACKER, 20, 1.0, 8) for _ in range(100)) == 16
    assert sum(limiter.allow(ATTACKER, 20, 1.5, 8) for _ in range(200)) == 88
    assert limiter.limited_sources == {ATTACKER}


def test_full_size_datagrams_are_limited_by_bytes() -> None:
    limit = peer_rate_limit(0.1, 0)  # a vehicle: 4 KiB datagrams at most
    limiter = SourceRateLimiter(limit)
    admitted = sum(limiter.allow(ATTACKER, 65_507, 1.0, 0) for _ in range(100))
    assert admitted == int(limit.burst_bytes // 65_507) == 16


def test_the_source_table_is_bounded() -> None:
    limiter = SourceRateLimiter(peer_rate_limit(0.1, 0), max_sources=8)
    for port in range(100):  # each spends its whole burst: none can be forgotten
        for _ in range(BURST_DATAGRAMS):
            limiter.allow(("127.0.0.1", 1000 + port), 1, 0.0, 0)
    assert len(limiter._buckets) <= 9  # 8 of their own, the newcomers share one
    assert limiter.limited_datagrams >= (100 - 9) * BURST_DATAGRAMS
    assert MAX_SOURCES >= 1024


def test_rejected_datagrams_are_logged_truncated_within_a_per_source_budget() -> None:
    budget = RejectLogBudget()
    big = bytes(65_507)
    logged = [budget.admit(ATTACKER, big) for _ in range(100)]
    kept = [x for x in logged if x is not None]
    assert all(len(x) == LOGGED_REJECT_BYTES for x in kept)
    assert len(kept) * LOGGED_REJECT_BYTES <= REJECT_LOG_BYTES_PER_SOURCE
    assert budget.logged == len(kept) > 0 and budget.unlogged == 100 - len(kept)
    assert budget.admit(GCS, b"\x00" * 10) == b"\x00" * 10  # another source's budget is untouched
    # even empty datagrams spend it (a record each): what is left of it takes at most two more
    assert sum(budget.admit(ATTACKER, b"") is not None for _ in range(1000)) <= 2


@pytest.fixture
def station() -> Iterator[Station]:
    transport = UdpTransport()
    try:
        yield Station(StationConfig(load_scenario(), 7, controller_worker=False), transport)
    finally:
        transport.close()


def test_a_decision_on_an_estimate_no_report_refreshed_is_marked_and_counted(station: Station) -> None:
    from protocol.mavlink import LinkReport

    tracks = station.fleet.tracks

    def report(k: int, slot: int) -> None:  # slot's link report and position, as a vehicle sends them
        tracks[k].reports[slot] = LinkReport(slot, 0, slot, True, 0.5, 1e-3, 1e-6, 1e-5, 4e4, 0.5)
        tracks[k].positions += 1

    assert station._stale_estimates(0, [1, 2, 3]) == frozenset()  # the first decision: the initial estimates
    report(1, 0)
    report(3, 0)
    tracks[2].positions += 1  # a position, but not the report of slot 0 (the wait timed out)
    assert station._stale_estimates(1, [1, 2, 3]) == {2}
    report(1, 1)
    tracks[3].reports[1] = tracks[3].reports[0]  # a report without a new position
    assert station._stale_estimates(2, [1, 3]) == {3}
    assert station.summary_record().stale_estimate_slots == {2: 1, 3: 1}


def test_the_stale_mark_is_in_the_decision_record_and_the_summary() -> None:
    from logs.records_gcs import BeamformingRecord, EstimateRecord, UasDecisionRecord

    est = EstimateRecord(1.0, 2.0, 0.0, 3.0)
    uas = tuple(
        UasDecisionRecord(k, est, (0.0, 0.0), 0.5, 1.0, 1.0, 0.5, 0.5, 1e-3, 1e-6, 1e-6, 1.0, 0.0, "ok", True, True, "")
        for k in (1, 2)
    )
    bf = BeamformingRecord("ok", 1.0, 1.0, 1, (), (), 0, False, (), (), (), ())
    rec = DecisionRecord(0, 0.0, "correct", 0.5, 1.0, 488, "exact", "mpc", uas, bf, 1.0, "ok")
    marked = rec.with_stale_estimates(frozenset({2}))
    assert [u.stale_estimate for u in marked.uas] == [False, True]
    back = DecisionRecord.from_record(marked.to_record())
    assert back == marked and back.uas[1].to_record()["stale_estimate"] is True
    old = marked.to_record()
    for u in old["uas"]:
        del u["stale_estimate"]  # a log from before the field
    assert not any(u.stale_estimate for u in DecisionRecord.from_record(old).uas)
    text = format_summary(RunSummary("r", True, "duration reached", 30, (), {"p50": 0, "p90": 0, "p99": 0, "max": 0},
                                     stale_estimates={2: 4}))  # fmt: skip
    assert "GCS decided on stale estimates (no fresh position report): UAS 2 4 slots" in text
