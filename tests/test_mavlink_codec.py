"""Encoding, round trips, the frame length D, and parse_datagram on garbage."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.mavlink import (
    LinkReport,
    MavCodec,
    MavlinkError,
    SlotCommand,
    command_frame_bits,
    load_dialect,
    message_to_dict,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES


@pytest.fixture(scope="module")
def codec() -> MavCodec:
    return MavCodec(255, 190)


def f32(x: float) -> float:
    """What a float field carries: the value rounded to float32 (relative error <= 2**-24)."""
    return float(np.float32(x))


finite = st.floats(min_value=-1e30, max_value=1e30, allow_nan=False, width=64)
u8 = st.integers(1, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, (1 << 64) - 1)


@settings(max_examples=150, deadline=None)
@given(ts=u8, comp=st.integers(0, 255), slot=u32, t=u64, u1=finite, u2=finite, a=finite, r=finite, e=finite, bl=u16)
def test_slot_command_round_trip(codec: MavCodec, ts, comp, slot, t, u1, u2, a, r, e, bl) -> None:
    cmd = SlotCommand(ts, slot, t, u1, u2, a, r, e, bl, target_component=comp)
    frame = codec.encode_slot_command(cmd)
    result = codec.parse_datagram(frame)
    assert result.stats.frames == 1 and result.stats.rejected == 0
    back = SlotCommand.from_message(result.messages[0])
    # integers exactly, floats exactly equal to their float32 rounding
    assert back == SlotCommand(ts, slot, t, f32(u1), f32(u2), f32(a), f32(r), f32(e), bl, target_component=comp)
    # D is the full-payload length: every frame fits, and only a zero target_component shortens it
    assert 8 * len(frame) <= command_frame_bits(False)
    assert (8 * len(frame) == command_frame_bits(False)) == (comp != 0)


@settings(max_examples=150, deadline=None)
@given(
    slot=u32,
    t=u64,
    cs=u32,
    dec=st.booleans(),
    hold=st.booleans(),
    miss=st.booleans(),
    vals=st.lists(finite, min_size=6, max_size=6),
)
def test_link_report_round_trip(codec: MavCodec, slot, t, cs, dec, hold, miss, vals) -> None:
    rep = LinkReport(slot, t, cs, dec, *vals, holding=hold, tx_config_missing=miss)
    result = codec.parse_datagram(codec.encode_link_report(rep))
    assert result.stats.frames == 1
    assert LinkReport.from_message(result.messages[0]) == LinkReport(
        slot, t, cs, dec, *map(f32, vals), holding=hold, tx_config_missing=miss
    )


def test_tx_messages_round_trip_field_by_field(codec: MavCodec) -> None:
    rng = np.random.default_rng(1)
    re = rng.normal(size=30).tolist()
    im = rng.normal(size=30).tolist()
    frame = codec.encode("LAWN_TX_BEAM", slot=9, re=re, im=im, start=60, count=30)
    m = codec.parse_datagram(frame).messages[0]
    assert (m.slot, m.start, m.count) == (9, 60, 30)
    assert m.re == [f32(x) for x in re] and m.im == [f32(x) for x in im]
    ids = [7, 3, 250] + [0] * 13
    frame = codec.encode(
        "LAWN_TX_CONFIG",
        slot=9,
        time_usec=900000,
        total_power_w=9.5,
        n_uas=3,
        n_antennas=6,
        n_energy_beams=2,
        uas_sysid=ids,
    )
    m = codec.parse_datagram(frame).messages[0]
    assert (m.slot, m.time_usec, m.total_power_w, m.n_uas, m.n_antennas, m.n_energy_beams) == (9, 900000, 9.5, 3, 6, 2)
    assert list(m.uas_sysid) == ids


def test_command_frame_bits_values() -> None:
    # 10 header + 36 payload (8 + 4 + 5*4 + 2 + 1 + 1) + 2 CRC bytes; signing adds 13 bytes
    assert command_frame_bits(False) == 48 * 8
    assert command_frame_bits(True) == (48 + 13) * 8


def _value_for(ftype: str, length: int, rng: np.random.Generator):
    if ftype == "char":
        return "LAWN_TEST"[: max(1, length)]
    if ftype in ("float", "double"):
        val = lambda: f32(rng.normal())  # noqa: E731 - float32 exact so float fields compare equal
    elif ftype.startswith("int"):
        bits = int(ftype[3:-2])
        val = lambda: int(rng.integers(-(1 << (bits - 1)), 1 << (bits - 1)))  # noqa: E731
    else:
        bits = int(ftype[4:-2])
        val = lambda: int(rng.integers(0, 1 << bits, dtype=np.uint64))  # noqa: E731
    return [val() for _ in range(length)] if length else val()


STANDARD = [
    "HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
    "GPS_RAW_INT", "HOME_POSITION", "EXTENDED_SYS_STATE", "AUTOPILOT_VERSION", "COMMAND_LONG", "COMMAND_ACK",
    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_VALUE", "PARAM_SET", "MISSION_REQUEST_LIST",
    "MISSION_COUNT", "SET_POSITION_TARGET_LOCAL_NED",
]  # fmt: skip


@pytest.mark.parametrize("name", STANDARD)
def test_standard_telemetry_round_trip(codec: MavCodec, name: str) -> None:
    d = load_dialect()
    cls = next(c for c in d.mavlink_map.values() if c.msgname == name)
    rng = np.random.default_rng(abs(hash(name)) % (1 << 32))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # array_lengths follow wire order
    values = {f: _value_for(t, lengths[f], rng) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)}
    result = codec.parse_datagram(codec.encode(name, **dict(values)))
    assert result.stats.frames == 1, result.stats
    msg = result.messages[0]
    assert msg.get_type() == name and msg.get_srcSystem() == 255 and msg.get_srcComponent() == 190
    decoded = message_to_dict(msg)
    for field, value in values.items():
        assert decoded[field] == value, field


def test_unknown_message_and_bad_fields_are_errors(codec: MavCodec) -> None:
    with pytest.raises(MavlinkError):
        codec.encode("NOT_A_MESSAGE")
    with pytest.raises(MavlinkError):
        codec.encode("LAWN_SLOT_COMMAND", slot=1)
    with pytest.raises(MavlinkError):
        codec.encode_slot_command(SlotCommand(1, -1, 0, 0.0, 0.0, 0.5, 1.0, 1e-3, 256))


def test_sequence_numbers_advance_and_wrap() -> None:
    c = MavCodec(1, 1)
    seqs = [
        c.parse_datagram(
            c.encode("HEARTBEAT", type=2, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
        )
        .messages[0]
        .get_seq()
        for _ in range(258)
    ]
    assert seqs[:3] == [0, 1, 2] and seqs[255:] == [255, 0, 1]


# ---------------------------------------------------------------------------------------
# parse_datagram on garbage


def _crc(d, body: bytes, crc_extra: int) -> bytes:
    crc = d.x25crc(bytearray(body[1:]))
    crc.accumulate(struct.pack("B", crc_extra))
    return struct.pack("<H", crc.crc)


def test_parse_datagram_survives_ten_thousand_bad_datagrams() -> None:
    d = load_dialect()
    tx, rx = MavCodec(1, 1), MavCodec(2, 1)
    rng = np.random.default_rng(20240611)
    good = [
        tx.encode_slot_command(SlotCommand(1, k, 1000 * k, 0.1 * k, -0.2, 0.5, 1.7, 1e-3, 256)) for k in range(20)
    ] + [tx.encode("HEARTBEAT", type=2, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)]
    cmd_cls = d.MAVLink_lawn_slot_command_message
    expected = dict.fromkeys(["random", "truncated", "flipped", "unknown", "oversized", "huge", "mixed"], 0)
    for i in range(10_000):
        kind = list(expected)[i % len(expected)]
        frame = good[int(rng.integers(len(good) - 1 if kind == "oversized" else len(good)))]
        if kind == "random":
            data = rng.integers(0, 256, size=int(rng.integers(0, 400)), dtype=np.uint8).tobytes()
        elif kind == "truncated":
            data = frame[: int(rng.integers(1, len(frame)))]
        elif kind == "flipped":
            buf = bytearray(frame)
            bit = int(rng.integers(8 * len(buf)))
            buf[bit // 8] ^= 1 << (bit % 8)
            data = bytes(buf)
        elif kind == "unknown":  # a well-formed frame of an id no dialect here defines
            msg_id = 61599
            body = bytearray(frame[:10])
            body[7:10] = bytes([msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
            data = bytes(body) + frame[10:]
        elif kind == "oversized":  # CRC-valid command with 4 payload bytes more than the definition
            payload = frame[10:-2] + b"\x01\x02\x03\x04"
            body = bytes([0xFD, len(payload)]) + frame[2:10] + payload
            data = body + _crc(d, body, cmd_cls.crc_extra)
        elif kind == "huge":
            data = bytes(MAX_DATAGRAM_BYTES + 1)
        else:  # garbage, a good frame, a cut frame, a good frame: the good ones must come through
            junk = rng.integers(0, 256, size=int(rng.integers(0, 30)), dtype=np.uint8).tobytes()
            data = junk + frame + frame[:15] + frame
        result = rx.parse_datagram(data)
        s = result.stats
        if kind == "random":
            assert s.frames == 0  # a CRC-16 and a 1-in-70000 id must both match by chance
        elif kind == "truncated":
            assert s.frames == 0 and s.truncated >= 1
        elif kind == "flipped":
            # CRC-16/MCRF4XX detects every single-bit error; a flipped length or flag byte makes
            # the candidate truncated, mis-sized or a bad header instead
            assert s.frames == 0 and (s.rejected >= 1 or s.garbage_bytes >= 1)
        elif kind == "unknown":
            assert s.frames == 0 and s.unknown_id == 1
        elif kind == "oversized":
            assert s.frames == 0 and s.oversized == 1
        elif kind == "huge":
            assert s.frames == 0 and s.oversized_datagrams == 1
        else:
            assert s.frames == 2 and [m.get_msgbuf() for m in result.messages] == [bytearray(frame)] * 2
            assert s.bad_crc + s.truncated >= 1  # the cut frame, read as 48 bytes, fails its CRC
        expected[kind] += 1
    totals = rx.stats
    assert totals.datagrams == 10_000
    assert totals.frames == 2 * expected["mixed"]
    assert totals.unknown_id >= expected["unknown"] and totals.oversized == expected["oversized"]
    assert totals.oversized_datagrams == expected["huge"]
    assert totals.truncated >= expected["truncated"] and totals.bad_crc > 0 and totals.garbage_bytes > 0


def test_a_corrupt_frame_does_not_hide_the_next(codec: MavCodec) -> None:
    a = codec.encode_slot_command(SlotCommand(1, 1, 0, 0.0, 0.0, 0.5, 1.0, 1e-3, 256))
    b = codec.encode_slot_command(SlotCommand(1, 2, 0, 0.0, 0.0, 0.5, 1.0, 1e-3, 256))
    bad = bytearray(a)
    bad[20] ^= 0xFF
    result = codec.parse_datagram(bytes(bad) + b)
    assert [m.slot for m in result.messages] == [2]
    assert result.stats.bad_crc >= 1


def test_apply_ids_skips_other_messages_undecoded_but_still_checks_their_crc() -> None:
    """A receiver that applies only some messages (the station) gets those decoded; CRC-valid
    frames of other ids are counted as ignored with their sender, broken ones still as bad_crc."""
    tx, rx = MavCodec(7, 1), MavCodec(255, 190)
    attitude = tx.encode(
        "ATTITUDE", time_boot_ms=1, roll=0.1, pitch=0.2, yaw=0.3, rollspeed=0, pitchspeed=0, yawspeed=0
    )
    position = tx.encode("LOCAL_POSITION_NED", time_boot_ms=1, x=1.0, y=2.0, z=-3.0, vx=0, vy=0, vz=0)
    broken = bytearray(attitude)
    broken[-1] ^= 0xFF
    apply = rx.message_ids("LOCAL_POSITION_NED", "HEARTBEAT")
    result = rx.parse_datagram(attitude + position + bytes(broken), apply_ids=apply)
    assert [m.get_type() for m in result.messages] == ["LOCAL_POSITION_NED"]
    assert result.messages[0].y == 2.0
    assert result.stats.ignored == 1 and result.ignored_systems == (7,)
    assert result.stats.bad_crc == 1 and result.stats.frames == 1
    everything = rx.parse_datagram(attitude + position)  # without apply_ids every frame is decoded
    assert [m.get_type() for m in everything.messages] == ["ATTITUDE", "LOCAL_POSITION_NED"]
    assert everything.stats.ignored == 0
    assert rx.stats.ignored == 1 and rx.stats.frames == 3  # the totals add up every datagram
    with pytest.raises(MavlinkError, match="NO_SUCH_MESSAGE"):
        rx.message_ids("NO_SUCH_MESSAGE")


def test_each_accepted_frame_is_a_received_value_with_its_header() -> None:
    """The codec hands out what a frame's header said, beside the message: ids, sequence, and
    (unsigned here) no signature; nothing is attached to the pymavlink object."""
    tx, rx = MavCodec(7, 42), MavCodec(255, 190)
    frames = [tx.encode_link_report(LinkReport(n, n, n, True, 1.0, 1e-3, 0.0, 0.0, 1.0, 1.0)) for n in range(3)]
    hb = tx.encode("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
    result = rx.parse_datagram(b"".join(frames) + hb)
    got = [(r.name, r.msg_id, r.system_id, r.component_id, r.seq) for r in result.received]
    (report_id,) = rx.message_ids("LAWN_LINK_REPORT")
    assert got == [("LAWN_LINK_REPORT", report_id, 7, 42, n) for n in range(3)] + [("HEARTBEAT", 0, 7, 42, 3)]
    assert all(not r.signed and r.link_id is None and r.signature_timestamp_ticks is None for r in result.received)
    assert [LinkReport.from_message(r.message).slot for r in result.received[:3]] == [0, 1, 2]
    assert result.messages == [r.message for r in result.received]
    with pytest.raises(AttributeError):  # a value: frozen
        result.received[0].signed = True  # type: ignore[misc]
