"""Linearisation of eq. (nonlinear_model) about a reference point (eqs. mata, matb) and its use.

``A`` depends on the reference state AND input (its (theta, v) block carries u-bar);
forward Euler gives ``A~ = I + dt A``, ``B~ = dt B`` (eq. spacestate). The stabilizability
rate of Theorem 1 is ``R_st = sum_i max(0, log2 |lambda_i(A~)|)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from gcs_bs.planner.reference import Reference

__all__ = ["ReferenceRates", "discretise", "jacobians", "stabilizability_rate_bits"]


def jacobians(x_bar: ArrayLike, u_bar: ArrayLike, min_speed_mps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time ``A = df/dx`` (..., 4, 4) and ``B = df/du`` (..., 4, 2) at (x_bar, u_bar).

    Vectorised over leading axes. ``v_bar`` is floored at ``min_speed_mps`` (the model is
    singular at v = 0); with the default 0 these are eqs. (mata), (matb) verbatim.
    """
    x = np.asarray(x_bar, dtype=float)
    u = np.asarray(u_bar, dtype=float)
    th = x[..., 2]
    v = np.maximum(x[..., 3], min_speed_mps) if min_speed_mps > 0.0 else x[..., 3]
    u1, u2 = u[..., 0], u[..., 1]
    c, s = np.cos(th), np.sin(th)
    shape = np.broadcast_shapes(th.shape, u1.shape)
    a = np.zeros(shape + (4, 4))
    a[..., 0, 2] = -v * s
    a[..., 0, 3] = c
    a[..., 1, 2] = v * c
    a[..., 1, 3] = s
    a[..., 2, 2] = (-u1 * c - u2 * s) / v
    a[..., 2, 3] = (u1 * s - u2 * c) / v**2
    a[..., 3, 2] = u2 * c - u1 * s
    b = np.zeros(shape + (4, 2))
    b[..., 2, 0] = -s / v
    b[..., 2, 1] = c / v
    b[..., 3, 0] = c
    b[..., 3, 1] = s
    return a, b


def discretise(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward Euler: ``A~ = I + dt A``, ``B~ = dt B`` (vectorised over leading axes)."""
    return np.eye(a.shape[-1]) + dt_s * a, dt_s * b


def stabilizability_rate_bits(a_tilde: np.ndarray) -> Any:
    """Theorem 1's data-rate floor ``sum max(0, log2 |eig(A~)|)`` in bits per slot (a float;
    for a stack ``(..., n, n)`` an array of one rate per matrix)."""
    a = np.asarray(a_tilde, dtype=float)
    mags = np.abs(np.linalg.eigvals(a))
    with np.errstate(divide="ignore"):
        logs = np.log2(mags)
    rates = np.sum(np.maximum(0.0, logs), axis=-1)
    return float(rates) if a.ndim == 2 else rates


class ReferenceRates:
    """``R_st`` at the reference's point of every slot (Euler ``A~`` at ``state_at(n)``,
    ``input_at(n)``), computed once per reference in one batched call and looked up per slot.

    It is what the MPC and PID report, and a function of the reference alone, so the
    beamforming can use it before the controllers have solved (:mod:`gcs_bs.control.bank`)."""

    def __init__(self, dt_s: float, min_speed_mps: float) -> None:
        self.dt_s, self.min_speed_mps = float(dt_s), float(min_speed_mps)
        self._tables: dict[int, tuple[Reference, np.ndarray]] = {}

    def table(self, reference: Reference) -> np.ndarray:
        """``R_st`` of slots ``0 .. len-1`` (beyond, the last entry holds)."""
        entry = self._tables.get(id(reference))
        if entry is None or entry[0] is not reference:
            n = len(reference)
            u = np.array(reference.u[:n], dtype=float)
            u[n - 1 :] = 0.0  # as ``Reference.input_at``: zero from the last sample on
            a, b = jacobians(reference.state[:n], u, self.min_speed_mps)
            entry = self._tables[id(reference)] = (reference, stabilizability_rate_bits(discretise(a, b, self.dt_s)[0]))
        return entry[1]

    def __call__(self, reference: Reference, slot_index: int) -> float:
        table = self.table(reference)
        return float(table[min(int(slot_index), table.shape[0] - 1)])
