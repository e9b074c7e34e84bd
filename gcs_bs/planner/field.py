"""The stream-function guidance field of Section IV: complex potential w = phi + i psi.

The field for one UAS is the superposition of

* a sink ``-C0 ln(z - z_f)`` at the destination (counted once by default, once per NFZ in the
  paper-literal sum of eq. ``totpon1``), and optionally a source ``+C0 ln(z - z_0)`` at the start;
* for every NFZ (centre b, field radius R = radius + margin, the paper's "enlarged NFZ") the
  Milne-Thomson circle-theorem image of those terms, placed correctly for an arbitrary
  destination (NOTES 3): the image of ``-C0 ln(z - z_f)`` is
  ``-C0 ln(conj(b) + R^2/(z - b) - conj(z_f))``, i.e. a sink at the inverse point
  ``b + R^2/conj(z_f - b)``, a source at b and the constant ``-C0 ln(conj(b - z_f))``;
* for every mobile NFZ the vortex of eq. ``vertex``: ``psi_v = K S(Theta) ln|z - b|^2``,
  i.e. ``w_v = 2 i K S ln(z - b)``. With the velocity convention of eq. ``part``
  (v_x = d psi/dy, v_y = -d psi/dx) S = +1 turns clockwise and S = -1 counter-clockwise.

Vortex strength. The paper's ``K = C_v |v_m|`` mixes m/s with the field's own units: with
C0 = 5 and C_v = 1.2 a 1.5 m/s zone's swirl exceeds the sink flow everywhere in a 500 m
airspace, streamlines close around every mobile zone and references orbit or leave the
airspace (measured). ``vortex_scaling="relative"`` (default) expresses the zone speed in the
field's units near the zone: ``K = C_v (|v_m| / V) U_m R_m`` with U_m the sink speed at the
zone centre and V the cruise speed, so the vortex tilts the stagnation points of the circle by
``asin(C_v |v_m| / V)`` (12 deg at 1.7 m/s, 10 m/s) and decays like R/r. ``"paper"`` keeps K =
C_v |v_m|. A vortex at the centre keeps the circle a streamline either way.

``Theta`` is the signed angle from the unit vector toward the destination to the NFZ
velocity, in (-pi, pi]; ``S = -1`` when ``Theta1 < Theta < Theta2``, else +1. S depends on the
query point; ``sign_blend_rad`` > 0 blends it smoothly across the band edges (so a reference's
heading never jumps); w is harmonic wherever S is locally constant (:meth:`vortex_signs`).

Velocities come from the analytic derivative ``u - i v = dw/dz``. psi and phi (for plotting
and tests) use branch cuts kept out of the way: each image pair is one ``ln`` of a ratio, cut
on the segment inside its circle, and the sink/source cuts run along ``branch_angle_rad``.
Points are complex numbers ``x + i y`` in metres, any array shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from protocol.scenario import Nfz, NfzSet, Scenario, Uas

__all__ = ["FieldZone", "GuidanceField", "VortexScaling"]

VortexScaling = Literal["relative", "paper"]


@dataclass(frozen=True)
class FieldZone:
    """One NFZ as the field sees it: centre at t = 0, velocity and the (enlarged) field radius."""

    centre_m: complex
    velocity_mps: complex
    radius_m: float

    @classmethod
    def from_nfz(cls, zone: Nfz, extra_m: float = 0.0) -> FieldZone:
        """The enlarged NFZ: physical radius + margin (+ ``extra_m``)."""
        return cls(complex(*zone.centre_m), complex(*zone.velocity_mps), zone.enlarged_radius_m + extra_m)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """C1 step from 0 (x <= 0) to 1 (x >= 1)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class GuidanceField:
    """Complex potential of guidance fields toward one destination, NFZs placed at time ``t_s``.

    ``destination_m`` may be an array (one field per UAS, broadcast against the query points),
    which is how the planner integrates all UAS at once; a scalar gives the usual single field.
    """

    def __init__(
        self,
        destination_m: complex | ArrayLike,
        zones: Sequence[FieldZone],
        *,
        c0: float,
        cv: float,
        theta1_rad: float,
        theta2_rad: float,
        superposition: Literal["sink_once", "paper"] = "sink_once",
        source_m: complex | ArrayLike | None = None,
        vortex_scaling: VortexScaling = "relative",
        cruise_speed_mps: float = 10.0,
        sign_blend_rad: float = 0.0,
        branch_angle_rad: float = math.pi,
    ) -> None:
        if superposition not in ("sink_once", "paper"):
            raise ValueError(f"superposition must be sink_once or paper, got {superposition!r}")
        if vortex_scaling not in ("relative", "paper"):
            raise ValueError(f"vortex_scaling must be relative or paper, got {vortex_scaling!r}")
        self.destination_m = np.asarray(destination_m, dtype=complex)
        self.source_m = None if source_m is None else np.asarray(source_m, dtype=complex)
        self.zones = tuple(zones)
        self.c0, self.cv = float(c0), float(cv)
        self.theta1_rad, self.theta2_rad = float(theta1_rad), float(theta2_rad)
        self.superposition = superposition
        self.vortex_scaling = vortex_scaling
        self.cruise_speed_mps = float(cruise_speed_mps)
        self.sign_blend_rad = float(sign_blend_rad)
        self.branch_angle_rad = float(branch_angle_rad)
        self._vel = np.array([zone.velocity_mps for zone in self.zones], dtype=complex)
        radius = np.array([zone.radius_m for zone in self.zones], dtype=float)
        # the zones move as protocol says (NfzSet.centres_at): each an NFZ of the field radius, no margin
        self._motion = NfzSet(
            ("",) * radius.size,
            np.array([(z.centre_m.real, z.centre_m.imag) for z in self.zones], dtype=float).reshape(-1, 2),
            np.column_stack([self._vel.real, self._vel.imag]).reshape(-1, 2),
            radius,
            np.zeros(radius.size),
        )
        self._r2 = radius**2
        self._speed = np.abs(self._vel)
        self._mobile = bool(np.any(self._speed > 0.0))
        self._is_mobile = (self._speed > 0.0).astype(float)
        self._cache_t: float | None = None
        self._cache: tuple = ()
        # The paper's eq. (totpon1) sums psi_m, each holding the sink (and source) term.
        self._n_sink = float(max(len(self.zones), 1)) if superposition == "paper" else 1.0

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        uas: Uas | Sequence[Uas],
        *,
        start_m: complex | ArrayLike | None = None,
        extra_radius_m: float = 0.0,
        vortex_scaling: VortexScaling = "relative",
        sign_blend_rad: float = 0.0,
    ) -> GuidanceField:
        """The field of ``uas`` (or of several, as an array field) in ``scenario``."""
        st = scenario.stream
        fleet = [uas] if isinstance(uas, Uas) else list(uas)
        dest = np.array([complex(*u.destination_m) for u in fleet])
        source = None
        if st.source_at_start:
            source = np.array([complex(*u.start_m) for u in fleet]) if start_m is None else np.asarray(start_m, complex)
        if isinstance(uas, Uas):
            dest = dest[0]
            source = None if source is None else source.reshape(-1)[0]
        a = scenario.airspace
        centre = complex(0.5 * (a.x_min_m + a.x_max_m), 0.5 * (a.y_min_m + a.y_max_m))
        away = np.mean(dest) - centre
        return cls(
            dest,
            [FieldZone.from_nfz(zone, extra_radius_m) for zone in scenario.nfz],
            c0=st.c0,
            cv=st.cv,
            theta1_rad=st.theta1_rad,
            theta2_rad=st.theta2_rad,
            superposition=st.superposition,
            source_m=source,
            vortex_scaling=vortex_scaling,
            cruise_speed_mps=st.cruise_speed_mps,
            sign_blend_rad=sign_blend_rad,
            branch_angle_rad=float(np.angle(away)) if abs(away) > 0 else math.pi,
        )

    def without_source(self) -> GuidanceField:
        """The same field with no source term (the direction a UAS leaves a source at its start)."""
        return GuidanceField(
            self.destination_m,
            self.zones,
            c0=self.c0,
            cv=self.cv,
            theta1_rad=self.theta1_rad,
            theta2_rad=self.theta2_rad,
            superposition=self.superposition,
            source_m=None,
            vortex_scaling=self.vortex_scaling,
            cruise_speed_mps=self.cruise_speed_mps,
            sign_blend_rad=self.sign_blend_rad,
            branch_angle_rad=self.branch_angle_rad,
        )

    # ----------------------------------------------------------------------------------
    def centres_at(self, t_s: float) -> np.ndarray:
        """NFZ centres (complex, metres) at time ``t_s``."""
        c = self._motion.centres_at(float(t_s))
        return c[:, 0] + 1j * c[:, 1]

    def vortex_signs(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """S(Theta_m) per point and NFZ, shape ``z.shape + (M,)``; 0 for a static NFZ."""
        z = np.asarray(z, dtype=complex)
        theta = np.angle(self._vel * np.conj(self.destination_m - z)[..., None])  # from to-destination to v_m
        if self.sign_blend_rad > 0.0:
            inside = _smoothstep((theta - self.theta1_rad) / self.sign_blend_rad + 0.5) * _smoothstep(
                (self.theta2_rad - theta) / self.sign_blend_rad + 0.5
            )
        else:
            inside = ((theta > self.theta1_rad) & (theta < self.theta2_rad)).astype(float)
        return (1.0 - 2.0 * inside) * self._is_mobile

    def _vortex_magnitudes(self, b: np.ndarray) -> np.ndarray:
        """K_m (before the sign) for NFZ centres ``b``."""
        k = self.cv * self._speed
        if self.vortex_scaling == "relative":
            sink_speed = self.c0 * self._n_sink / np.abs(b - self.destination_m[..., None])
            k = k / self.cruise_speed_mps * sink_speed * np.sqrt(self._r2)
        return k

    def vortex_strengths(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """K_m S_m per point and NFZ: the vortex term is ``w_v = 2 i K S ln(z - b)``."""
        return self._vortex_magnitudes(self.centres_at(t_s)) * self.vortex_signs(z, t_s)

    def _images(self, t_s: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Per charge (sink, source): inverse points (..., M), centres (M,), log coefficient."""
        b = self.centres_at(t_s)
        charges = [(self.destination_m, -self.c0)]
        if self.source_m is not None:
            charges.append((self.source_m, self.c0))
        return [(b + self._r2 / np.conj(zq[..., None] - b), b, k) for zq, k in charges]

    def _frame(self, t_s: float) -> tuple[np.ndarray, list, np.ndarray]:
        """Time-dependent pieces (centres, images, vortex magnitudes), cached for the last t."""
        if self._cache_t != t_s:
            b = self.centres_at(t_s)
            self._cache = (b, self._images(t_s), 2j * self._vortex_magnitudes(b))
            self._cache_t = t_s
        return self._cache

    def derivative(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """The analytic dw/dz = u - i v at points ``z``."""
        z = np.asarray(z, dtype=complex)
        zz = z[..., None]
        b, images, k2 = self._frame(float(t_s))
        dw = -self.c0 * self._n_sink / (z - self.destination_m)
        if self.source_m is not None:
            dw = dw + self.c0 * self._n_sink / (z - self.source_m)
        if not self.zones:
            return dw
        inv_b = 1.0 / (zz - b)
        total = 0.0
        for inverse, _, k in images:
            total = total + k * (1.0 / (zz - inverse) - inv_b)
        if self._mobile:
            total = total + k2 * self.vortex_signs(z, t_s) * inv_b
        return dw + np.sum(total, axis=-1)

    def velocity(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """Field velocity u + i v (complex, in the field's own scale) at points ``z``."""
        return np.conj(self.derivative(z, t_s))

    def potential(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """Complex potential w = phi + i psi at points ``z`` (branch cuts as in the module doc)."""
        z = np.asarray(z, dtype=complex)
        zz = z[..., None]
        turn = self.branch_angle_rad - math.pi
        rot = np.exp(-1j * turn)

        def log_cut(d: np.ndarray) -> np.ndarray:  # ln with its cut along branch_angle_rad
            return np.log(d * rot) + 1j * turn

        w = -self.c0 * self._n_sink * log_cut(z - self.destination_m)
        if self.source_m is not None:
            w = w + self.c0 * self._n_sink * log_cut(z - self.source_m)
        for inverse, b, k in self._images(t_s):
            zq = self.destination_m if k < 0 else self.source_m
            assert zq is not None  # a positive charge is the source, present when its image is
            const = np.log(np.conj(b - zq[..., None]))
            w = w + k * np.sum(np.log((zz - inverse) / (zz - b)) + const, axis=-1)
        if self._mobile:
            b = self.centres_at(t_s)
            w = w + np.sum(2j * self.vortex_strengths(z, t_s) * np.log(zz - b), axis=-1)
        return w

    def stream(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """Stream function psi = Im w."""
        return self.potential(z, t_s).imag

    def phi(self, z: ArrayLike, t_s: float = 0.0) -> np.ndarray:
        """Velocity potential phi = Re w."""
        return self.potential(z, t_s).real
