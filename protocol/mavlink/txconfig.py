"""The per-slot transmit configuration (w_k, V) on the channel emulator's side channel.

This is NOT a message a real BS sends: the simulated air interface of each vehicle needs
what the BS radiated in a slot to compute, for its true channel h, the received powers
``|w_k^H h|^2`` (signal and interference) and ``h^H V h`` (energy beams). Any exact
representation of (W, V) giving those numbers works (the vehicle computes them with
``protocol.link.beam_signal_interference_w``; this module only carries the beams); we send

* the information beams w_k (W_k = w_k w_k^H is rank one: NOTES.md section 5), and
* V as energy beams e_j = sqrt(lambda_j) u_j from its eigen-decomposition, so that
  ``V = sum_j e_j e_j^H`` and ``h^H V h = sum_j |e_j^H h|^2``; eigenvalues below
  ``rank_rtol * lambda_max`` (solver round-off of a PSD matrix) are dropped.

Wire format: one LAWN_TX_CONFIG header (slot, total power, K, Nt, J, the K system ids: the
first 16 in ``uas_sysid``, beams 16..63 in the extension ``uas_sysid_ext``, all zero and so
trimmed from the frame for K <= 16), then the stacked beam matrix ``[w_1; ..; w_K; e_1; ..; e_J]``
((K + J) rows of Nt entries, rows concatenated) in ``ceil((K + J) * Nt / 30)`` LAWN_TX_BEAM
chunks of up to 30 complex float32 entries, each naming its first entry's index. Limits:
K <= 64 (the header's id arrays), Nt <= 64 and J <= Nt; K=3, Nt=6 with J <= 2 takes 2 frames
(header and one chunk), and at most 1 + 3 = 4 for J = Nt; K = Nt = J = 64 takes 1 + 274 frames
(75 kB signed), which the station splits over datagrams (:func:`split_datagrams`). A slot
whose chunks do not all arrive never completes: its vehicle has no configuration for it. Entries are float32, so each received power is exact to
``2 * 2**-24 * (sum_i |w_i| |h_i|)**2`` (the bound the tests check).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from protocol.mavlink.errors import MavlinkError
from protocol.mavlink.messages import TX_BEAM, TX_CONFIG
from protocol.mavlink.received import MavMessage

__all__ = [
    "BEAM_CHUNK_ENTRIES",
    "MAX_TX_ANTENNAS",
    "MAX_TX_UAS",
    "TxConfig",
    "TxConfigAssembler",
    "energy_beams_from_covariance",
    "split_datagrams",
    "tx_config_message_fields",
]

BEAM_CHUNK_ENTRIES = 30  # complex entries per LAWN_TX_BEAM (2 x 30 float32: the payload's 255 bytes allow no more)
MAX_TX_UAS = 64
MAX_TX_ANTENNAS = 64
#: System ids in LAWN_TX_CONFIG's base ``uas_sysid`` array; the rest go in ``uas_sysid_ext``.
_BASE_SYSIDS = 16


def energy_beams_from_covariance(v: np.ndarray, rank_rtol: float = 1e-12) -> np.ndarray:
    """Rows e_j with ``V = sum_j e_j e_j^H`` (eigenvalues <= rank_rtol * max dropped)."""
    v = np.asarray(v, dtype=np.complex128)
    if v.ndim != 2 or v.shape[0] != v.shape[1]:
        raise MavlinkError(f"V must be a square matrix, got shape {v.shape}")
    herm = 0.5 * (v + v.conj().T)
    lam, vec = np.linalg.eigh(herm)
    top = float(lam.max()) if lam.size else 0.0
    keep = lam > rank_rtol * top if top > 0 else np.zeros_like(lam, dtype=bool)
    keep_idx = np.flatnonzero(keep)[::-1]  # strongest first
    return (vec[:, keep_idx] * np.sqrt(lam[keep_idx])).T.copy()


@dataclass(frozen=True, eq=False)
class TxConfig:
    """What the BS radiated in one slot. Rows of ``info_beams`` are w_k, of ``energy_beams`` e_j."""

    slot: int
    time_usec: int
    uas_sysids: tuple[int, ...]
    info_beams: np.ndarray  # (K, Nt) complex
    energy_beams: np.ndarray  # (J, Nt) complex
    total_power_w: float

    def __post_init__(self) -> None:
        w = np.asarray(self.info_beams, dtype=np.complex128)
        e = np.asarray(self.energy_beams, dtype=np.complex128)
        if w.ndim != 2 or e.ndim != 2 or (e.shape[0] and e.shape[1] != w.shape[1]):
            raise MavlinkError(f"beams must be (K, Nt) and (J, Nt) arrays, got {w.shape} and {e.shape}")
        k, nt = w.shape
        if not 1 <= k <= MAX_TX_UAS or len(self.uas_sysids) != k:
            raise MavlinkError(
                f"need 1..{MAX_TX_UAS} information beams with one system id each, got {k} and {len(self.uas_sysids)}"
            )
        if not 1 <= nt <= MAX_TX_ANTENNAS or e.shape[0] > nt:
            raise MavlinkError(
                f"need 1..{MAX_TX_ANTENNAS} antennas and at most Nt energy beams, got Nt={nt}, J={e.shape[0]}"
            )
        if not all(1 <= s <= 255 for s in self.uas_sysids):
            raise MavlinkError(f"system ids must be 1..255, got {self.uas_sysids}")
        object.__setattr__(self, "info_beams", w)
        object.__setattr__(self, "energy_beams", e.reshape(e.shape[0], nt))

    @classmethod
    def from_covariance(
        cls,
        slot: int,
        time_usec: int,
        uas_sysids: tuple[int, ...],
        info_beams: np.ndarray,
        v: np.ndarray,
        rank_rtol: float = 1e-12,
    ) -> TxConfig:
        """From the beams w_k and the energy covariance V; total power = sum ||w_k||^2 + tr V."""
        w = np.asarray(info_beams, dtype=np.complex128)
        e = energy_beams_from_covariance(v, rank_rtol)
        total = float(np.sum(np.abs(w) ** 2) + np.real(np.trace(np.asarray(v))))
        return cls(slot, time_usec, tuple(int(s) for s in uas_sysids), w, e, total)

    @property
    def n_antennas(self) -> int:
        return int(self.info_beams.shape[1])

    def energy_covariance(self) -> np.ndarray:
        """V rebuilt from the energy beams."""
        e = self.energy_beams
        return e.T @ e.conj()

    def beam_of(self, sysid: int) -> int:
        """Index k of the information beam serving system ``sysid``; KeyError if none."""
        try:
            return self.uas_sysids.index(sysid)
        except ValueError:
            raise KeyError(sysid) from None


def tx_config_message_fields(cfg: TxConfig) -> Iterator[tuple[str, dict[str, int | float | Sequence[float]]]]:
    """(message name, keyword fields) of the header then every beam chunk of ``cfg``."""
    nt = cfg.n_antennas
    k = cfg.info_beams.shape[0]
    j = cfg.energy_beams.shape[0]
    sysids = list(cfg.uas_sysids) + [0] * (MAX_TX_UAS - k)
    yield (
        TX_CONFIG,
        {
            "slot": cfg.slot,
            "time_usec": cfg.time_usec,
            "total_power_w": cfg.total_power_w,
            "n_uas": k,
            "n_antennas": nt,
            "n_energy_beams": j,
            "uas_sysid": sysids[:_BASE_SYSIDS],
            "uas_sysid_ext": sysids[_BASE_SYSIDS:],
        },
    )
    stacked = np.concatenate([cfg.info_beams, cfg.energy_beams]).reshape(-1)
    re, im = stacked.real.tolist(), stacked.imag.tolist()
    for start in range(0, stacked.size, BEAM_CHUNK_ENTRIES):
        count = min(BEAM_CHUNK_ENTRIES, stacked.size - start)
        pad = [0.0] * (BEAM_CHUNK_ENTRIES - count)
        yield (
            TX_BEAM,
            {
                "slot": cfg.slot,
                "start": start,
                "count": count,
                "re": re[start : start + count] + pad,
                "im": im[start : start + count] + pad,
            },
        )


class _Pending:
    def __init__(self) -> None:
        self.header: MavMessage | None = None
        self.chunks: dict[int, MavMessage] = {}  # by first entry


class TxConfigAssembler:
    """Reassembles TxConfigs from LAWN_TX_CONFIG / LAWN_TX_BEAM messages in any order.

    ``add`` returns the TxConfig when its slot becomes complete (once per slot). Only the
    ``max_pending`` newest incomplete slots are kept; older ones are dropped and counted.
    A complete configuration whose beams are not all finite, or (with ``max_power_w``) whose
    radiated power ``sum |w_k|^2 + sum |e_j|^2`` exceeds ``max_power_w * (1 + power_rtol)``, is
    refused and counted (``rejected_configs``) *without* closing its slot, so the genuine one
    may still complete it. The default tolerance 1e-5 covers the float32 rounding of the wire
    (each |entry|^2 to 2^-23 relative, so the sum to 1.2e-7) plus the optimiser's feasibility
    tolerance, with margin.
    """

    def __init__(self, max_pending: int = 4, max_power_w: float | None = None, power_rtol: float = 1e-5) -> None:
        self._max_pending = max(1, int(max_pending))
        self._pending: dict[int, _Pending] = {}
        self._done: set[int] = set()
        self._max_power_w = max_power_w
        self._power_rtol = power_rtol
        self.dropped_slots = 0
        self.bad_chunks = 0
        self.rejected_configs = 0

    def add(self, msg: MavMessage) -> TxConfig | None:
        """Feed one decoded message (others are ignored); the completed TxConfig or None."""
        name = msg.get_type()
        if name not in (TX_CONFIG, TX_BEAM):
            return None
        slot = int(msg.slot)
        if slot in self._done:
            return None
        entry = self._pending.get(slot)
        if entry is None:
            entry = self._pending[slot] = _Pending()
            self._evict()
        if name == TX_CONFIG:
            entry.header = msg
        else:
            count, start = int(msg.count), int(msg.start)
            if not 1 <= count <= BEAM_CHUNK_ENTRIES or start % BEAM_CHUNK_ENTRIES:
                self.bad_chunks += 1
                return None
            entry.chunks[start] = msg
        return self._try_complete(slot, entry)

    def _evict(self) -> None:
        while len(self._pending) > self._max_pending:
            oldest = min(self._pending)
            del self._pending[oldest]
            self.dropped_slots += 1
        if len(self._done) > 4 * self._max_pending:
            newest = max(self._done)
            self._done = {s for s in self._done if s > newest - 4 * self._max_pending}

    def _try_complete(self, slot: int, entry: _Pending) -> TxConfig | None:
        head = entry.header
        if head is None:
            return None
        k, nt, j = int(head.n_uas), int(head.n_antennas), int(head.n_energy_beams)
        total = (k + j) * nt
        starts = range(0, total, BEAM_CHUNK_ENTRIES)
        if len(entry.chunks) < len(starts) or any(s not in entry.chunks for s in starts):
            return None  # not all there yet
        re = np.empty(total)
        im = np.empty(total)
        for start in starts:
            chunk = entry.chunks[start]
            count = min(BEAM_CHUNK_ENTRIES, total - start)
            if int(chunk.count) != count:  # does not fit this header: dropped, a right one may still come
                self.bad_chunks += 1
                del entry.chunks[start]
                return None
            re[start : start + count] = chunk.re[:count]
            im[start : start + count] = chunk.im[:count]
        stacked = (re + 1j * im).reshape(k + j, nt)
        del self._pending[slot]
        power_w = float(np.sum(re * re) + np.sum(im * im))  # float64 from the float32 wire values
        if not (math.isfinite(power_w) and math.isfinite(float(head.total_power_w))) or (
            self._max_power_w is not None and power_w > self._max_power_w * (1.0 + self._power_rtol)
        ):
            self.rejected_configs += 1  # the slot stays open: the genuine configuration may still come
            return None
        self._done.add(slot)
        try:
            return TxConfig(
                slot=slot,
                time_usec=int(head.time_usec),
                uas_sysids=tuple(int(s) for s in (list(head.uas_sysid) + list(head.uas_sysid_ext))[:k]),
                info_beams=stacked[:k],
                energy_beams=stacked[k:],
                total_power_w=float(head.total_power_w),
            )
        except MavlinkError:
            self.bad_chunks += 1
            return None


def split_datagrams(frames: Sequence[bytes], max_bytes: int, reserve_last: int = 0) -> list[bytes]:
    """``frames`` packed in order into as few datagrams of at most ``max_bytes`` as fit, the
    last one leaving ``reserve_last`` bytes free (for the slot command sent with it).

    One datagram when they all fit (the default scenario's two frames): the bytes are then
    exactly ``b"".join(frames)``. Frames are never cut, so a lost datagram loses whole chunks."""
    out: list[bytes] = []
    current: list[bytes] = []
    size = 0
    for frame in frames:
        if len(frame) + reserve_last > max_bytes:
            raise MavlinkError(f"a {len(frame)}-byte frame does not fit a {max_bytes}-byte datagram")
        if current and size + len(frame) > max_bytes:
            out.append(b"".join(current))
            current, size = [], 0
        current.append(frame)
        size += len(frame)
    if size + reserve_last > max_bytes and current:  # the command needs room: the last frame moves on
        last = current.pop()
        if current:
            out.append(b"".join(current))
        current = [last]
    out.append(b"".join(current))
    return out
