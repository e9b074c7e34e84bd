"""The vehicle's SWIPT receiver: true channel, true SINR, the FBL decode draw, harvested power.

The vehicle knows what the BS radiated from the channel emulator's side channel
(:class:`~protocol.mavlink.TxConfig`), computes its channel from its TRUE position with the
same formulas the BS uses (``protocol.link``), splits the received power with the PS ratio
of the slot's command and draws the block error with the finite-blocklength error
probability at its true SINR for the block's real coding rate (frame bits / blocklength).

The PS ratio and the code parameters ride in the command frame; the emulator treats them
as known to the receiver before the block (the paper's model: the split is applied to the
block that carries the command), and the draw decides whether the payload, the
acceleration command, is decoded. A slot whose configuration never completed (a side-channel
chunk or datagram lost) is a decode error: SINR 0, eps 1, nothing harvested, flagged
``tx_config_missing`` in the report and the link draw, and counted by the vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.link import (
    beam_signal_interference_w,
    block_error_probability,
    channel_vector,
    harvested_power_w,
    sinr,
)
from protocol.mavlink import SlotCommand, TxConfig
from protocol.scenario import BaseStation, LinkSettings, Uas
from protocol.seeding import decode_uniform

__all__ = ["Receiver", "Reception"]


@dataclass(frozen=True)
class Reception:
    """One slot at the receiver (powers in W, SINR linear)."""

    slot: int
    decoded: bool
    sinr: float
    eps: float
    uniform: float
    rate_bits_per_use: float
    blocklength: int
    signal_power_w: float
    interference_power_w: float
    received_power_w: float
    harvested_power_w: float
    tx_config_missing: bool


class Receiver:
    """Receives the slot's block for one UAS; every draw is seeded by (seed, UAS id, slot)."""

    def __init__(self, bs: BaseStation, uas: Uas, link: LinkSettings, seed: int) -> None:
        self._bs = bs
        self._uas = uas
        self._link = link
        self._seed = int(seed)

    def receive(self, command: SlotCommand, tx: TxConfig | None, position_m: np.ndarray) -> Reception:
        """The outcome of the slot's block at the true ``position_m`` (paper plane, m)."""
        uniform = decode_uniform(self._seed, self._uas.id, command.slot)
        if tx is None:
            return Reception(
                command.slot,
                False,
                0.0,
                1.0,
                uniform,
                command.rate_bits_per_use,
                command.blocklength,
                0.0,
                0.0,
                self._bs.noise_w,
                0.0,
                True,
            )
        h = channel_vector(self._bs, np.asarray(position_m, dtype=float), self._uas.altitude_m)
        beam = tx.uas_sysids.index(self._uas.id) if self._uas.id in tx.uas_sysids else None  # None: all interference
        signal, interference = beam_signal_interference_w(h, tx.info_beams, tx.energy_beams, beam)
        alpha = float(np.clip(command.alpha, 0.0, 1.0))
        noise, proc = self._bs.noise_w, self._bs.processing_noise_w
        g = float(sinr(signal, interference, alpha, noise, proc))
        eps = (
            float(block_error_probability(g, command.rate_bits_per_use, command.blocklength, self._link.fbl_formula))
            if g > 0.0
            else 1.0
        )
        received = signal + interference + noise
        harvested = float(harvested_power_w(self._uas.eh_efficiency, alpha, received))
        return Reception(
            command.slot,
            uniform >= eps,
            g,
            eps,
            uniform,
            command.rate_bits_per_use,
            command.blocklength,
            signal,
            interference,
            received,
            harvested,
            False,
        )
