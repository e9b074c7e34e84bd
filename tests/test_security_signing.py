"""MAVLink 2 signing: key handling, ``lawn-swipt keygen``, and a signed SITL run under attack.

The attacked run and a clean run share seed and scenario (lockstep, so both are
deterministic). During the attacked run every vehicle gets forged (wrong key), unsigned and
replayed (the GCS's own stream with a timestamp that does not advance, or one far in the
future) LAWN_SLOT_COMMAND frames, a HEARTBEAT stamped now + 55 s on the GCS's stream, an
unsigned SET_MESSAGE_INTERVAL that would stop its position reports, and frames authentic
with the run's key but with values never to apply (slots +20,000 and 2^32-1, beams of 3e38 and
NaN beams for a slot ahead, PARAM_SET LAWN_DT_S = -3.4e38 and MAV_SYS_ID = 0); the GCS gets
unsigned HEARTBEATs with each vehicle's id (the address hijack), unsigned NaN positions,
positions with their signature stripped and signed ones on a link no vehicle uses. All must be
rejected and counted by kind, the attacker must get nothing but PARAM_ERROR answers, and the
flights must be identical to the clean run's, record for record.
"""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path
from typing import Any

import numpy as np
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
from protocol.mavlink import MavCodec, SigningConfig, SlotCommand, TxConfig, command_frame_bits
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
        # the real GCS's stream (link 0, 255/190) with timestamps it has long passed
        "replayed": [stale.encode_slot_command(cmd) for _ in range(PER_KIND)],
        # and one a day ahead (accepting it would lock the genuine stream out as "replayed")
        "future": [future.encode_slot_command(cmd) for _ in range(PER_KIND)],
    }


_HEARTBEAT = dict(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)


def _beams(codec: MavCodec, target: int, slot: int, value: complex) -> bytes:
    w = np.full((1, 4), value, dtype=complex)
    return b"".join(codec.encode_tx_config(TxConfig(slot, 0, (target,), w, np.zeros((0, 4), dtype=complex), 1.0)))


def _issue16_frames(key: bytes, authentic: MavCodec, target: int, slot: int) -> dict[str, list[bytes]]:
    """Issue 16's attacks on vehicle ``target`` (``authentic``: the run's key on a stream of its own)."""
    poisoned = MavCodec(
        255, 190, signing=SigningConfig(key, link_id=0, initial_timestamp_ticks=wall_clock_ticks() + 55 * 100_000)
    )
    plain = MavCodec(255, 190)
    far = SlotCommand(target, slot + 20_000, 0, 4.0, -4.0, 0.5, 0.5, 1e-3, 1024)
    return {
        "future": [poisoned.encode("HEARTBEAT", **_HEARTBEAT)],  # now + 55 s on the GCS's stream
        "unsigned": [
            plain.encode(
                "COMMAND_LONG",
                target_system=target,
                target_component=1,
                command=511,
                confirmation=0,
                param1=32,
                param2=-1,
                param3=0,
                param4=0,
                param5=0,
                param6=0,
                param7=0,
            )
        ],
        "far_future_commands": [
            authentic.encode_slot_command(far),
            authentic.encode_slot_command(SlotCommand(target, 2**32 - 1, 0, 4.0, -4.0, 0.5, 0.5, 1e-3, 1024)),
        ],
        # for a slot ahead (within the lead): refused, the genuine configuration still completes
        "bad_tx_config": [
            _beams(authentic, target, slot + 14, complex(3e38, 0)),
            _beams(authentic, target, slot + 15, complex(np.nan, 0)),
        ],
        "param_set_out_of_range": [
            authentic.encode(
                "PARAM_SET", target_system=target, target_component=1, param_id=pid, param_value=v, param_type=9
            )
            for pid, v in (("LAWN_DT_S", -3.4e38), ("MAV_SYS_ID", 0.0))
        ],
    }


def _gcs_frames(key: bytes, source: int) -> dict[str, list[bytes]]:
    """Frames with vehicle ``source``'s system id for the GCS: the hijack, NaN, stripped, wrong link."""
    plain = MavCodec(source, 1)
    wrong_link = MavCodec(source, 1, signing=SigningConfig(key, link_id=9, initial_timestamp_ticks=None))
    pos = dict(time_boot_ms=0, x=0.0, y=0.0, z=-100.0, vx=0.0, vy=0.0, vz=0.0)
    return {
        "unsigned_not_applied": [plain.encode("HEARTBEAT", **{**_HEARTBEAT, "type": 2})],
        "unsigned": [
            plain.encode("LOCAL_POSITION_NED", **{**pos, "x": float("nan"), "y": float("nan")}),
            plain.encode("LOCAL_POSITION_NED", **pos),  # a signed frame with its signature stripped
        ],
        "wrong_link": [wrong_link.encode("LOCAL_POSITION_NED", **pos)],
    }


