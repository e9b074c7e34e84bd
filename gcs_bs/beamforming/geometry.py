"""Exact problem reductions and reconstructions shared by every scheme.

* Noise normalisation (NOTES 5): channels become ``h~_k = h_k sqrt(Pmax / sigma^2)``, powers
  are fractions of Pmax, so ``h~^H W h~`` is an SNR; Clarabel is then accurate.
* Real ULA transform: a ULA steering vector times the phase of its centre element is
  conjugate-centro-symmetric, and the unitary ``Q`` of unitary ESPRIT maps such vectors to
  real ones. ``H_k = h_k h_k^H`` is phase-invariant, so every ``Q^H H_k Q`` is real and the
  real part of any feasible Hermitian ``Q^H W Q`` is feasible with the same value: the SDP
  is exactly a real one.
* Range reduction: every constraint and the objective see W only through ``h_k^H W h_k``;
  compressing W onto ``span{h_k}`` keeps those and lowers the trace, so an optimum lives
  in an ``r = min(K, Nt)`` dimensional subspace: ``W = Q U Y U^T Q^H`` with ``Y`` r x r.
* Rank one without randomisation (NOTES 5) and the closed-form PS ratio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs_bs.beamforming.decision import BeamformingError

__all__ = [
    "ReducedChannels",
    "closed_form_alpha",
    "lift",
    "numerical_rank",
    "rank_one_construction",
    "reduce_channels",
    "unitary_real_transform",
]


def unitary_real_transform(n: int) -> np.ndarray:
    """The unitary ``Q`` (n x n) with ``Q^H b`` real for every ``b`` with ``flip(conj(b)) = b``."""
    m = n // 2
    q = np.zeros((n, n), dtype=complex)
    eye = np.eye(m)
    flip = eye[::-1]
    q[:m, :m] = eye
    q[:m, n - m :] = 1j * eye
    q[n - m :, :m] = flip
    q[n - m :, n - m :] = -1j * flip
    if n % 2:
        q[m, m] = math.sqrt(2.0)
    return q / math.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class ReducedChannels:
    """Channels in normalised, real, range-reduced coordinates.

    ``c`` is ``(K, r)`` real with ``c_k c_k^T`` the reduced ``H~_k``; ``basis`` (Nt x r,
    complex) maps a reduced ``Y`` back: ``W / Pmax = basis Y basis^H``. ``scale`` is
    ``Pmax / sigma^2``.
    """

    c: np.ndarray
    basis: np.ndarray
    scale: float

    @property
    def norms2(self) -> np.ndarray:
        return np.sum(self.c**2, axis=1)


def reduce_channels(h: np.ndarray, pmax_w: float, noise_w: float, q: np.ndarray | None = None) -> ReducedChannels:
    """Normalise, make real and range-reduce the ``(K, Nt)`` ULA channels ``h``
    (``q``: :func:`unitary_real_transform` of Nt, if the caller keeps it)."""
    k, nt = h.shape
    scale = pmax_w / noise_w
    q = unitary_real_transform(nt) if q is None else q
    z = (h @ np.conj(q)) * math.sqrt(scale)  # (K, Nt): row k is (Q^H h~_k)^T
    phase = 0.5 * np.angle(np.sum(z * z, axis=1))
    zr = z * np.exp(-1j * phase)[:, None]
    g = zr.real
    resid = np.linalg.norm(zr.imag, axis=1)
    if np.any(resid > 1e-9 * np.linalg.norm(z, axis=1)):
        raise BeamformingError("channels are not ULA steering vectors: the real transform does not apply")
    r = min(k, nt)
    u, _, _ = np.linalg.svd(g.T, full_matrices=False)  # (Nt, r) orthonormal, spans every g_k
    u = u[:, :r]
    return ReducedChannels(c=g @ u, basis=q @ u, scale=scale)


def lift(y: np.ndarray, red: ReducedChannels, pmax_w: float) -> np.ndarray:
    """Reduced real ``Y`` (..., r, r) to physical complex ``W`` (..., Nt, Nt) in watts."""
    b = red.basis
    return pmax_w * (b @ y @ np.conj(b).T)


def rank_one_construction(
    w_mat: np.ndarray, cov: np.ndarray, h: np.ndarray, served: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact rank-one beams from SDP matrices (NOTES 5): ``w_k = W_k h_k / sqrt(h_k^H W_k h_k)``.

    The remainder ``W_k - w_k w_k^H`` (PSD) moves into the energy covariance, so every
    signal, interference-plus-energy and total power is unchanged; an unserved UAS's whole
    ``W_k`` is energy. ``V'`` is projected onto the PSD cone to remove solver round-off.
    """
    k, nt = h.shape
    w = np.zeros((k, nt), dtype=complex)
    v_new = np.array(cov, dtype=complex)
    for i in range(k):
        wk = w_mat[i]
        wh = wk @ h[i]
        power = float(np.real(np.conj(h[i]) @ wh))
        if served[i] and power > 0.0:
            w[i] = wh / math.sqrt(power)
        v_new = v_new + wk - np.outer(w[i], np.conj(w[i]))
    v_new = 0.5 * (v_new + np.conj(v_new).T)
    vals, vecs = np.linalg.eigh(v_new)
    vals = np.clip(vals, 0.0, None)
    return w, (vecs * vals) @ np.conj(vecs).T


def closed_form_alpha(
    signal: np.ndarray,
    interference_noise: np.ndarray,
    g_min: np.ndarray,
    processing_noise: float,
    alpha_max: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """PS ratios of problem ``p6`` in closed form (NOTES 5) and whether each meets ``g_min``.

    ``SINR(alpha) = alpha S / (alpha I + sigma_p^2)`` rises with alpha and the harvest falls,
    so the optimum is the smallest alpha with ``SINR = g_min``:
    ``alpha* = g_min sigma_p^2 / (S - g_min I)``. It is clipped to ``alpha_max`` (the bound
    ``P^e >= P^e_min`` imposes); when ``S <= g_min I`` or the clip binds, the SINR target is
    out of reach with these beams and ``ok`` is False. ``I`` includes sigma_k^2.
    """
    margin = signal - g_min * interference_noise
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.where(margin > 0.0, g_min * processing_noise / margin, np.inf)
    # alpha* equal to alpha_max up to round-off of the solver (1e-9 relative) counts as met.
    ok = alpha <= alpha_max * (1.0 + 1e-9)
    return np.minimum(alpha, alpha_max), ok


def numerical_rank(mats: np.ndarray, rel_tol: float = 1e-6) -> np.ndarray:
    """Rank of each PSD matrix: eigenvalues above ``rel_tol`` times the largest one."""
    vals = np.linalg.eigvalsh(mats)
    top = np.max(vals, axis=-1, keepdims=True)
    return np.where(top[..., 0] > 0, np.sum(vals > rel_tol * np.maximum(top, 1e-300), axis=-1), 0)
