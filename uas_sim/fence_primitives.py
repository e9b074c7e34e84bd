"""The geofence's open-loop escape manoeuvres, predicted over the whole horizon in one numpy pass.

The closed-loop escapes of :class:`uas_sim.geofence.Geofence` steer away from the zones step
by step, so their prediction is a Python loop over the horizon (50 steps of some hundred small
numpy calls: 3-9 ms a slot). These *primitives* have inputs fixed in advance instead, so every
step of every primitive is one array expression:

* speed: toward a target (the hold speed, the max speed, or the current speed) at the fixed
  along-track rate ``a_s`` (``0.6`` of the largest disc in the actuator box), reached exactly
  (the last step takes the remainder);
* course: a constant turn rate ``omega = f * a_turn / v_ref`` with ``f`` in 0, +-1/3, +-2/3,
  +-1, ``a_turn`` what the disc leaves beside ``a_s`` and ``v_ref`` the largest speed of the
  profile.

The input of step ``k`` is ``a_t t + omega max(v_k, v_min) n`` (tangent ``t``, normal ``n``):
inside the disc, so the box clip never changes it, and the fence's midpoint model flown with it
gives exactly the closed-form speeds, headings and positions computed here (the recursion of
:meth:`Geofence._step` with that input: ``v' = a_t``, ``theta' = omega``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uas_sim.dynamics import VehicleLimits

__all__ = ["EscapePrimitives", "PrimitivePaths"]

_TURN_FRACTIONS = (0.0, 1.0 / 3.0, -1.0 / 3.0, 2.0 / 3.0, -2.0 / 3.0, 1.0, -1.0)
_ALONG_FRACTION = 0.6


@dataclass(frozen=True)
class PrimitivePaths:
    """Every primitive from one state: positions ``(P, n)`` after each step (complex, ``x + i y``),
    the state at the end ``(P, 4)`` and the first input ``(P, 2)``."""

    position_m: np.ndarray
    end_state: np.ndarray
    first_u_mps2: np.ndarray


class EscapePrimitives:
    """The primitive set of one vehicle: speed targets times turn fractions."""

    def __init__(self, limits: VehicleLimits, dt_s: float, hold_speed_mps: float) -> None:
        self.limits = limits
        self.dt_s = dt_s
        a_disc = min(abs(limits.u_min_mps2[0]), abs(limits.u_max_mps2[0]), abs(limits.u_min_mps2[1]))
        a_disc = min(a_disc, abs(limits.u_max_mps2[1]))
        self.a_s = _ALONG_FRACTION * a_disc
        a_turn = float(np.sqrt(max(a_disc * a_disc - self.a_s * self.a_s, 0.0)))
        hold = min(max(hold_speed_mps, limits.min_speed_mps), limits.max_speed_mps)
        # target NaN: keep the current speed (no along-track input, the whole disc for the turn)
        targets = [hold, limits.max_speed_mps, np.nan]
        self._target = np.array([t for t in targets for _ in _TURN_FRACTIONS])
        self._frac = np.array([f for _ in targets for f in _TURN_FRACTIONS])
        self._a_turn = np.where(np.isnan(self._target), a_disc, a_turn)

    #: the few tried first (straight and gently turning, at the current and the hold speed): one
    #: of them is clear for most inputs, and a smaller set is a cheaper pass
    FIRST_ROWS = (14, 0, 15, 16, 1, 2)

    def __len__(self) -> int:
        return int(self._target.shape[0])

    def predict(
        self, state: np.ndarray, wind_mps: np.ndarray, steps: int, rows: np.ndarray | None = None
    ) -> PrimitivePaths:
        """The primitives (``rows`` of the set, default all) flown ``steps`` slots from ``state``
        ``[x, y, theta, v]`` in a constant wind."""
        lim, h = self.limits, self.dt_s
        x, y, th0, v0 = (float(a) for a in state)
        sel = slice(None) if rows is None else rows
        target, frac, a_turn = self._target[sel], self._frac[sel], self._a_turn[sel]
        count = target.shape[0]
        target = np.where(np.isnan(target), v0, target)
        k = np.arange(steps + 1, dtype=float)
        reach = k[None, :] * (h * self.a_s)
        v = v0 + np.clip((target - v0)[:, None], -reach, reach)  # (P, steps + 1): speed at each step start
        v_ref = np.maximum(np.maximum(target, v0), lim.min_speed_mps)
        omega = frac * a_turn / v_ref
        th = th0 + (h * omega)[:, None] * k[None, :]
        th_m = th[:, :-1] + (0.5 * h * omega)[:, None]
        v_m = 0.5 * (v[:, :-1] + v[:, 1:])
        vel = v_m * np.exp(1j * th_m) + complex(wind_mps[0], wind_mps[1])
        pos = complex(x, y) + h * np.cumsum(vel, axis=1)
        end_p = pos[:, -1] if steps else np.full(count, complex(x, y))
        end = np.stack([end_p.real, end_p.imag, th[:, -1], v[:, -1]], axis=1)
        a_t = (v[:, 1] - v[:, 0]) / h if steps else np.zeros(count)
        a_n = omega * max(v0, lim.min_speed_mps)
        c, s = np.cos(th0), np.sin(th0)
        first = np.stack([a_t * c - a_n * s, a_t * s + a_n * c], axis=1)
        return PrimitivePaths(pos, end, first)
