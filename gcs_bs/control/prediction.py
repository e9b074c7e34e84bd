"""Augmented-state prediction (eqs. newspace1, finalste) and the MPC QP of eq. p2-1.

The augmented state is ``x^ = [x~, u~_prev]`` (6), the decision ``Delta U~`` (2 Nc). With a
time-varying linearisation along the reference, ``x^_{j+1} = A^_j x^_j + B^_j du_j`` with
``A^_j = [[A~_j, B~_j], [0, I]]`` and ``B^_j = [B~_j; I]``; the stacked outputs
``Y^ = S x^ + T Delta U~`` (``D = I``) then have ``S`` rows ``D Phi_j`` and ``T`` blocks
``D A^_{j-1} .. A^_{i+1} B^_i`` -- the paper's ``S = [D^, D^A^, .., D^A^^Nc]`` and its
Toeplitz ``T`` when every ``A^_j`` is the same.

The cost (eq. finallqr) is ``ell = dU' (T'Q^T + R^) dU + 2 e'Q^T dU + e'Q^e`` with
``e = S x^``, ``Q^ = blkdiag(Q, .., Q, Qf)``, ``R^ = kron(I_Nc, R)``. As a QP
``1/2 z'Pz + q'z`` that is ``P = 2 (T'Q^T + R^)``, ``q = 2 T'Q^ e`` (the paper's
``H_e = 2 T'Q^T + R^`` drops the 2 on ``R^``; we keep ell itself as the objective).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "augment",
    "cost_maps",
    "cumulative_sum_matrix",
    "prediction_matrices",
    "quadratic_cost",
    "stacked_weights",
]


def augment(a_tilde: np.ndarray, b_tilde: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A^ = [[A~, B~], [0, I]]`` (..., 6, 6) and ``B^ = [B~; I]`` (..., 6, 2) (eq. newspace1)."""
    lead = a_tilde.shape[:-2]
    a_hat = np.zeros(lead + (6, 6))
    a_hat[..., :4, :4] = a_tilde
    a_hat[..., :4, 4:] = b_tilde
    a_hat[..., 4, 4] = 1.0
    a_hat[..., 5, 5] = 1.0
    b_hat = np.zeros(lead + (6, 2))
    b_hat[..., :4, :] = b_tilde
    b_hat[..., 4, 0] = 1.0
    b_hat[..., 5, 1] = 1.0
    return a_hat, b_hat


def prediction_matrices(a_hat: np.ndarray, b_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``S`` (4 Nc + 4, 6) and ``T`` (4 Nc + 4, 2 Nc) of eq. (finalste) for ``A^_j, B^_j``, j < Nc.

    ``a_hat`` is (..., Nc, 6, 6) and ``b_hat`` (..., Nc, 6, 2): one linearisation per horizon
    step (pass the same matrix Nc times for the paper's single ``A_k`` per slot); leading
    axes are a batch of slots, giving ``S`` (..., 4 Nc + 4, 6) and ``T`` (..., 4 Nc + 4, 2 Nc).
    """
    lead, nc = a_hat.shape[:-3], a_hat.shape[-3]
    s = np.zeros(lead + (4 * nc + 4, 6))
    t = np.zeros(lead + (4 * nc + 4, 2 * nc))
    phi = np.broadcast_to(np.eye(6), lead + (6, 6))
    gain = np.zeros(lead + (6, 2 * nc))
    s[..., :4, :] = phi[..., :4, :]
    for j in range(nc):
        phi = a_hat[..., j, :, :] @ phi
        gain[..., :, : 2 * j] = a_hat[..., j, :, :] @ gain[..., :, : 2 * j]
        gain[..., :, 2 * j : 2 * j + 2] = b_hat[..., j, :, :]
        s[..., 4 * (j + 1) : 4 * (j + 2), :] = phi[..., :4, :]
        t[..., 4 * (j + 1) : 4 * (j + 2), :] = gain[..., :4, :]
    return s, t


def cumulative_sum_matrix(nc: int) -> np.ndarray:
    """``C`` with ``(C dU)_j = sum_{i<=j} du_i`` per axis: bounds on u through increments."""
    return np.kron(np.tril(np.ones((nc, nc))), np.eye(2))


def stacked_weights(q: np.ndarray, r: np.ndarray, qf: np.ndarray, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """``Q^ = blkdiag(Q x Nc, Qf)`` (4 Nc + 4 square) and ``R^ = kron(I_Nc, R)`` (2 Nc square)."""
    q_hat = np.zeros((4 * nc + 4, 4 * nc + 4))
    for j in range(nc):
        q_hat[4 * j : 4 * j + 4, 4 * j : 4 * j + 4] = q
    q_hat[4 * nc :, 4 * nc :] = qf
    return q_hat, np.kron(np.eye(nc), r)


def cost_maps(
    s: np.ndarray, t: np.ndarray, q_hat: np.ndarray, r_hat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P, G, H)`` with ``ell(dU) = 1/2 dU'P dU + (G x^)'dU + x^'H x^`` (eq. finallqr), for
    ``S``/``T`` of one slot or a batch of slots (leading axes): the cost as maps of ``x^``."""
    qt = q_hat @ t
    p = 2.0 * (np.swapaxes(t, -1, -2) @ qt + r_hat)
    p = 0.5 * (p + np.swapaxes(p, -1, -2))
    return p, 2.0 * (np.swapaxes(qt, -1, -2) @ s), np.swapaxes(s, -1, -2) @ q_hat @ s


def quadratic_cost(
    s: np.ndarray, t: np.ndarray, x_hat: np.ndarray, q_hat: np.ndarray, r_hat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(P, q, c)`` with ``ell(dU) = 1/2 dU'P dU + q'dU + c`` exactly (eq. finallqr)."""
    p, g, h = cost_maps(s, t, q_hat, r_hat)
    return p, g @ x_hat, float(x_hat @ h @ x_hat)
