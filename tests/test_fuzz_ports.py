"""The bounded fuzzer (:mod:`lawn_swipt.fuzz`) at every port of a signed lockstep run.

A clean run and a fuzzed run share seed, scenario and key. During the fuzzed one, at slots 10
and 20, the GCS's port and each vehicle's get every kind of hostile datagram: random bytes (0
to 65,507 B), bit-flipped, truncated and stripped copies of frames captured in the clean run,
the clean run's frames replayed verbatim (the right key), unsigned frames of every message
either end handles with NaN, inf, huge values and spoofed ids, frames signed with a wrong key
or stamped far in the past or the future, MAVLink 1 frames, and a burst from one source that
its rate limit cuts. The decision, truth and link channels must equal the clean run's record
for record, no estimate may be stale, nothing may come back to the attacker, and every datagram
sent must be counted: by the parser (by kind) or by the rate limit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from flight_records import commanded_records

from lawn_swipt.fuzz import GCS_APPLIED_MESSAGES, KINDS, PortFuzzer, PortRole
from lawn_swipt.fuzz_run import FlightResult, FuzzSchedule, compared_topics, fly
from lawn_swipt.launch import RunOptions
from logs.reader import open_run
from protocol.keys import UNSIGNED_ALLOWED_MESSAGES, generate_key, signing_config, write_key_file
from protocol.mavlink import GCS_COMPONENT_ID, GCS_SYSTEM_ID, MavCodec, SigningConfig, SlotCommand, load_dialect
from protocol.scenario_load import load_scenario

DURATION_S = 3.0
SEED = 7
#: per port and round (two rounds: slots 10 and 20). Each structured kind comes from a socket of
#: its own and sends at most 2 x 60 = 120 datagrams per port, below a source's 256-datagram
#: burst, so none of them is rate limited and each is counted exactly by its kind; the flood
#: (2 x 400 from one source) goes past the burst and is cut.
ROUND = {
    "random": 40,
    "bitflip": 40,
    "truncated": 40,
    "unsigned": 60,
    "stripped": 40,
    "wrong_key": 40,
    "replay": 40,
    "far_past": 30,
    "far_future": 30,
    "mavlink1": 30,
    "flood": 400,
}
IDS = [1, 2, 3]


def test_no_fuzzed_frame_is_accepted_by_a_signing_receiver_and_each_is_counted_by_its_kind() -> None:
    """In process: a vehicle's codec (``required``) after 200 genuine frames, then 100 of each kind."""
    key = bytes(range(32))
    cfg = signing_config(key, "required", link_id=1, dialect=load_dialect())
    rx = MavCodec(1, 1, signing=cfg)
    gcs = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, signing=SigningConfig(key, link_id=0, initial_timestamp_ticks=None))
    genuine = [gcs.encode_slot_command(SlotCommand(1, n, 0, 0.1, -0.1, 0.5, 0.5, 1e-3, 1024)) for n in range(200)]
    assert all(rx.parse_datagram(f).stats.frames == 1 for f in genuine)
    fuzzer = PortFuzzer(np.random.default_rng(1), key, PortRole.vehicle(1), genuine[:100])
    for kind in KINDS:
        before = rx.stats
        made = [fuzzer.make(kind) for _ in range(100)]
        accepted = [r for d in made for r in rx.parse_datagram(d.data).received]
        st = rx.stats
        # only the unsigned allow-list gets through the parser (and changes nothing: test_auth_loop)
        assert {r.name for r in accepted} <= UNSIGNED_ALLOWED_MESSAGES and not any(r.signed for r in accepted), kind
        allowed = sum(d.message in UNSIGNED_ALLOWED_MESSAGES for d in made)
        expect = {
            "unsigned": ("unsigned_rejected", 100 - allowed),
            "stripped": ("unsigned_rejected", 100 - allowed),
            "wrong_key": ("bad_signature", 100),
            "replay": ("replayed", 100),
            "far_past": ("replayed", 100),
            "far_future": ("future", 100),
        }
        if kind in expect:
            name, n = expect[kind]
            assert getattr(st, name) - getattr(before, name) == n, kind
        if kind == "truncated":  # each cut frame, and a 0xFD inside it may start another candidate
            assert st.truncated - before.truncated >= 100
        if kind == "mavlink1":  # not parsed at all (a 0xFD in a field may start a candidate, refused)
            assert not accepted and st.garbage_bytes - before.garbage_bytes >= 0.9 * sum(len(d.data) for d in made)
        if kind == "random":
            assert max(len(d.data) for d in made) <= 65_507


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, FlightResult]:
    root = tmp_path_factory.mktemp("fuzz")
    key_file = write_key_file(root / "run.key", generate_key())
    options = RunOptions(duration_s=DURATION_S, seed=SEED, key_file=str(key_file))
    scenario = load_scenario(None)
    clean = fly(scenario, root / "clean", options)
    schedule = FuzzSchedule(ROUND, first_slot=10, stop_before_end_slots=10, rounds_ahead=2)
    fuzzed = fly(scenario, root / "fuzzed", options, schedule, np.random.default_rng(16), captured_run=root / "clean")
    return {"clean": clean, "fuzzed": fuzzed}


