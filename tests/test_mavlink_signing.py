"""MAVLink 2 signing: round trip, and rejection of unsigned, wrongly signed and replayed frames."""

from __future__ import annotations

import hashlib
import struct

import pytest

from protocol.mavlink import MavCodec, MavlinkError, SignatureVerdict, SigningConfig, SlotCommand, command_frame_bits
from protocol.mavlink.signing import NEW_STREAM_WINDOW_TICKS, signing_key_from_passphrase

KEY = hashlib.sha256(b"lawn-swipt test key").digest()
OTHER_KEY = hashlib.sha256(b"someone else").digest()


def _cmd(slot: int) -> SlotCommand:
    return SlotCommand(1, slot, 100_000 * slot, 0.5, -0.5, 0.6, 1.7, 1e-3, 256)


def _sender(key: bytes = KEY, ticks: int | None = 10_000_000, link_id: int = 3, sysid: int = 255) -> MavCodec:
    return MavCodec(sysid, 190, signing=SigningConfig(key, link_id=link_id, initial_timestamp_ticks=ticks))


def test_signed_round_trip_and_frame_length() -> None:
    tx, rx = _sender(), MavCodec(1, 1, signing=SigningConfig(KEY))
    frame = tx.encode_slot_command(_cmd(4))
    assert 8 * len(frame) == command_frame_bits(True) == command_frame_bits(False) + 13 * 8
    result = rx.parse_datagram(frame)
    assert result.stats.frames == 1 and result.stats.signed_frames == 1
    rx_frame = result.received[0]
    assert SlotCommand.from_message(rx_frame.message).slot == 4
    assert rx_frame.signed and rx_frame.link_id == 3 and rx_frame.signature_timestamp_ticks == 10_000_000
    assert (rx_frame.name, rx_frame.msg_id, rx_frame.system_id, rx_frame.component_id) == (
        "LAWN_SLOT_COMMAND",
        rx_frame.message.get_msgId(),
        255,
        190,
    )
    assert rx_frame.seq == 0
    assert rx.verifier.stream_timestamps == {(3, 255, 190): 10_000_000}


def test_required_policy_rejects_unsigned_optional_accepts() -> None:
    unsigned = MavCodec(255, 190).encode_slot_command(_cmd(1))
    required = MavCodec(1, 1, signing=SigningConfig(KEY, policy="required"))
    optional = MavCodec(1, 1, signing=SigningConfig(KEY, policy="optional"))
    assert required.parse_datagram(unsigned).stats.unsigned_rejected == 1
    assert optional.parse_datagram(unsigned).stats.frames == 1
    hb_id = required.dialect.MAVLINK_MSG_ID_HEARTBEAT
    allow_hb = MavCodec(1, 1, signing=SigningConfig(KEY, unsigned_allowed_ids=frozenset({hb_id})))
    hb = MavCodec(255, 190).encode(
        "HEARTBEAT", type=2, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    )
    assert allow_hb.parse_datagram(hb).stats.frames == 1
    assert allow_hb.parse_datagram(unsigned).stats.unsigned_rejected == 1


def test_wrong_key_and_tampered_frames_are_rejected() -> None:
    rx = MavCodec(1, 1, signing=SigningConfig(KEY, policy="optional"))
    assert rx.parse_datagram(_sender(OTHER_KEY).encode_slot_command(_cmd(1))).stats.bad_signature == 1
    # re-sign nothing: flip a payload byte and fix the CRC, so only the signature can catch it
    frame = bytearray(_sender().encode_slot_command(_cmd(2)))
    frame[15] ^= 0x01
    d = rx.dialect
    crc = d.x25crc(bytearray(frame[1:46]))
    crc.accumulate(struct.pack("B", d.MAVLink_lawn_slot_command_message.crc_extra))
    frame[46:48] = struct.pack("<H", crc.crc)
    assert rx.parse_datagram(bytes(frame)).stats.bad_signature == 1


