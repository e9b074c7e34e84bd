"""Hostile input: a flood of malformed datagrams at every UDP port of a signed SITL run.

During the flooded run each port (the GCS's and each vehicle's) receives 10,000 datagrams
of garbage: random bytes, random bytes full of MAVLink start bytes, truncated frames, frames
with bad CRCs, well-formed frames of unknown message ids, oversized datagrams, and signed
(authentic) frames with out-of-range values: NaN and infinite accelerations, alpha outside
[0, 1], blocklength 0, a target system not in the scenario, a slot from the past, NaN
setpoints, and telemetry from a system not in the scenario. Every process must stay alive
to the end (each vehicle acknowledges the GCS's end of run, lands and exits 0) and finish its log, every kind must be counted, and the flights must be identical to a clean
run with the same seed (lockstep: the outcome depends on nothing but the valid frames).
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flight_records import commanded_records
from waits import scaled_s

from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run
from logs.summary import summarise_run
from protocol.keys import read_key_file
from protocol.mavlink import MavCodec, SigningConfig, SlotCommand
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES
from protocol.scenario_load import load_scenario

pytestmark = pytest.mark.slow

PER_PORT = 10_000  # the flood's size per port, if the flight lasts that long
MIN_PER_PORT = 2_000  # what must land for the test to mean anything
DURATION_S = 45.0  # every UAS still flying (the first arrives at 52.7 s)
#: the flood stops this many slots before the flight ends, so all of it lands while every
#: process still reads (a lockstep flight can be shorter in wall time than the paced flood)
STOP_BEFORE_END_SLOTS = 40
#: rounds of garbage per port and slot: paced by the run's slots, not the wall clock, so however
#: slowly a loaded machine runs the processes, a burst of 10 slots' flood (~420 datagrams of
#: < 600 bytes a port, < 1 MB of kernel buffer) fits several times in the receive buffer
#: (4 MiB asked) that a process drains every slot: no genuine frame is lost, and the kernel's
#: drop count (asserted 0) proves it
ROUNDS_PER_SLOT = 3
#: source sockets the rounds rotate over: 3 rounds a slot of <= 14 datagrams a port, so each
#: source sends < 3 a slot (a burst of 10 slots' rounds: < 30 from each, below the 256 burst)
SOURCES = 16
_NAN, _INF = float("nan"), float("inf")


def _codecs(key: bytes) -> dict[str, MavCodec]:
    """The attacker's encoders: plain, and authentic ones (the run's key) on a stream of their own (link 9)."""
    return {
        "plain": MavCodec(255, 190),
        "signed": MavCodec(255, 190, signing=SigningConfig(key, link_id=9, initial_timestamp_ticks=None)),
        "stranger": MavCodec(42, 1, signing=SigningConfig(key, link_id=9, initial_timestamp_ticks=None)),
    }


def _garbage(
    rng: np.random.Generator, codecs: dict[str, MavCodec], target: int | None, slot: int
) -> list[tuple[str, bytes]]:
    """One round of every kind of bad datagram for a vehicle (``target``) or the GCS (None)."""
    plain = codecs["plain"]
    good = plain.encode(
        "HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    )
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = (9999).to_bytes(3, "little")  # not in the dialect
    spray = rng.integers(0, 256, int(rng.integers(20, 400)), dtype=np.uint8)
    spray[rng.integers(0, spray.size, spray.size // 8)] = 0xFD  # many frame candidates
    out = [
        ("random", rng.integers(0, 256, int(rng.integers(1, 600)), dtype=np.uint8).tobytes()),
        ("spray", spray.tobytes()),
        ("truncated", good[: int(rng.integers(1, len(good)))]),
        ("bad_crc", bytes(bad_crc)),
        ("unknown_id", bytes(unknown)),
        ("empty", b""),
    ]
    # authentic frames (the run's key, a stream of their own: link 9) with values never to apply
    signed, stranger = codecs["signed"], codecs["stranger"]
    if target is None:
        out.append(
            (
                "stranger",
                stranger.encode("LOCAL_POSITION_NED", time_boot_ms=0, x=_NAN, y=0.0, z=0.0, vx=_INF, vy=0.0, vz=0.0),
            )
        )
        return out

    def cmd(**kw: Any) -> bytes:
        base = dict(
            target_system=target,
            slot=slot,
            time_usec=0,
            u1_mps2=0.0,
            u2_mps2=0.0,
            alpha=0.5,
            rate_bits_per_use=0.5,
            target_eps=1e-3,
            blocklength=1024,
        )
        base.update(kw)
        return signed.encode_slot_command(SlotCommand(**base))

    out += [
        ("out_of_range", cmd(u1_mps2=_NAN)),
        ("out_of_range", cmd(u2_mps2=_INF)),
        ("out_of_range", cmd(alpha=1.5)),
        ("out_of_range", cmd(alpha=-0.1)),
        ("out_of_range", cmd(blocklength=0)),
        ("foreign", cmd(target_system=99)),
        ("stale", cmd(slot=0)),
        (
            "setpoint",
            signed.encode(
                "SET_POSITION_TARGET_LOCAL_NED",
                time_boot_ms=0,
                target_system=target,
                target_component=1,
                coordinate_frame=1,
                type_mask=0b110000111111 & ~(0b111 << 6),
                x=0,
                y=0,
                z=0,
                vx=0,
                vy=0,
                vz=0,
                afx=_NAN,
                afy=1.0,
                afz=0,
                yaw=0,
                yaw_rate=0,
            ),
        ),
    ]
    return out


def _flood(run: SitlRun, key: bytes, counts: dict[str, dict[str, int]], slot: list[int], done: threading.Event) -> None:
    rng = np.random.default_rng(2024)
    codecs = _codecs(key)
    ports: dict[str, tuple[str, int]] = {
        "gcs": run.gcs_address,
        **{f"uas{k}": a for k, a in run.vehicle_addresses.items()},
    }
    # from SOURCES sockets in turn: each source stays below its per-source rate limit (16
    # datagrams per slot plus 176 per wall second; protocol/mavlink/ratelimit.py), so every
    # datagram is parsed and counted by its kind (test_fuzz_ports covers the limit itself)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(SOURCES)]
    with contextlib.ExitStack() as stack:
        for sock in socks:
            stack.enter_context(sock)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        sock = socks[0]
        for name, addr in ports.items():  # a few datagrams of the largest size UDP carries
            for _ in range(5):
                sock.sendto(rng.integers(0, 256, MAX_DATAGRAM_BYTES, dtype=np.uint8).tobytes(), addr)
                counts[name]["oversized"] = counts[name].get("oversized", 0) + 1
        last_slot = int(DURATION_S / 0.1) - STOP_BEFORE_END_SLOTS
        rounds = 0
        while any(sum(c.values()) < PER_PORT for c in counts.values()) and slot[0] < last_slot:
            # the GCS reports its slot every 10 slots: the budget allows a burst of 10 slots' rounds
            if rounds >= ROUNDS_PER_SLOT * (slot[0] + 10):
                time.sleep(0.001)  # wait for the run: every process reads its socket each slot
                continue
            sock = socks[rounds % SOURCES]
            for name, addr in ports.items():
                target = None if name == "gcs" else int(name[3:])
                for kind, data in _garbage(rng, codecs, target, 10**6):  # a future slot: only the values are wrong
                    sock.sendto(data, addr)
                    counts[name][kind] = counts[name].get(kind, 0) + 1
            rounds += 1
    done.set()


def _fly(run_dir: Path, flood: bool) -> dict[str, Any]:
    counts: dict[str, dict[str, int]] = {}
    done = threading.Event()
    with SitlRun(load_scenario(None), run_dir, RunOptions(duration_s=DURATION_S, seed=3)) as run:
        counts.update({"gcs": {}, **{f"uas{k}": {} for k in run.vehicle_addresses}})
        slot = [0]
        key = read_key_file(run_dir / "signing.key")
        thread = threading.Thread(target=_flood, args=(run, key, counts, slot, done), daemon=True)

        def progress(n: int, total: int) -> None:
            slot[0] = n
            if flood and not thread.is_alive() and not done.is_set():
                thread.start()
            if flood and n == int(DURATION_S / 0.1) - STOP_BEFORE_END_SLOTS // 2:
                done.wait(scaled_s(60))  # the flood has stopped: what remains in flight lands before the end

        assert run.wait(progress, timeout_s=scaled_s(180)) == 0
    status = {f"uas{k}": p.returncode for k, p in run.vehicles.items()}  # each ended by itself, landed
    return {"counts": counts, "status": status, "done": done.is_set()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("flood")
    return {
        "clean": (root / "clean", _fly(root / "clean", False)),
        "flooded": (root / "flooded", _fly(root / "flooded", True)),
    }


def test_flood_leaves_every_process_alive_and_the_outcome_unchanged(runs: dict[str, Any]) -> None:
    clean_dir, _ = runs["clean"]
    flooded_dir, info = runs["flooded"]
    assert info["done"] and set(info["status"].values()) == {0}, info["status"]
    assert all(sum(c.values()) >= MIN_PER_PORT for c in info["counts"].values()), info["counts"]
    summary = summarise_run(flooded_dir)
    assert summary.finished and summary.end_reason == "duration reached"  # every file closed cleanly
    # every vehicle was alive at the end: it acknowledged the end of the run (and landed)
    assert [r.value for r in open_run(flooded_dir).messages(["/gcs/summary"])][-1]["end_acknowledged"] == [1, 2, 3]
    clean, flooded = open_run(clean_dir), open_run(flooded_dir)
    for topic in ["/gcs/decision", *(f"/uas{k}/{c}" for k in (1, 2, 3) for c in ("truth", "link"))]:
        a = commanded_records(clean, topic, DURATION_S)
        b = commanded_records(flooded, topic, DURATION_S)
        assert a == b and len(a) >= DURATION_S / 0.1, topic


def test_every_kind_of_bad_input_is_dropped_and_counted(runs: dict[str, Any]) -> None:
    flooded_dir, info = runs["flooded"]
    log = open_run(flooded_dir)
    summary = summarise_run(flooded_dir)
    for k in (1, 2, 3):
        sent = info["counts"][f"uas{k}"]
        c = [r.value for r in log.messages([f"/uas{k}/counters"])][-1]
        p = c["parser"]
        assert c["kernel_dropped"] == 0  # measured (SO_RXQ_OVFL): the paced flood cost no datagram
        assert "rate_limited" not in c["rejected"]  # spread over SOURCES, each below its limit
        assert p["datagrams"] >= sum(sent.values())
        # the largest datagrams UDP carries (65,507 bytes) arrive whole and are skipped as garbage
        # (the codec's oversized_datagrams counts only larger ones, which UDP cannot deliver)
        assert p["bytes"] >= sent["oversized"] * MAX_DATAGRAM_BYTES
        assert p["bad_crc"] >= sent["bad_crc"] and p["unknown_id"] >= sent["unknown_id"]
        assert p["truncated"] >= sent["truncated"] and p["garbage_bytes"] > 0
        # the authentic but out-of-range frames: each dropped by the vehicle's own checks
        assert c["out_of_range_commands"] == sent["out_of_range"]
        assert c["foreign_commands"] == sent["foreign"]
        assert c["stale_commands"] == sent["stale"]
        assert c["rejected_setpoints"] == sent["setpoint"]
        # garbage is counted, not recorded byte for byte (at most 200 rejected datagrams logged)
        assert c["unlogged_rejected_datagrams"] > 0
        dropped = next(u for u in summary.uas if u.uas_id == k).dropped
        assert dropped["out_of_range_commands"] == sent["out_of_range"] and dropped["stale_commands"] == sent["stale"]
    station = [r.value for r in log.messages(["/gcs/summary"])][-1]
    sent = info["counts"]["gcs"]
    assert station["kernel_dropped"] == 0
    assert "rate_limited" not in station["rejected"]
    assert station["parser"]["datagrams"] >= sum(sent.values())  # the flood landed while the GCS flew
    assert station["parser"]["wrong_link"] == sent["stranger"]  # signed, but on a link no vehicle uses
    assert station["parser"]["bytes"] >= sent["oversized"] * MAX_DATAGRAM_BYTES
    assert station["parser"]["bad_crc"] >= sent["bad_crc"] and station["unlogged_rejected_datagrams"] > 0
