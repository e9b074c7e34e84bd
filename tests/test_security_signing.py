"""MAVLink 2 signing: key handling, ``lawn-swipt keygen``, and a signed SITL run under attack.

The attacked run and a clean run share seed and scenario (lockstep, so both are
deterministic): forged (wrong key), unsigned and replayed (the GCS's own stream with a
timestamp that does not advance, or one far in the future) LAWN_SLOT_COMMAND frames sent to
every vehicle during the attacked run must all be rejected and counted, and the flights must
be identical to the clean run's, record for record.
"""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path
from typing import Any

import pytest
from flight_records import commanded_records

from lawn_swipt.cli import main as cli_main
from lawn_swipt.launch import RunOptions, SitlRun
from logs.reader import open_run
from protocol.keys import (
    KEY_ENV,
    KEY_FILE_ENV,
    SigningKeyError,
    generate_key,
    key_from_text,
    load_signing_key,
    read_key_file,
    write_key_file,
)
from protocol.mavlink import MavCodec, SigningConfig, SlotCommand, command_frame_bits
from protocol.mavlink.signing import signing_key_from_passphrase, wall_clock_ticks
from protocol.scenario_load import load_scenario

DURATION_S = 8.0
ATTACK_SLOTS = range(10, 70, 10)
PER_KIND = 4  # frames of each kind per vehicle per attack slot


# ------------------------------------------------------------------------------ keys


def test_key_file_round_trip_is_private_and_refuses_to_overwrite(tmp_path: Path) -> None:
    key = generate_key()
    path = write_key_file(tmp_path / "k", key)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_key_file(path) == key
    with pytest.raises(SigningKeyError, match="refusing to overwrite"):
        write_key_file(path, generate_key())
    raw = tmp_path / "raw"
    raw.write_bytes(b"\x00" * 31 + b"\x01")
    assert read_key_file(raw) == b"\x00" * 31 + b"\x01"
    bad = tmp_path / "bad"
    bad.write_text("abcd\n")
    with pytest.raises(SigningKeyError, match="32 bytes"):
        read_key_file(bad)
    with pytest.raises(SigningKeyError, match="cannot read"):
        read_key_file(tmp_path / "missing")
    assert "key=<32 bytes>" in repr(load_signing_key(path))  # the secret is never printed


def test_key_sources_in_order_file_then_env_file_then_env(tmp_path: Path) -> None:
    a, b = generate_key(), generate_key()
    fa, fb = write_key_file(tmp_path / "a", a), write_key_file(tmp_path / "b", b)
    env = {KEY_FILE_ENV: str(fb), KEY_ENV: "c" * 64}
    assert load_signing_key(fa, env).key == a
    assert load_signing_key(None, env).key == b
    assert load_signing_key(None, {KEY_ENV: "cd" * 32}).key == bytes.fromhex("cd" * 32)
    assert load_signing_key(None, {KEY_ENV: "my passphrase"}).key == signing_key_from_passphrase("my passphrase")
    assert load_signing_key(None, {}) is None
    assert key_from_text("zz" * 32) == signing_key_from_passphrase("zz" * 32)  # 64 chars, not hex


