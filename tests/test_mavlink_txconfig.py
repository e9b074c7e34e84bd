"""The side-channel transmit configuration: chunking, reassembly, exact received powers."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.link import beam_powers_w
from protocol.mavlink import (
    MavCodec,
    MavlinkError,
    TxConfig,
    TxConfigAssembler,
    energy_beams_from_covariance,
    split_datagrams,
)
from protocol.mavlink.codec import MAX_DATAGRAM_BYTES, side_channel_datagram_bytes
from protocol.mavlink.signing import SigningConfig

U32 = 2.0**-24  # unit round-off of float32 (round to nearest)


def _crandn(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return (rng.normal(size=shape) + 1j * rng.normal(size=shape)) / np.sqrt(2)


def _random_config(
    rng: np.random.Generator, k: int, nt: int, rank_v: int, slot: int = 7
) -> tuple[TxConfig, np.ndarray]:
    w = _crandn(rng, k, nt) * 0.8  # ~W^0.5 scale of a 10 W budget split over beams
    a = _crandn(rng, nt, rank_v)
    v = a @ a.conj().T * 0.3
    return TxConfig.from_covariance(slot, slot * 100_000, tuple(range(1, k + 1)), w, v), v


def _send_and_reassemble(cfg: TxConfig, rng: np.random.Generator) -> TxConfig:
    tx, rx = MavCodec(255, 190), MavCodec(1, 1)
    frames = tx.encode_tx_config(cfg)
    order = rng.permutation(len(frames))  # UDP may reorder; the header may come last
    asm = TxConfigAssembler()
    done = [asm.add(m) for i in order for m in rx.parse_datagram(frames[i]).messages]
    complete = [c for c in done if c is not None]
    assert len(complete) == 1 and done[-1] is complete[0]  # completes exactly at the last chunk
    return complete[0]


def _power_bound(beams: np.ndarray, h: np.ndarray) -> np.ndarray:
    """|P_hat - P| for P = |b^H h|^2 with b rounded to float32 per component.

    Each component of b moves by at most u|b_i| (u = 2**-24), so |b_hat^H h - b^H h| <= u S with
    S = sum_i |b_i||h_i|, and ||a + e|^2 - |a|^2| <= 2|a||e| + |e|^2 <= (2u + u^2) S^2. The float64
    arithmetic adds ~1e-16 relative, covered by the factor 2.01.
    """
    s = np.abs(beams) @ np.abs(h)
    return 2.01 * U32 * s**2


@pytest.mark.parametrize(
    ("k", "nt", "rank_v"), [(3, 6, 2), (3, 6, 6), (16, 32, 5), (1, 1, 1), (2, 17, 0), (17, 20, 1), (64, 64, 64)]
)
def test_chunked_config_reassembles_with_exact_received_powers(k: int, nt: int, rank_v: int) -> None:
    rng = np.random.default_rng(1000 * k + nt)
    cfg, v = (
        _random_config(rng, k, nt, rank_v)
        if rank_v
        else (
            TxConfig.from_covariance(3, 300_000, tuple(range(1, k + 1)), _crandn(rng, k, nt), np.zeros((nt, nt))),
            np.zeros((nt, nt)),
        )
    )
    assert cfg.energy_beams.shape[0] == rank_v  # V's rank is found (round-off eigenvalues dropped)
    n_frames = 1 + -(-(k + rank_v) * nt // 30)  # the header, then the stacked beams 30 entries a chunk
    assert len(MavCodec(255, 190).encode_tx_config(cfg)) == n_frames
    got = _send_and_reassemble(cfg, rng)
    assert (got.slot, got.time_usec, got.uas_sysids) == (cfg.slot, cfg.time_usec, cfg.uas_sysids)
    # the decomposition itself is exact to float64 round-off: V = sum_j e_j e_j^H
    scale = np.linalg.norm(v) + 1e-300
    assert np.linalg.norm(cfg.energy_covariance() - v) <= 1e-12 * max(scale, 1.0)
    # float32 transport: total power to float32 rounding
    assert got.total_power_w == pytest.approx(cfg.total_power_w, rel=U32)
    for _ in range(20):
        h = _crandn(rng, nt) * 1e-4 * rng.uniform(0.1, 10)  # beta0-scale channel gains
        info_true = np.abs(cfg.info_beams.conj() @ h) ** 2
        energy_true = float(np.real(h.conj() @ v @ h))
        info, energy = beam_powers_w(h, got.info_beams)[0], float(np.sum(beam_powers_w(h, got.energy_beams)))
        assert np.all(np.abs(info - info_true) <= _power_bound(cfg.info_beams, h))
        assert abs(energy - energy_true) <= float(np.sum(_power_bound(cfg.energy_beams, h))) + 1e-12 * abs(energy_true)


def test_aligned_beam_signal_power_relative_error_below_1e6() -> None:
    """With w_k along h_k (no cancellation) S = |w^H h|, so the bound is 2u = 1.2e-7 relative."""
    rng = np.random.default_rng(5)
    h = _crandn(rng, 3, 6) * 1e-4
    w = h / np.linalg.norm(h, axis=1, keepdims=True) * np.sqrt(3.0)  # MRT beams
    cfg = TxConfig.from_covariance(1, 0, (1, 2, 3), w, np.eye(6) * 0.1)
    got = _send_and_reassemble(cfg, rng)
    for k in range(3):
        p_true = np.abs(w[k].conj() @ h[k]) ** 2
        p = beam_powers_w(h[k], got.info_beams)[0, k]
        assert abs(p - p_true) <= 1e-6 * p_true
        assert got.beam_of(k + 1) == k


def test_assembler_incomplete_duplicates_and_eviction() -> None:
    rng = np.random.default_rng(9)
    rx = MavCodec(1, 1)
    tx = MavCodec(255, 190)
    asm = TxConfigAssembler(max_pending=2)
    frames = {s: tx.encode_tx_config(_random_config(rng, 3, 16, 2, slot=s)[0]) for s in range(4)}  # 4 frames a slot
    for f in frames[0][:-1]:  # slot 0 misses its last chunk
        assert asm.add(rx.parse_datagram(f).messages[0]) is None
    for f in frames[1] + frames[1]:  # duplicates after completion are ignored
        out = asm.add(rx.parse_datagram(f).messages[0])
        assert out is None or out.slot == 1
    for s in (2, 3):
        for f in frames[s][:2]:
            asm.add(rx.parse_datagram(f).messages[0])
    assert asm.dropped_slots == 1  # slot 0 was pushed out by slots 2 and 3
    assert asm.add(rx.parse_datagram(frames[0][-1]).messages[0]) is None  # slot 0 restarts incomplete
    heartbeat = MavCodec(9, 1).encode(
        "HEARTBEAT", type=2, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    )
    assert asm.add(rx.parse_datagram(heartbeat).messages[0]) is None


def test_the_default_slot_is_two_frames_and_misfit_chunks_are_dropped() -> None:
    """K=3, Nt=6, J=1 (the default flight) fits one chunk; a chunk whose count does not fit its
    header is counted and dropped, and the slot completes when a right one comes."""
    rng = np.random.default_rng(4)
    w = _crandn(rng, 3, 6)
    e = _crandn(rng, 1, 6)
    cfg = TxConfig.from_covariance(5, 0, (1, 2, 3), w, e.T @ e.conj())
    tx, rx = MavCodec(255, 190), MavCodec(1, 1)
    header, chunk = tx.encode_tx_config(cfg)
    good = rx.parse_datagram(chunk).messages[0]
    asm = TxConfigAssembler()
    short = tx.encode("LAWN_TX_BEAM", slot=5, start=0, count=12, re=list(good.re), im=list(good.im))
    assert asm.add(rx.parse_datagram(short).messages[0]) is None
    assert asm.add(rx.parse_datagram(header).messages[0]) is None and asm.bad_chunks == 1
    misaligned = tx.encode("LAWN_TX_BEAM", slot=5, start=7, count=24, re=list(good.re), im=list(good.im))
    assert asm.add(rx.parse_datagram(misaligned).messages[0]) is None and asm.bad_chunks == 2
    got = asm.add(good)
    assert got is not None and got.slot == 5 and got.energy_beams.shape == (1, 6)
    assert np.allclose(got.info_beams, w, rtol=0, atol=4 * U32 * np.abs(w).max())


def test_limits_and_shapes() -> None:
    with pytest.raises(MavlinkError):
        TxConfig(0, 0, tuple(range(1, 66)), np.ones((65, 4)), np.zeros((0, 4)), 1.0)  # K > 64
    with pytest.raises(MavlinkError):
        TxConfig(0, 0, (1,), np.ones((1, 65)), np.zeros((0, 65)), 1.0)  # Nt > 64
    with pytest.raises(MavlinkError):
        TxConfig(0, 0, (1,), np.ones((1, 4)), np.ones((5, 4)), 1.0)  # J > Nt
    with pytest.raises(MavlinkError):
        TxConfig(0, 0, (1, 2), np.ones((1, 4)), np.zeros((0, 4)), 1.0)  # ids do not match beams
    with pytest.raises(MavlinkError):
        energy_beams_from_covariance(np.ones((2, 3)))


def test_k64_nt64_splits_over_datagrams_and_a_lost_one_leaves_the_slot_incomplete() -> None:
    """The largest configuration (K = Nt = J = 64, signed: 1 + 274 frames, 75 kB) goes over two
    datagrams, the command's room left in the last; all of them complete the slot bit for bit
    (float32), and without any one of them the slot never completes (the vehicle then has no
    configuration: a decode error, counted ``tx_config_missing``)."""
    rng = np.random.default_rng(64)
    cfg, _ = _random_config(rng, 64, 64, 64, slot=11)
    codec = MavCodec(255, 190, signing=SigningConfig(bytes(range(32)), initial_timestamp_ticks=1))
    frames = codec.encode_tx_config(cfg)
    assert len(frames) == 1 + 64 * 128 // 30 + 1  # header + ceil(8192 / 30) = 274 chunks
    command_bytes = 61  # a signed LAWN_SLOT_COMMAND
    parts = split_datagrams(frames, MAX_DATAGRAM_BYTES, command_bytes)
    assert len(parts) == 2 and b"".join(parts) == b"".join(frames)
    assert all(len(p) <= MAX_DATAGRAM_BYTES for p in parts) and len(parts[-1]) + command_bytes <= MAX_DATAGRAM_BYTES
    assert sum(map(len, parts)) + command_bytes == side_channel_datagram_bytes(64, 64)  # the worst case
    rx = MavCodec(1, 1)
    asm = TxConfigAssembler()
    done = [c for p in parts for m in rx.parse_datagram(p).messages if (c := asm.add(m)) is not None]
    assert len(done) == 1 and done[0].uas_sysids == tuple(range(1, 65))
    assert np.array_equal(done[0].info_beams, cfg.info_beams.astype(np.complex64))
    assert np.array_equal(done[0].energy_beams, cfg.energy_beams.astype(np.complex64))
    for lost in range(len(parts)):
        asm = TxConfigAssembler()
        got = [asm.add(m) for i, p in enumerate(parts) if i != lost for m in rx.parse_datagram(p).messages]
        assert all(c is None for c in got)


def test_split_datagrams_keeps_one_datagram_when_it_fits() -> None:
    """The default slot (header + one chunk) stays one datagram of exactly the joined frames,
    and K <= 16 headers carry no extension bytes (MAVLink 2 trims the zero ``uas_sysid_ext``)."""
    rng = np.random.default_rng(3)
    frames = MavCodec(255, 190).encode_tx_config(_random_config(rng, 3, 6, 1)[0])
    assert split_datagrams(frames, MAX_DATAGRAM_BYTES, 61) == [b"".join(frames)]
    assert len(frames[0]) == 10 + 2 + 4 + 8 + 4 + 3 + 3  # header, CRC, the base fields up to the 3 ids
    assert split_datagrams([b"a" * 10] * 5, 25, 5) == [b"a" * 20, b"a" * 20, b"a" * 10]
    with pytest.raises(MavlinkError):
        split_datagrams([b"a" * 30], 25)
