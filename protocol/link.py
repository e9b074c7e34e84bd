"""SWIPT downlink physics (paper Sections II-B and III), shared by the BS and the vehicles.

Pure, vectorised numpy functions. The BS uses them to predict each UAS's link from its
position estimate; the vehicle simulator uses the same formulas with its TRUE position and
the radiated configuration ``(w, V, alpha)`` to compute its true SINR.

Conventions: ``w`` is ``(K, Nt)`` complex (row k is UAS k's beam, ``|w_k|^2`` in watts),
``V`` is the ``(Nt, Nt)`` energy-signal covariance in watts, ``h`` is ``(K, Nt)`` complex
(row k is UAS k's channel, eq. ``channelgain``). Received powers follow eq. ``eq6``:
``P^r_k = sum_j |h_k^H w_j|^2 + h_k^H V h_k + sigma_k^2``.

Finite blocklength (NOTES 1): the normal approximation in bits per channel use is
``R = log2(1+g) - sqrt(V(g)/l) Qinv(eps) log2(e)`` with ``V(g) = 1 - (1+g)^-2``
(``formula="correct"``); the paper's eq. ``fblca`` drops ``log2(e)`` (``formula="paper"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr, ndtri

from protocol.errors import ProtocolError
from protocol.scenario import BaseStation

__all__ = [
    "FBL_FORMULAS",
    "LOG2_E",
    "FblFormula",
    "LinkState",
    "SinrThresholds",
    "aod_rad",
    "beam_powers_w",
    "beam_signal_interference_w",
    "block_error_probability",
    "channel_matrix",
    "channel_vector",
    "evaluate_downlink",
    "fbl_dispersion",
    "fbl_factor",
    "fbl_rate",
    "harvested_power_w",
    "received_power_w",
    "required_rate",
    "signal_interference_w",
    "sinr",
    "sinr_threshold",
    "steering_vector",
]

FblFormula = Literal["correct", "paper"]
#: The FBL formulas :func:`fbl_factor` knows.
FBL_FORMULAS: tuple[str, ...] = ("correct", "paper")

#: log2(e): converts nats to bits; the factor the paper's eq. ``fblca`` leaves out.
LOG2_E: float = 1.0 / math.log(2.0)


def aod_rad(bs: BaseStation, position_m: ArrayLike, altitude_m: ArrayLike) -> np.ndarray:
    """AoD phi from the BS to each UAS: ``arccos((H_k - H_g) / distance)`` (text after eq. ``steering``).

    ``position_m`` is ``(..., 2)`` (paper plane), ``altitude_m`` broadcasts against ``(...)``.
    """
    pos = np.asarray(position_m, dtype=float)
    dz = np.asarray(altitude_m, dtype=float) - bs.height_m
    dxy2 = np.sum((pos - np.asarray(bs.position_m, dtype=float)) ** 2, axis=-1)
    dist = np.sqrt(dxy2 + dz**2)
    return np.arccos(np.clip(dz / dist, -1.0, 1.0))


def steering_vector(n_antennas: int, spacing_wavelengths: float, aod: ArrayLike) -> np.ndarray:
    """ULA steering vector(s) of eq. ``steering``: ``a_n = exp(j 2 pi (d/lambda) n cos phi)``.

    Returns ``(..., n_antennas)`` complex for ``aod`` of shape ``(...)``.
    """
    phi = np.asarray(aod, dtype=float)[..., None]
    n = np.arange(n_antennas, dtype=float)
    return np.exp(1j * 2.0 * math.pi * spacing_wavelengths * n * np.cos(phi))


def channel_matrix(bs: BaseStation, position_m: ArrayLike, altitude_m: ArrayLike) -> np.ndarray:
    """LoS channels of eq. ``channelgain`` for every UAS: ``(K, Nt)`` complex from ``(K, 2)`` positions."""
    pos = np.atleast_2d(np.asarray(position_m, dtype=float))
    alt = np.broadcast_to(np.asarray(altitude_m, dtype=float), pos.shape[:-1])
    dz = alt - bs.height_m
    dist2 = np.sum((pos - np.asarray(bs.position_m, dtype=float)) ** 2, axis=-1) + dz**2
    gain = np.sqrt(bs.beta0 / dist2)
    return gain[..., None] * steering_vector(bs.n_antennas, bs.spacing_wavelengths, aod_rad(bs, pos, alt))


def channel_vector(bs: BaseStation, position_m: ArrayLike, altitude_m: float) -> np.ndarray:
    """LoS channel of one UAS at ``position_m`` (x, y) and ``altitude_m``: ``(Nt,)`` complex.

    A row of :func:`channel_matrix` (equal to round-off), with scalar arithmetic for the
    geometry (a vehicle evaluates its own channel every slot)."""
    x, y = (float(v) for v in np.asarray(position_m, dtype=float).reshape(2))
    dx, dy, dz = x - float(bs.position_m[0]), y - float(bs.position_m[1]), float(altitude_m) - bs.height_m
    dist2 = dx * dx + dy * dy + dz * dz
    cos_aod = min(1.0, max(-1.0, dz / math.sqrt(dist2)))  # cos of the AoD from the vertical
    n = np.arange(bs.n_antennas, dtype=float)
    return math.sqrt(bs.beta0 / dist2) * np.exp(1j * 2.0 * math.pi * bs.spacing_wavelengths * n * cos_aod)


def _gram(h: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``|h_k^H w_j|^2`` as a ``(K_h, K_w)`` array."""
    return np.abs(np.conj(np.atleast_2d(h)) @ np.atleast_2d(w).T) ** 2