def test_keygen_writes_a_private_key_and_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run.key"
    assert cli_main(["keygen", "-o", str(out)]) == 0
    assert len(read_key_file(out)) == 32 and stat.S_IMODE(out.stat().st_mode) == 0o600
    assert cli_main(["keygen", "-o", str(out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert cli_main(["keygen"]) == 0
    assert len(bytes.fromhex(capsys.readouterr().out.strip())) == 32


def test_signed_command_frame_length_enters_r_req() -> None:
    assert command_frame_bits(signed=True) == command_frame_bits(signed=False) + 13 * 8 == 488


# ------------------------------------------------------------------------------ attacked run


def _attack_frames(key: bytes, target: int, slot: int, base: int) -> dict[str, list[bytes]]:
    """Frames an attacker sends to vehicle ``target`` around ``slot``; if obeyed, each would
    fly the vehicle at the acceleration bound."""
    cmd = SlotCommand(
        target_system=target,
        slot=slot,
        time_usec=0,
        u1_mps2=4.0,
        u2_mps2=-4.0,
        alpha=0.5,
        rate_bits_per_use=0.5,
        target_eps=1e-3,
        blocklength=1024,
    )
    unsigned = MavCodec(255, 190)
    forged = MavCodec(255, 190, signing=SigningConfig(bytes(32), link_id=0, initial_timestamp_ticks=wall_clock_ticks()))
    stale = MavCodec(255, 190, signing=SigningConfig(key, link_id=0, initial_timestamp_ticks=base))
    future = MavCodec(
        255, 190, signing=SigningConfig(key, link_id=0, initial_timestamp_ticks=wall_clock_ticks() + 86_400 * 100_000)
    )
    return {
        "unsigned": [unsigned.encode_slot_command(cmd) for _ in range(PER_KIND)],
        "forged": [forged.encode_slot_command(cmd) for _ in range(PER_KIND)],
        # the real GCS's stream (link 0, 255/190) with timestamps it has long passed, and one
        # a day ahead (accepting it would lock the genuine stream out as "replayed")
        "replayed": [stale.encode_slot_command(cmd) for _ in range(PER_KIND // 2)]
        + [future.encode_slot_command(cmd) for _ in range(PER_KIND - PER_KIND // 2)],
    }


def _fly(run_dir: Path, attack: bool) -> dict[str, Any]:
    sent = {"unsigned": 0, "forged": 0, "replayed": 0}
    options = RunOptions(duration_s=DURATION_S, seed=5)
    with (
        SitlRun(load_scenario(None), run_dir, options) as run,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock,
    ):
        key = read_key_file(run_dir / "signing.key")
        base = wall_clock_ticks() - 30 * 100_000  # 30 s before now: before this run's first frame

        def progress(n: int, total: int) -> None:
            if attack and n in ATTACK_SLOTS:
                for k, addr in run.vehicle_addresses.items():
                    for kind, frames in _attack_frames(key, k, n + 1, base).items():
                        for frame in frames:
                            sock.sendto(frame, addr)
                            sent[kind] += 1

        assert run.wait(progress, timeout_s=120) == 0
    return {"sent": sent, "key": key}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("signed")
    return {
        "clean": (root / "clean", _fly(root / "clean", False)),
        "attacked": (root / "attacked", _fly(root / "attacked", True)),
    }


@pytest.mark.slow
def test_forged_unsigned_and_replayed_commands_are_rejected_counted_and_change_nothing(runs: dict[str, Any]) -> None:
    clean_dir, _ = runs["clean"]
    attacked_dir, info = runs["attacked"]
    n_vehicles = 3
    per_kind = len(ATTACK_SLOTS) * n_vehicles * PER_KIND
    assert info["sent"] == {"unsigned": per_kind, "forged": per_kind, "replayed": per_kind}
    clean, attacked = open_run(clean_dir), open_run(attacked_dir)
    totals = {"unsigned_rejected": 0, "bad_signature": 0, "replayed": 0}
    for k in (1, 2, 3):
        parser = [r.value for r in attacked.messages([f"/uas{k}/counters"])][-1]["parser"]
        for name in totals:
            totals[name] += parser[name]
        base = [r.value for r in clean.messages([f"/uas{k}/counters"])][-1]["parser"]
        assert base["unsigned_rejected"] == base["bad_signature"] == base["replayed"] == 0
        assert parser["signed_frames"] == parser["frames"]  # nothing unsigned got through
    # every injected frame rejected, each counted by its kind (the genuine traffic has none)
    assert totals == {"unsigned_rejected": per_kind, "bad_signature": per_kind, "replayed": per_kind}
    # and the flights are the clean run's, record for record (lockstep, same seed)
    for topic in ["/gcs/decision", *(f"/uas{k}/{c}" for k in (1, 2, 3) for c in ("truth", "link"))]:
        a = commanded_records(clean, topic, DURATION_S)
        b = commanded_records(attacked, topic, DURATION_S)
        assert a == b and len(a) >= DURATION_S / 0.1, topic
    station = [r.value for r in attacked.messages(["/gcs/summary"])][-1]
    assert station["signing"] == "required" and station["frame_bits"] == 488


@pytest.mark.slow
def test_the_key_is_in_no_log(runs: dict[str, Any]) -> None:
    for name in ("clean", "attacked"):
        run_dir, info = runs[name]
        key = info["key"]
        assert stat.S_IMODE((run_dir / "signing.key").stat().st_mode) == 0o600
        for path in run_dir.iterdir():
            if path.suffix in (".mcap", ".yaml", ".stderr", ".stdout") or path.name.endswith(".partial"):
                data = path.read_bytes()
                assert key not in data and key.hex().encode() not in data and key.hex().upper().encode() not in data


def test_gcs_refuses_to_run_without_a_key_when_signing_is_required(tmp_path: Path) -> None:
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in (KEY_ENV, KEY_FILE_ENV)}
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_bs", "--duration", "0.1"], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2 and "needs a key" in proc.stderr and proc.stderr.count("\n") == 1
