"""Fuzz every UDP port of a signed lockstep run with >= 10^5 datagrams each and compare it with a clean run.

    python scripts/fuzz_ports.py --out DIR [--seed 7] [--per-port 100000] [--duration 60]

Flies a clean run of the default scenario (``DIR/clean``), then the same seed and key again
(``DIR/fuzzed``) while :mod:`lawn_swipt.fuzz` sends ``--per-port`` datagrams at the GCS's port
and at each vehicle's (every kind, from one socket per kind, paced at ``--rate`` a second per
port; frames for replays, bit flips and cuts captured from the clean run). Prints what was sent
by kind, what each process dropped by kind (its parser, its own checks, its rate limit, the
kernel), what came back to the attacker and how many decision, truth and link records differ
from the clean run (must be 0). Exit 0 when nothing changed and every process ended cleanly.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from lawn_swipt.fuzz_run import FuzzSchedule, changed_records, fly
from lawn_swipt.launch import RunOptions
from logs.reader import open_run
from protocol.keys import generate_key, write_key_file
from protocol.scenario_load import load_scenario

#: the share of each kind in a round (the flood, cheap to make and to refuse, is most of it)
MIX = {
    "flood": 0.70,
    "random": 0.08,
    "bitflip": 0.03,
    "truncated": 0.03,
    "unsigned": 0.04,
    "stripped": 0.02,
    "wrong_key": 0.02,
    "replay": 0.02,
    "far_past": 0.02,
    "far_future": 0.02,
    "mavlink1": 0.02,
}
_PARSER_DROPS = ("truncated", "bad_header", "bad_crc", "unknown_id", "oversized", "malformed", "unsigned_rejected",
                 "bad_signature", "replayed", "future", "wrong_link", "streams_full", "ignored")  # fmt: skip


def _dropped(counters: dict[str, Any]) -> dict[str, int]:
    out = {k: int(counters["parser"][k]) for k in _PARSER_DROPS if counters["parser"].get(k)}
    out.update({k: int(v) for k, v in counters.get("rejected", {}).items() if v})
    for k in ("kernel_dropped", "unlogged_rejected_datagrams", "out_of_range_commands", "stale_commands",
              "foreign_commands", "rejected_setpoints"):  # fmt: skip
        if counters.get(k):
            out[k] = int(counters[k])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path, help="directory for the key and both runs (must not exist)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--fuzz-seed", type=int, default=16, help="seed of the fuzzer's numpy Generator")
    p.add_argument("--per-port", type=int, default=100_000)
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds of each run")
    p.add_argument("--rate", type=float, default=5_000.0, help="datagrams a second per port, at most")
    args = p.parse_args(argv)
    if args.out.exists():
        print(f"{args.out}: exists; give a new directory", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True)
    key_file = write_key_file(args.out / "run.key", generate_key())
    options = RunOptions(duration_s=args.duration, seed=args.seed, key_file=str(key_file))
    scenario = load_scenario(None)
    n_slots = int(round(args.duration / scenario.control.dt_s))
    first, stop = 10, 20
    rounds = max(1, (n_slots - stop - first) // 10 + 1)
    # a round is skipped while the next one is still being made (beside a fast lockstep run):
    # size them for 60% of the reports; the rest of the last one is cut at --per-port
    per_round = -(-args.per_port // max(1, int(rounds * 0.6)))
    counts = {k: max(1, int(round(v * per_round))) for k, v in MIX.items()}
    t0 = time.monotonic()
    clean = fly(scenario, args.out / "clean", options)
    t1 = time.monotonic()
    schedule = FuzzSchedule(counts, first, stop, per_port=args.per_port, rate_per_port_s=args.rate)
    rng = np.random.default_rng(args.fuzz_seed)
    fuzzed = fly(scenario, args.out / "fuzzed", options, schedule, rng, captured_run=args.out / "clean")
    t2 = time.monotonic()
    campaign = fuzzed.campaign
    assert campaign is not None
    ids = sorted(u.id for u in scenario.uas)
    log = open_run(args.out / "fuzzed")
    print(f"fuzz_ports: seed {args.seed}, {args.duration:g} s lockstep, fuzz seed {args.fuzz_seed}; "
          f"clean run {t1 - t0:.0f} s, fuzzed run {t2 - t1:.0f} s wall (sending {fuzzed.sent_s:.0f} s)")  # fmt: skip
    for port in ["gcs", *(f"uas{k}" for k in ids)]:
        topic = "/gcs/summary" if port == "gcs" else f"/{port}/counters"
        counters = [r.value for r in log.messages([topic])][-1]
        sent = {k: sum(v.values()) for k, v in sorted(campaign.sent[port].items())}
        parsed, limited = counters["parser"]["datagrams"], counters["rejected"].get("rate_limited", 0)
        peers = [f"/uas{k}/mavlink/tx/gcs" for k in ids] if port == "gcs" else [f"/gcs/mavlink/tx/{port}"]
        genuine = sum(1 for _ in log.messages(peers))
        print(f"{port}: sent {campaign.total(port)} ({', '.join(f'{k} {v}' for k, v in sent.items())})")
        print(f"  received {parsed + limited} = {campaign.total(port)} fuzzed + {parsed + limited - campaign.total(port)}"
              f" genuine (its peers sent {genuine}): parsed {parsed}, rate-limited {limited}")  # fmt: skip
        print("  dropped by kind: " + ", ".join(f"{k} {v}" for k, v in sorted(_dropped(counters).items())))
    station = [r.value for r in log.messages(["/gcs/summary"])][-1]
    changed = changed_records(args.out / "clean", args.out / "fuzzed", ids, n_slots)
    print(f"replies to the attacker: {fuzzed.replies}; stale estimates: {station['stale_estimate_slots'] or 0}")
    print(f"exit status: {fuzzed.status}; clean {clean.status}")
    print(f"decisions changed: {changed['/gcs/decision']}; truth and link records changed: "
          f"{sum(v for k, v in changed.items() if k != '/gcs/decision')}")  # fmt: skip
    ok = (
        not any(changed.values())
        and fuzzed.replies == 0
        and set(fuzzed.status.values()) == {0}
        and min(campaign.total(p) for p in campaign.ports) >= args.per_port
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