def test_replays_are_rejected_per_stream() -> None:
    tx, rx = _sender(), MavCodec(1, 1, signing=SigningConfig(KEY))
    first, second = tx.encode_slot_command(_cmd(1)), tx.encode_slot_command(_cmd(2))
    assert rx.parse_datagram(first).stats.frames == 1
    assert rx.parse_datagram(first).stats.replayed == 1  # same timestamp again
    assert rx.parse_datagram(second).stats.frames == 1
    assert rx.parse_datagram(first).stats.replayed == 1  # older than the stream's last
    # another stream (other link id) has its own timestamps ...
    other = _sender(link_id=4, ticks=10_000_000)
    assert rx.parse_datagram(other.encode_slot_command(_cmd(1))).stats.frames == 1
    # ... but a new stream more than a minute behind the newest timestamp is a replay
    stale = _sender(link_id=5, ticks=10_000_000 - NEW_STREAM_WINDOW_TICKS - 10)
    assert rx.parse_datagram(stale.encode_slot_command(_cmd(1))).stats.replayed == 1


def test_forged_future_timestamp_does_not_lock_out_the_stream() -> None:
    """The check order pymavlink gets wrong: a bad signature must not advance the stream."""
    rx = MavCodec(1, 1, signing=SigningConfig(KEY))
    forger = _sender(OTHER_KEY, ticks=10_000_000 + 10**9)  # same stream id, far future, wrong key
    assert (
        rx.verifier.check(forger.encode_slot_command(_cmd(1)), True, 61500, 255, 190)
        is SignatureVerdict.REJECT_BAD_SIGNATURE
    )
    genuine = _sender().encode_slot_command(_cmd(2))
    assert rx.parse_datagram(genuine).stats.frames == 1

    # pymavlink's own check records the forged timestamp first and then drops the genuine frame
    d = rx.dialect
    naive = d.MAVLink(None)
    naive.signing.secret_key = KEY
    naive.robust_parsing = True
    naive.parse_buffer(forger.encode_slot_command(_cmd(3)))
    decoded = naive.parse_buffer(_sender(ticks=10_000_100).encode_slot_command(_cmd(4))) or []
    assert [m.get_type() for m in decoded] == ["BAD_DATA"]
    control = d.MAVLink(None)  # without the forged frame first, pymavlink accepts the same frame
    control.signing.secret_key = KEY
    control.robust_parsing = True
    ok = control.parse_buffer(_sender(ticks=10_000_100).encode_slot_command(_cmd(4))) or []
    assert [m.get_type() for m in ok] == ["LAWN_SLOT_COMMAND"]


def test_policy_off_accepts_everything_and_signs_nothing() -> None:
    off = MavCodec(1, 1, signing=SigningConfig(KEY, policy="off"))
    assert len(off.encode_slot_command(_cmd(1))) * 8 == command_frame_bits(False)
    assert off.parse_datagram(_sender(OTHER_KEY).encode_slot_command(_cmd(1))).stats.frames == 1


def test_fixed_initial_timestamp_makes_frames_reproducible() -> None:
    a = [_sender().encode_slot_command(_cmd(k)) for k in range(3)]
    b = [_sender().encode_slot_command(_cmd(k)) for k in range(3)]
    assert a == b  # lockstep runs can be byte-identical on the wire
    wall = MavCodec(255, 190, signing=SigningConfig(KEY))
    frames = [wall.encode_slot_command(_cmd(k)) for k in range(3)]
    rx = MavCodec(1, 1, signing=SigningConfig(KEY))
    assert [rx.parse_datagram(f).stats.frames for f in frames] == [1, 1, 1]  # strictly increasing ticks


def test_config_validation() -> None:
    with pytest.raises(MavlinkError):
        SigningConfig(b"short")
    with pytest.raises(MavlinkError):
        SigningConfig(KEY, link_id=256)
    with pytest.raises(MavlinkError):
        SigningConfig(KEY, policy="sometimes")  # type: ignore[arg-type]
    assert signing_key_from_passphrase("abc") == hashlib.sha256(b"abc").digest()
