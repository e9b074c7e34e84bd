"""NFZ keep-out half-planes on the predicted positions, tightened for wind and model error.

Rows (beyond the paper; ``control.keep_out``). For NFZ m and horizon step j the circle of
radius ``r_mj = radius_m + delta_mj`` around the NFZ centre at time ``t_{n+j}`` is replaced
by its tangent half-plane at the point closest to the predicted position ``p^_j``:
``n_mj . p_j >= n_mj . c_m(t_{n+j}) + r_mj``, ``n_mj = (p^_j - c) / |p^_j - c|``. The circle
is convex, so the half-plane contains it: every point meeting the row is outside the
tightened circle.

The positions are predicted EXACTLY for the truth model, not by the paper's linearisation:
with ``u`` the planar acceleration, eq. (nonlinear_model) gives ``d/dt (v [cos, sin]) = u``
(``v' = u . e_theta``, ``v omega = u . e_theta-perp``), so in the ground frame the vehicle is
a double integrator ``p'' = u + w'`` (``w`` the wind, added to the ground velocity). From the
reported position and ground velocity (the estimate's course and ground speed) and the
inputs held over each slot, ``p_j = p_0 + j dt v_0 + dt^2 sum_{i<j} (j - i - 1/2) u_i``
(:func:`double_integrator_matrix`), linear in the decision; no linearisation error enters
the rows however far the vehicle is from its reference.

Tube / constraint tightening (``delta_mj``, :func:`tightening_m`). What the exact prediction
leaves out, bounded per step j (the numbers for the default scenario, dt = 0.1 s):

* wind change over the horizon. The wind is the scenario's steady mean (already in the
  reported ground velocity, so it does not move the prediction) plus an Ornstein-Uhlenbeck
  gust per axis (``sigma = wind.gust_sigma_mps`` = 0.6 m/s, ``tau = wind.gust_tau_s`` = 3 s),
  held over each slot: the deviation is ``dt sum_{i=1}^{j-1} (w_i - w_0)``, Gaussian, with
  ``Cov(w_i - w_0, w_k - w_0) = sigma^2 (1 - a^i - a^k + a^|i-k|)``, ``a = exp(-dt/tau)``.
  Its standard deviation along any normal is 0.083 m at j = 5, 0.247 m at j = 10, 0.686 m at
  j = 20; the rows take ``k_sigma`` = 3 of it (a one-sided exceedance ~1.3e-3 per row), i.e.
  0.25 / 0.74 / 2.06 m;
* the speed envelope, the one mismatch of the double integrator: the truth keeps the
  airspeed in ``[min_speed, max_speed]``. Inside it the prediction is exact; a plan that
  brakes through ``min_speed`` (1 m/s) is flown at >= 1 m/s, so the flown point runs ahead
  of the plan by about ``min_speed * j dt`` at most (0.5 m at j = 5, 1.0 m at j = 10; an
  estimate, not a proof: the floor also turns the flown heading). The
  plan's speed is not constrained above; it never reaches 16 m/s near a zone here (the
  references fly at <= 13.5 m/s), and the closed loop re-plans every slot from the truth.

So ``delta_mj = clip(3 sigma_j + min_speed j dt, margin_m / 2, margin_m)``: at least half
the margin (today's rows), never the whole margin (the planner's reference keeps radius +
margin and must stay feasible). Within Nc = 10 the tube is at most 1.74 m < 2.5 m, so those
rows are those of radius + margin / 2. The deviation is what the closed loop must absorb
within one horizon: every slot re-plans from the reported state, so it does not accumulate.

Look-ahead past the horizon (``MpcOptions.keep_out_extra_steps``, default 10 slots). A 1 s
horizon sees a zone only when braking no longer helps: at 10 m/s with the 4 m/s^2 box and
the 1 m/s^2-per-slot increment box, stopping the inward speed takes ~3 s and ~16 m (0.4 s
of ramp to full braking, then 2.5 s). So the
rows continue to j = Nc + 10 with the plan's last input held (a backup manoeuvre: held
outward acceleration only diverges, and a held centripetal input stays outside the circle
it turns on, the parabola lying outside its osculating circle). Their tube is the same
formula, 2.86 m at j = 15 and 4.06 m at j = 20 (clipped to the margin). These rows only
shape the plan; "infeasible" looks at the first Nc steps.

Rows are soft (one slack per NFZ, large L1 penalty) so the QP always solves; a plan that
crosses a row of its first Nc steps by more than that row's tube may enter the NFZ itself,
which the MPC then treats as infeasible and does not fly: it brakes and turns away
(:meth:`KeepOutZones.escape_direction`). An NFZ is "reachable" when some predicted point is
within ``reach_m`` of its tightened circle; the MPC keeps a fixed number of keep-out slots
filled with the nearest reachable NFZs, so the QP stays small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.scenario import Nfz, NfzSet, Scenario, WindSettings

__all__ = [
    "K_SIGMA",
    "HalfPlanes",
    "KeepOutZones",
    "double_integrator_matrix",
    "gust_displacement_sigma_m",
    "tightening_m",
]

#: standard deviations of the gust displacement the rows hold (one-sided ~1.3e-3 per row)
K_SIGMA = 3.0

_FALLBACK_NORMAL = np.array([1.0, 0.0])
_FALLBACK_NORMAL.setflags(write=False)


def gust_displacement_sigma_m(sigma_mps: float, tau_s: float, dt_s: float, nc: int) -> np.ndarray:
    """Std (m) of the position deviation ``dt sum_{i=1}^{j-1} (w_i - w_0)`` along one axis, j = 1..nc."""
    a = math.exp(-dt_s / tau_s)
    i = np.arange(1, nc)
    cov = sigma_mps**2 * (1.0 - a ** i[:, None] - a ** i[None, :] + a ** np.abs(i[:, None] - i[None, :]))
    csum = np.concatenate(([0.0], [cov[:k, :k].sum() for k in range(1, nc)]))
    return dt_s * np.sqrt(np.maximum(csum, 0.0))


def tightening_m(margins_m: np.ndarray, wind: WindSettings, dt_s: float, nc: int, min_speed_mps: float) -> np.ndarray:
    """``delta`` (M, nc): the tube of the module docstring, clipped to [margin / 2, margin] per NFZ."""
    j = np.arange(1, nc + 1)
    tube = (
        K_SIGMA * gust_displacement_sigma_m(wind.gust_sigma_mps, wind.gust_tau_s, dt_s, nc) + min_speed_mps * j * dt_s
    )
    margins = np.asarray(margins_m, float)[:, None]
    return np.clip(tube[None, :], 0.5 * margins, margins)


def double_integrator_matrix(nk: int, dt_s: float, nc: int | None = None) -> np.ndarray:
    """``D`` (2 nk, 2 nc): ``p_j - p_0 - j dt v_0 = (D u)_j``, j = 1..nk, for inputs ``u_0..u_{nc-1}``
    held a slot each and ``u_{nc-1}`` held from then on (``nc`` defaults to ``nk``)."""
    nc = nk if nc is None else int(nc)
    j = np.arange(1, nk + 1)[:, None]
    i = np.arange(nk)[None, :]
    w = np.where(i < j, dt_s * dt_s * (j - i - 0.5), 0.0)
    folded = w[:, :nc].copy()
    folded[:, nc - 1] += w[:, nc:].sum(axis=1)
    return np.kron(folded, np.eye(2))


@dataclass(frozen=True, eq=False)
class HalfPlanes:
    """Rows ``normal[m, j] . p_j >= offset_m[m, j]`` for j = 1..Nc; ``active[m]`` per NFZ.

    ``gap_m[m]`` is the smallest distance of a predicted point to NFZ m's tightened circle.
    """

    normal: np.ndarray
    offset_m: np.ndarray
    active: np.ndarray
    gap_m: np.ndarray


@dataclass(frozen=True, eq=False)
class KeepOutZones:
    """The scenario's NFZs (their motion is protocol's :class:`NfzSet`) and the tightened radii (M, Nc)."""

    zones: NfzSet
    radius_eff_m: np.ndarray

    @classmethod
    def from_nfz(
        cls, zones: tuple[Nfz, ...], wind: WindSettings, dt_s: float, nc: int, min_speed_mps: float
    ) -> KeepOutZones:
        """Arrays for ``zones`` with ``r_mj = radius_m + delta_mj`` (:func:`tightening_m`)."""
        nfz = NfzSet.of(zones)
        delta = tightening_m(nfz.margin_m, wind, dt_s, nc, min_speed_mps)
        return cls(nfz, nfz.radius_m[:, None] + delta)

    @classmethod
    def for_scenario(cls, scenario: Scenario, steps: int) -> KeepOutZones:
        """The scenario's NFZs with the tube of its wind and control settings over ``steps`` slots."""
        c = scenario.control
        return cls.from_nfz(scenario.nfz, scenario.wind, c.dt_s, steps, c.min_speed_mps)

    def __len__(self) -> int:
        return int(self.radius_eff_m.shape[0])

    @property
    def tube_m(self) -> np.ndarray:
        """The tightening ``delta`` (M, steps): how far a row may be crossed before the NFZ itself."""
        return self.radius_eff_m - self.zones.radius_m[:, None]

    def centres_at(self, t_s: np.ndarray) -> np.ndarray:
        """Centres (M, len(t), 2) at times ``t_s``."""
        return np.swapaxes(self.zones.centres_at(np.asarray(t_s, float)), 0, 1)

    def half_planes(self, predicted_xy_m: np.ndarray, t_s: np.ndarray, reach_m: float) -> HalfPlanes:
        """Tangent half-planes at the points closest to ``predicted_xy_m`` (Nc, 2) at ``t_s`` (Nc)."""
        centres = self.centres_at(t_s)
        delta = predicted_xy_m[None, :, :] - centres
        dist = np.sqrt(np.square(delta).sum(axis=-1))
        far = dist > 1e-9
        # a predicted point on a centre has no closest direction: any unit normal does (x)
        normal = np.where(far[..., None], delta / np.where(far, dist, 1.0)[..., None], _FALLBACK_NORMAL)
        offset = (normal * centres).sum(axis=-1) + self.radius_eff_m
        gap = (dist - self.radius_eff_m).min(axis=1, initial=np.inf)
        return HalfPlanes(normal, offset, gap <= reach_m, gap)

    def escape_direction(self, position_m: np.ndarray, velocity_mps: np.ndarray, t_s: float) -> np.ndarray:
        """Unit vector to accelerate along to leave the most threatening NFZ (zeros with none).

        The threat is the NFZ with the smallest clearance (physical radius) left after one
        second of the current closing speed (relative to the zone's own motion). Accelerating
        along its outward normal is what keeps a double integrator farthest from a centre:
        ``r'' = u_r + v_t^2 / r``, so it brakes the inward speed and turns the path away while
        the tangential speed, which helps, is kept.
        """
        if not len(self):
            return np.zeros(2)
        centres = self.zones.centres_at(t_s)
        d = np.asarray(position_m, float) - centres
        dist = np.hypot(d[:, 0], d[:, 1])
        normal = np.where((dist > 1e-9)[:, None], d / np.maximum(dist, 1e-9)[:, None], _FALLBACK_NORMAL)
        closing = -np.einsum("mk,mk->m", normal, np.asarray(velocity_mps, float) - self.zones.velocity_mps)
        threat = dist - self.zones.radius_m - np.maximum(closing, 0.0) * 1.0
        return np.array(normal[int(np.argmin(threat))])