def _last(log: Any, topic: str) -> dict[str, Any]:
    return [r.value for r in log.messages([topic])][-1]


def _tx_datagrams(log: Any, topics: list[str]) -> tuple[int, int]:
    """(datagrams logged as sent on ``topics``, of them the repeats of the end of run: a repeat may
    reach a peer that already stopped reading)."""
    total, ends = 0, 0
    for rec in log.messages(topics):
        total += 1
        ends += any(m.get_type() in ("LAWN_END_OF_RUN", "LAWN_END_OF_RUN_ACK") for m in rec.value)
    return total, max(0, ends - len(topics))


@pytest.mark.slow
def test_fuzzing_every_port_changes_no_decision_and_leaks_nothing(runs: dict[str, FlightResult]) -> None:
    clean, fuzzed = runs["clean"], runs["fuzzed"]
    assert set(clean.status.values()) == {0} and set(fuzzed.status.values()) == {0}, fuzzed.status
    assert fuzzed.campaign is not None and fuzzed.replies == 0  # not a byte back to the attacker
    a, b = open_run(clean.run_dir), open_run(fuzzed.run_dir)
    for topic in compared_topics(IDS):
        ra, rb = commanded_records(a, topic, DURATION_S), commanded_records(b, topic, DURATION_S)
        assert ra == rb and len(ra) >= DURATION_S / 0.1, topic
    for log in (a, b):
        station = _last(log, "/gcs/summary")
        assert station["stale_estimate_slots"] == {} and station["end_acknowledged"] == IDS
        assert all(not u["stale_estimate"] for r in log.messages(["/gcs/decision"]) for u in r.value["uas"])
    # the genuine traffic alone is never rate limited
    assert "rate_limited" not in _last(a, "/gcs/summary")["rejected"]
    assert all("rate_limited" not in _last(a, f"/uas{k}/counters")["rejected"] for k in IDS)


def _sum(sent: dict[str, dict[str, int]], kind: str, names: Any = None, exclude: Any = ()) -> int:
    return sum(v for m, v in sent.get(kind, {}).items() if (names is None or m in names) and m not in exclude)


@pytest.mark.slow
@pytest.mark.parametrize("port", ["gcs", *(f"uas{k}" for k in IDS)])
def test_every_datagram_sent_is_counted_by_kind(runs: dict[str, FlightResult], port: str) -> None:
    fuzzed = runs["fuzzed"]
    campaign = fuzzed.campaign
    assert campaign is not None
    sent = campaign.sent[port]
    assert set(sent) == set(KINDS)
    log = open_run(fuzzed.run_dir)
    if port == "gcs":
        c = _last(log, "/gcs/summary")
        genuine, repeats = _tx_datagrams(log, [f"/uas{k}/mavlink/tx/gcs" for k in IDS])
        applied: Any = GCS_APPLIED_MESSAGES  # the others are CRC-checked and ignored, not verified
    else:
        c = _last(log, f"/{port}/counters")
        genuine, repeats = _tx_datagrams(log, [f"/gcs/mavlink/tx/{port}"])
        applied = None
    p, rejected = c["parser"], c["rejected"]
    assert c["kernel_dropped"] == 0  # every datagram reached the process
    # every datagram: parsed (and counted by the parser) or cut by its source's rate limit
    counted = p["datagrams"] + rejected.get("rate_limited", 0)
    fuzz = campaign.total(port)
    assert genuine - repeats <= counted - fuzz <= genuine, (counted, fuzz, genuine)
    assert rejected["rate_limited"] > 0  # the flood went past its source's burst
    # each structured kind exactly by its counter (none of them rate limited: see ROUND)
    allowed = UNSIGNED_ALLOWED_MESSAGES if applied is None else UNSIGNED_ALLOWED_MESSAGES & set(applied)
    assert p["unsigned_rejected"] == _sum(sent, "unsigned", applied, allowed) + _sum(sent, "stripped", applied, allowed)
    # the allow-list, unsigned: a vehicle counts a HEARTBEAT from elsewhere than its GCS as a heard peer
    not_applied = rejected.get("unsigned_not_applied", 0) + c.get("peer_heartbeats", 0)
    assert not_applied == _sum(sent, "unsigned", allowed) + _sum(sent, "stripped", allowed)
    assert p["replayed"] == _sum(sent, "replay", applied) + _sum(sent, "far_past")
    assert p["future"] == _sum(sent, "far_future")
    # a wrong key, and bit flips that hit a signature (or its timestamp or link id)
    assert _sum(sent, "wrong_key") <= p["bad_signature"] <= _sum(sent, "wrong_key") + _sum(sent, "bitflip")
    assert p["truncated"] >= _sum(sent, "truncated") > 0 and p["garbage_bytes"] > 0  # MAVLink 1 among them
    assert p["signed_frames"] == p["frames"] - not_applied
    # rejected datagrams are logged truncated, within their sources' budgets, then only counted
    assert c["unlogged_rejected_datagrams"] > 0