def _energy(h: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``h_k^H V h_k`` for every row of ``h`` (real, clipped at 0 against round-off)."""
    h2 = np.atleast_2d(h)
    return np.maximum(np.real(np.einsum("ki,ij,kj->k", np.conj(h2), cov, h2)), 0.0)


def signal_interference_w(w: np.ndarray, cov: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per UAS ``S_k = |h_k^H w_k|^2`` and ``I_k = sum_{j!=k} |h_k^H w_j|^2 + h_k^H V h_k`` (no noise), W."""
    gram = _gram(h, w)
    signal = np.diag(gram).copy()
    return signal, _interference(gram.sum(axis=1), signal, _energy(h, cov))


def _interference(
    beams_w: np.ndarray | float, signal_w: np.ndarray | float, energy_w: np.ndarray | float
) -> np.ndarray:
    """Everything received but the own stream: all beams, less the signal, plus the energy signal."""
    return np.asarray(beams_w) - signal_w + energy_w


def beam_powers_w(h: np.ndarray, beams: np.ndarray) -> np.ndarray:
    """``|h_k^H b_j|^2`` for every channel row k and beam row j: ``(K_h, J)``, W.

    For energy beams ``e_j`` with ``V = sum_j e_j e_j^H`` a row's sum is ``h_k^H V h_k``
    (how the side channel carries V, :mod:`protocol.mavlink.txconfig`)."""
    return _gram(h, np.asarray(beams).reshape(-1, np.shape(h)[-1]))


def beam_signal_interference_w(
    h: np.ndarray, info_beams: np.ndarray, energy_beams: np.ndarray, beam: int | None
) -> tuple[float, float]:
    """One receiver with channel ``h`` (Nt,) under information beams ``w_j`` and energy beams ``e_j``:
    ``S = |h^H w_beam|^2`` and ``I = sum_{j != beam} |h^H w_j|^2 + sum_j |h^H e_j|^2`` (no noise), W.

    ``beam`` None: no stream for this receiver, everything radiated is interference (S = 0).
    What a vehicle computes from the side channel's beams at its true channel; the same
    quantities as :func:`signal_interference_w` at the BS."""
    info = beam_powers_w(h, info_beams)[0]
    energy = float(np.sum(beam_powers_w(h, energy_beams)))
    signal = 0.0 if beam is None else float(info[beam])
    return signal, float(_interference(np.sum(info), signal, energy))


def received_power_w(w: np.ndarray, cov: np.ndarray, h: np.ndarray, noise_w: float = 0.0) -> np.ndarray:
    """Received RF power of eq. ``eq6`` for every row of ``h``: all beams, the energy signal and noise."""
    return _gram(h, w).sum(axis=1) + _energy(h, cov) + noise_w


def sinr(
    signal_w: ArrayLike, interference_w: ArrayLike, alpha: ArrayLike, noise_w: float, processing_noise_w: float
) -> np.ndarray:
    """SINR after power splitting: ``alpha S / (alpha (I + sigma^2) + sigma_p^2)`` (Section II-B)."""
    a = np.asarray(alpha, dtype=float)
    return a * np.asarray(signal_w) / (a * (np.asarray(interference_w) + noise_w) + processing_noise_w)


def harvested_power_w(eta: ArrayLike, alpha: ArrayLike, p_r_w: ArrayLike) -> np.ndarray:
    """Linear EH model: ``P^e = eta (1 - alpha) P^r``."""
    return np.asarray(eta, dtype=float) * (1.0 - np.asarray(alpha, dtype=float)) * np.asarray(p_r_w, dtype=float)


def fbl_dispersion(g: ArrayLike) -> np.ndarray:
    """Channel dispersion ``V(g) = 1 - (1+g)^-2`` (nats^2 in the correct normal approximation)."""
    return 1.0 - (1.0 + np.asarray(g, dtype=float)) ** -2


def fbl_factor(formula: str) -> float:
    """The factor on the dispersion term of ``formula``: ``log2(e)`` (``"correct"``) or 1 (``"paper"``)."""
    if formula == "correct":
        return LOG2_E
    if formula == "paper":
        return 1.0
    raise ProtocolError(f"unknown FBL formula {formula!r} (use 'correct' or 'paper')")


def fbl_rate(g: ArrayLike, blocklength: int, eps: float, formula: FblFormula = "correct") -> np.ndarray:
    """FBL rate in bits per channel use at SINR ``g`` (may be negative at small ``g``)."""
    factor = fbl_factor(formula)
    gg = np.asarray(g, dtype=float)
    return np.log2(1.0 + gg) - np.sqrt(fbl_dispersion(gg) / blocklength) * ndtri(1.0 - eps) * factor


def block_error_probability(
    g: ArrayLike, rate_bits: ArrayLike, blocklength: int, formula: FblFormula = "correct"
) -> np.ndarray:
    """Block error probability at SINR ``g`` and rate ``rate_bits``: the FBL relation solved for eps.

    Correct form: ``eps = Q((ln(1+g) - R ln 2) sqrt(l / V))``; the paper's literal form is
    ``eps = Q((log2(1+g) - R) sqrt(l / V))``. At ``g = 0`` the error probability is 1.
    """
    factor = fbl_factor(formula)
    gg = np.asarray(g, dtype=float)
    disp = fbl_dispersion(gg)
    margin_bits = np.log2(1.0 + gg) - np.asarray(rate_bits, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        arg = margin_bits / factor * np.sqrt(blocklength / disp)
    arg = np.where(disp > 0.0, arg, -np.inf)
    return ndtr(-arg)


def sinr_threshold(rate_req: float, blocklength: int, eps: float, formula: FblFormula = "correct") -> float:
    """``g_min``: the unique root of ``fbl_rate(g) = rate_req`` above the minimum of ``fbl_rate``.

    ``fbl_rate`` falls from 0 at ``g = 0`` to a negative minimum, then rises without bound
    (NOTES 1), so for ``rate_req >= 0`` the set ``fbl_rate(g) >= rate_req`` (g > 0) is
    exactly ``g >= g_min``. Found by bracketing (brentq) to full double precision. For many
    rates at one code, :class:`SinrThresholds` finds the minimum once.
    """
    return SinrThresholds(blocklength, eps, formula)(rate_req)


class SinrThresholds:
    """:func:`sinr_threshold` for one ``(blocklength, eps, formula)`` and many rates: the
    minimum of ``fbl_rate`` (the bracket's lower end) is found once, and the last
    ``max_cached`` thresholds are kept (rates repeat: ``D / l`` sets most slots' ``R_req``)."""

    def __init__(self, blocklength: int, eps: float, formula: FblFormula = "correct", max_cached: int = 1024) -> None:
        fbl_factor(formula)
        self.blocklength, self.eps, self.formula = int(blocklength), float(eps), formula
        self.max_cached = max(0, int(max_cached))
        self._cache: dict[float, float] = {}
        from scipy.optimize import minimize_scalar  # here: a vehicle process never needs scipy.optimize (start-up)

        # Minimum of the rate on a log-scale in g (unimodal there); every root lies above it.
        res = minimize_scalar(
            lambda s: float(fbl_rate(math.exp(s), self.blocklength, self.eps, formula)),
            bounds=(-40.0, 10.0),
            method="bounded",
            options={"xatol": 1e-10},
        )
        self.minimum_sinr = math.exp(float(res.x))

    def __call__(self, rate_req: float) -> float:
        """``g_min`` of ``rate_req`` (bits per channel use)."""
        if not rate_req >= 0.0 or not math.isfinite(rate_req):
            raise ProtocolError(f"required rate must be a finite number >= 0, got {rate_req!r}")
        key = float(rate_req)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        g = self._root(key)
        if self.max_cached:
            if len(self._cache) >= self.max_cached:  # oldest first out (dicts keep insertion order)
                del self._cache[next(iter(self._cache))]
            self._cache[key] = g
        return g

    def _root(self, rate_req: float) -> float:
        from scipy.optimize import brentq

        n, eps, formula = self.blocklength, self.eps, self.formula

        def lhs(g: float) -> float:
            return float(fbl_rate(g, n, eps, formula)) - rate_req

        lo = self.minimum_sinr
        hi = max(2.0 * lo, 1.0)
        while lhs(hi) <= 0.0:
            hi *= 2.0
            if hi > 1e300:
                raise ProtocolError(f"no SINR reaches rate {rate_req:g} bit/use")
        if lhs(lo) >= 0.0:  # only when rate_req == 0 and the rate never dips (cannot happen for l finite)
            return lo
        return float(brentq(lhs, lo, hi, xtol=1e-15, rtol=4.0 * np.finfo(float).eps, maxiter=200))


def required_rate(r_st: float, frame_bits: int, blocklength: int, se_threshold: float) -> float:
    """``R_req = max(R_st, D / l, SE threshold)`` in bits per channel use (NOTES 2)."""
    if frame_bits < 0 or blocklength < 1:
        raise ProtocolError(f"frame_bits must be >= 0 and blocklength >= 1, got {frame_bits}, {blocklength}")
    return float(max(r_st, frame_bits / blocklength, se_threshold))


@dataclass(frozen=True, eq=False)
class LinkState:
    """Per-UAS downlink quantities for one slot, arrays of shape ``(K,)`` (powers in W)."""

    signal_w: np.ndarray
    interference_w: np.ndarray
    received_w: np.ndarray
    sinr: np.ndarray
    rate_bits: np.ndarray
    block_error: np.ndarray
    harvested_w: np.ndarray


def evaluate_downlink(
    bs: BaseStation,
    position_m: ArrayLike,
    altitude_m: ArrayLike,
    w: np.ndarray,
    cov: np.ndarray,
    alpha: ArrayLike,
    eta: ArrayLike,
    blocklength: int,
    eps: float,
    rate_req: ArrayLike,
    formula: FblFormula = "correct",
) -> LinkState:
    """Everything a receiver sees for a radiated ``(w, V)`` and split ``alpha`` at the given positions.

    ``rate_bits`` is the FBL rate at target ``eps``; ``block_error`` is the error
    probability of a block sent at ``rate_req`` (what decides whether a command decodes).
    """
    h = channel_matrix(bs, position_m, altitude_m)
    s, i = signal_interference_w(w, cov, h)
    g = sinr(s, i, alpha, bs.noise_w, bs.processing_noise_w)
    p_r = s + i + bs.noise_w
    return LinkState(
        signal_w=s,
        interference_w=i,
        received_w=p_r,
        sinr=g,
        rate_bits=fbl_rate(g, blocklength, eps, formula),
        block_error=block_error_probability(g, np.broadcast_to(rate_req, g.shape), blocklength, formula),
        harvested_w=harvested_power_w(eta, alpha, p_r),
    )
