"""The reference-only part of every slot's MPC QP, computed for a block of slots at once.

With the linearisation along the reference (:mod:`gcs_bs.control.linearise`), the prediction
matrices ``S, T`` of slot ``n``, the Hessian ``P = 2 (T'Q^T + R^)`` and the maps from the
augmented state to the linear cost, the constant and the unconstrained minimiser depend on
the reference window at ``n`` only, never on the estimate. So they are computed with batched
numpy for :data:`BLOCK_SLOTS` consecutive slots at a time (the reference is known before the
flight, as in any LTV-MPC along a planned path), and a slot's step is left with matrix-vector
products in ``x^``. Memory stays bounded: only the most recent blocks are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs_bs.control.linearise import discretise, jacobians
from gcs_bs.control.prediction import augment, cost_maps, prediction_matrices
from gcs_bs.planner.reference import Reference

__all__ = ["BLOCK_SLOTS", "GroundFrameModels", "HorizonModel", "HorizonModels"]

#: slots per computed block (a block of Nc = 10 holds ~1.4 MB; two are kept per reference)
BLOCK_SLOTS = 32


@dataclass(frozen=True, eq=False)
class HorizonModel:
    """One slot's reference-only QP data: ``e = s x^``, ``q = g x^``, ``const = x^' h x^``,
    the unconstrained minimiser ``dU = k_free x^``; ``states``/``u_ref`` is the window.
    ``ground_frame``: the error state is ``[p - p_ref, v_ground - v_ref]`` (vectors) of the
    exact double integrator (:class:`GroundFrameModels`), not the paper's ``x - x_ref``."""

    states: np.ndarray
    u_ref: np.ndarray
    s: np.ndarray
    t: np.ndarray
    p: np.ndarray
    g: np.ndarray
    h: np.ndarray
    k_free: np.ndarray
    ground_frame: bool = False


def _windows(reference: Reference, slots: np.ndarray, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference states and inputs of the windows ``n .. n + nc`` of every slot (Reference.window)."""
    idx = slots[:, None] + np.arange(nc + 1)[None, :]
    last = len(reference) - 1
    states = reference.state[np.minimum(idx, last)]
    u_ref = reference.u[np.minimum(idx, last)]
    u_ref[idx >= last] = 0.0
    return states, u_ref


class GroundFrameModels:
    """The MPC's recovery model: the exact ground-frame double integrator ``p'' = u``.

    Eq. (nonlinear_model) with the acceleration input is ``d/dt (v e_theta) = u``, so with the
    state ``[p, v_ground]`` (vectors) the prediction is linear and the same at every slot,
    whatever the heading error: unlike the linearisation along the reference, it cannot turn
    a reversal (heading error near pi) into a runaway. ``S, T`` and the cost maps are computed
    once (Euler, as :func:`gcs_bs.control.linearise.discretise`); a slot only reads its window.
    """

    def __init__(self, horizon: int, dt_s: float, q_hat: np.ndarray, r_hat: np.ndarray) -> None:
        self.horizon = int(horizon)
        a = np.zeros((self.horizon, 4, 4))
        a[:, 0, 2] = a[:, 1, 3] = 1.0
        b = np.zeros((self.horizon, 4, 2))
        b[:, 2, 0] = b[:, 3, 1] = 1.0
        self._s, self._t = prediction_matrices(*augment(*discretise(a, b, float(dt_s))))
        self._p, self._g, self._h = cost_maps(self._s, self._t, q_hat, r_hat)
        self._k_free = -np.linalg.solve(self._p, self._g)

    def model(self, reference: Reference, n: int) -> HorizonModel:
        """Slot ``n``'s model along ``reference`` (window from the reference, matrices shared)."""
        states, u_ref = _windows(reference, np.array([int(n)]), self.horizon)
        return HorizonModel(states[0], u_ref[0], self._s, self._t, self._p, self._g, self._h, self._k_free, True)


@dataclass(frozen=True, eq=False)
class _Block:
    reference: Reference
    first: int
    stacked: HorizonModel  # every field with a leading axis of BLOCK_SLOTS slots


class HorizonModels:
    """``model(reference, n)``: slot ``n``'s :class:`HorizonModel`, from a cached block."""

    def __init__(
        self,
        horizon: int,
        dt_s: float,
        min_speed_mps: float,
        q_hat: np.ndarray,
        r_hat: np.ndarray,
        time_varying: bool = True,
        keep_blocks: int = 2,
    ) -> None:
        self.horizon, self.dt_s, self.min_speed_mps = int(horizon), float(dt_s), float(min_speed_mps)
        self.q_hat, self.r_hat = q_hat, r_hat
        self.time_varying = bool(time_varying)
        self.keep_blocks = max(1, int(keep_blocks))
        self._blocks: list[_Block] = []

    def model(self, reference: Reference, n: int) -> HorizonModel:
        """The model of slot ``n`` along ``reference`` (a block is computed on first use)."""
        first = (int(n) // BLOCK_SLOTS) * BLOCK_SLOTS
        block = next((b for b in self._blocks if b.reference is reference and b.first == first), None)
        if block is None:
            block = self._compute(reference, first)
            self._blocks = [block, *self._blocks][: self.keep_blocks]
        i, d = int(n) - first, block.stacked
        return HorizonModel(d.states[i], d.u_ref[i], d.s[i], d.t[i], d.p[i], d.g[i], d.h[i], d.k_free[i])

    def _compute(self, reference: Reference, first: int) -> _Block:
        nc = self.horizon
        states, u_ref = _windows(reference, first + np.arange(BLOCK_SLOTS), nc)
        if self.time_varying:
            lin_x, lin_u = states[:, :nc], u_ref[:, :nc]
        else:
            lin_x, lin_u = np.repeat(states[:, :1], nc, 1), np.repeat(u_ref[:, :1], nc, 1)
        a, b = jacobians(lin_x, lin_u, self.min_speed_mps)
        s, t = prediction_matrices(*augment(*discretise(a, b, self.dt_s)))
        p, g, h = cost_maps(s, t, self.q_hat, self.r_hat)
        k_free = -np.linalg.solve(p, g)
        return _Block(reference, first, HorizonModel(states, u_ref, s, t, p, g, h, k_free))
