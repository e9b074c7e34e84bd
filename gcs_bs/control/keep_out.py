"""NFZ keep-out half-planes on the predicted positions (beyond the paper; ``control.keep_out``).

For NFZ m and horizon step j the circle of radius ``r_eff = radius + margin / 2`` around
the NFZ centre at time ``t_{n+j}`` is replaced by its tangent half-plane at the point
closest to the predicted position ``p^_j``: ``n_mj . p_j >= n_mj . c_m(t_{n+j}) + r_eff``,
``n_mj = (p^_j - c) / |p^_j - c|``. The circle is convex, so the half-plane contains it:
every point meeting the row is outside the inflated circle. Half the margin is used so
the planner's reference (which aims at radius + margin) stays strictly feasible while
leaving half the margin for model error and gusts. Rows are made soft by one slack per
NFZ with a large L1 penalty, so the QP is always feasible.

An NFZ is "reachable" when some predicted point is within ``reach_m`` of its inflated
circle; the rows of unreachable NFZs are switched off (lower bound -inf). The MPC keeps a
fixed number of keep-out slots (default 2, the most that the default scenario's horizon
ever reaches at once) filled with the nearest reachable NFZs, so the QP stays small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.scenario import Nfz, NfzSet

__all__ = ["HalfPlanes", "KeepOutZones"]

_FALLBACK_NORMAL = np.array([1.0, 0.0])
_FALLBACK_NORMAL.setflags(write=False)


@dataclass(frozen=True, eq=False)
class HalfPlanes:
    """Rows ``normal[m, j] . p_j >= offset_m[m, j]`` for j = 1..Nc; ``active[m]`` per NFZ.

    ``gap_m[m]`` is the smallest distance of a predicted point to NFZ m's inflated circle.
    """

    normal: np.ndarray
    offset_m: np.ndarray
    active: np.ndarray
    gap_m: np.ndarray


@dataclass(frozen=True, eq=False)
class KeepOutZones:
    """The scenario's NFZs (their motion is protocol's :class:`NfzSet`) and effective radii."""

    zones: NfzSet
    radius_eff_m: np.ndarray

    @classmethod
    def from_nfz(cls, zones: tuple[Nfz, ...]) -> KeepOutZones:
        """Arrays for ``zones`` with ``r_eff = radius + margin / 2``."""
        radius = np.array([z.radius_m + 0.5 * z.margin_m for z in zones], dtype=float)
        return cls(NfzSet.of(zones), radius)

    def __len__(self) -> int:
        return int(self.radius_eff_m.shape[0])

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
        offset = (normal * centres).sum(axis=-1) + self.radius_eff_m[:, None]
        gap = (dist - self.radius_eff_m[:, None]).min(axis=1, initial=np.inf)
        return HalfPlanes(normal, offset, gap <= reach_m, gap)