def _fly(run_dir: Path, attack: bool) -> dict[str, Any]:
    sent: dict[str, dict[str, int]] = {}
    options = RunOptions(duration_s=DURATION_S, seed=5)
    with (
        SitlRun(load_scenario(None), run_dir, options) as run,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock,
    ):
        sock.bind(("127.0.0.1", 0))
        key = read_key_file(run_dir / "signing.key")
        base = wall_clock_ticks() - 30 * 100_000  # 30 s before now: before this run's first frame
        authentic = MavCodec(255, 190, signing=SigningConfig(key, link_id=9, initial_timestamp_ticks=None))

        def send(name: str, kinds: dict[str, list[bytes]], addr: tuple[str, int]) -> None:
            for kind, frames in kinds.items():
                for frame in frames:
                    sock.sendto(frame, addr)
                    sent.setdefault(name, {}).setdefault(kind, 0)
                    sent[name][kind] += 1

        def progress(n: int, total: int) -> None:
            if attack and n in ATTACK_SLOTS:
                for k, addr in run.vehicle_addresses.items():
                    send(f"uas{k}", _attack_frames(key, k, n + 1, base), addr)
                    send(f"uas{k}", _issue16_frames(key, authentic, k, n + 1), addr)
                    send("gcs", _gcs_frames(key, k), run.gcs_address)

        assert run.wait(progress, timeout_s=120) == 0
        replies = []
        sock.settimeout(0.5)
        try:
            while True:
                data, _ = sock.recvfrom(65535)
                replies += [r.name for r in MavCodec(255, 190).parse_datagram(data).received]
        except TimeoutError:
            pass
    return {"sent": sent, "key": key, "replies": replies}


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
    sent = info["sent"]
    clean, attacked = open_run(clean_dir), open_run(attacked_dir)
    for k in (1, 2, 3):
        got = sent[f"uas{k}"]
        c = [r.value for r in attacked.messages([f"/uas{k}/counters"])][-1]
        parser, rejected = c["parser"], c["rejected"]
        base = [r.value for r in clean.messages([f"/uas{k}/counters"])][-1]
        assert not base["rejected"] and not any(
            base["parser"][n] for n in ("unsigned_rejected", "bad_signature", "replayed", "future")
        )
        assert parser["signed_frames"] == parser["frames"]  # nothing unsigned got through
        # every injected frame rejected, each counted by its kind (the genuine traffic has none)
        assert parser["unsigned_rejected"] == got["unsigned"]
        assert parser["bad_signature"] == got["forged"]
        assert parser["replayed"] == got["replayed"]
        assert parser["future"] == got["future"]
        assert rejected["far_future_commands"] == got["far_future_commands"]
        assert rejected["param_set_out_of_range"] == got["param_set_out_of_range"]
        # a configuration for a slot ahead is refused; one the GCS had already sent is not assembled again
        # (two frames each: LAWN_TX_CONFIG and one LAWN_TX_BEAM; a passed slot is refused frame by frame)
        bad_tx_frames = 2 * rejected.get("bad_tx_config", 0) + rejected.get("tx_config_out_of_window", 0)
        assert 1 <= bad_tx_frames <= 2 * got["bad_tx_config"]
    station = [r.value for r in attacked.messages(["/gcs/summary"])][-1]
    got = sent["gcs"]
    assert station["parser"]["unsigned_rejected"] == got["unsigned"]
    assert station["parser"]["wrong_link"] == got["wrong_link"]
    assert station["rejected"] == {"unsigned_not_applied": got["unsigned_not_applied"]}
    # the attacker got nothing from the GCS (no hijacked address) and no echo of a refused value
    assert set(info["replies"]) == {"PARAM_ERROR"}
    assert len(info["replies"]) == sum(sent[f"uas{k}"]["param_set_out_of_range"] for k in (1, 2, 3))
    # and the flights are the clean run's, record for record (lockstep, same seed)
    for topic in ["/gcs/decision", *(f"/uas{k}/{c}" for k in (1, 2, 3) for c in ("truth", "link"))]:
        a = commanded_records(clean, topic, DURATION_S)
        b = commanded_records(attacked, topic, DURATION_S)
        assert a == b and len(a) >= DURATION_S / 0.1, topic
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
