"""Algorithm 1: fly the guidance field forward in time, NFZs moving, into sampled references.

The flight law for a UAS at z, time t (NFZ m at b_m(t) = centre + U_m t, field radius R_m):

    vel = V s(r) F/|F| + s(r) sum_m conj(U_m R_m^2 / (z - b_m)^2) + barrier

* ``F`` is the field velocity (:class:`GuidanceField`), used for direction only (its raw speed
  is C0/r, NOTES 3), flown at the cruise speed V and slowed smoothly inside the arrival
  radius by ``s(rho) = a + (1 - a) rho (2 - rho)`` (rho = r / r_arrive, a = v_min / V, C1 at
  rho = 1) so the UAS reaches the destination at the minimum speed.
* The second term is the potential flow of a translating cylinder (doublet
  ``w = -U R^2/(z - b)``): on the enlarged circle its normal velocity equals U_m . n, so for a
  single NFZ the velocity *relative to the moving zone* is tangent to it. Without it a
  reference flown along a quasi-static streamline is run over by a zone closing at 1-2 m/s.
* The barrier is the documented safeguard for the superposition error (exact non-penetration
  holds for one NFZ alone): within ``barrier_width_m`` of the enlarged circle the inward
  component of the velocity relative to the zone is removed, fully at ``barrier_offset_m``
  from it, so the gap to radius + margin cannot close.

The state is integrated with classical RK4 on ``n_substeps`` sub-steps per control slot for
all UAS at once (vectorised); positions agree with 8 sub-steps to 6e-6 m on the paper
scenario. The reference input ``u = d vel/dt`` is the derivative of the flight velocity along
the flow, a central difference over +-1 ms at each sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gcs_bs.planner.errors import PlannerError
from gcs_bs.planner.fallback import FallbackSettings
from gcs_bs.planner.field import GuidanceField, VortexScaling, _smoothstep
from gcs_bs.planner.reference import Reference
from gcs_bs.planner.repair import repair_reference
from protocol.scenario import Scenario, Uas

__all__ = [
    "NfzTrack",
    "PlannerSettings",
    "fleet_field",
    "min_clearance",
    "nfz_tracks",
    "plan_reference",
    "plan_references",
]


@dataclass(frozen=True)
class PlannerSettings:
    """How the field is flown (defaults are the planner's; the scenario holds the rest)."""

    n_substeps: int = 2  # RK4 sub-steps per control slot (0.05 s, 0.5 m at 10 m/s)
    vortex_scaling: VortexScaling = "relative"
    sign_blend_rad: float = 0.1  # smooth S(Theta) across the band edges (heading never jumps)
    moving_frame: bool = True  # the translating-cylinder term
    barrier: bool = True  # the safeguard (off only to test the bare field)
    barrier_offset_m: float = 0.25  # the barrier holds this far outside radius + margin
    barrier_width_m: float = 5.0  # and fades out over this distance
    start_nudge_m: float = 0.01  # off the start when a source sits there
    derivative_step_s: float = 1e-3  # central-difference step of u = d vel / dt
    repair: bool = True  # repair references that break a guarantee (off only to test the bare field)
    stall_fraction: float = 0.25  # stagnation: speed below this x cruise ...
    stall_s: float = 5.0  # ... for longer than this, outside the arrival radius
    repair_lead_s: float = 5.0  # splice the fallback in this long before the first broken guarantee
    fallback: FallbackSettings = field(default_factory=FallbackSettings)


@dataclass(frozen=True, eq=False)
class NfzTrack:
    """An NFZ's centre over time and its physical radius (margin separately)."""

    name: str
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    radius_m: float
    margin_m: float


def fleet_field(
    scenario: Scenario,
    fleet: Sequence[Uas],
    starts: np.ndarray | None = None,
    settings: PlannerSettings = PlannerSettings(),
) -> GuidanceField:
    """One array field for several UAS (destination and optional source per UAS)."""
    return GuidanceField.from_scenario(
        scenario,
        list(fleet),
        start_m=starts,
        vortex_scaling=settings.vortex_scaling,
        sign_blend_rad=settings.sign_blend_rad,
    )


class _FlightLaw:
    """The flight velocity of every UAS of an array field (see the module docstring)."""

    def __init__(self, scenario: Scenario, field: GuidanceField, settings: PlannerSettings) -> None:
        st, c = scenario.stream, scenario.control
        self.field = field
        self.v_cruise = st.cruise_speed_mps
        self.r_arrive = st.arrival_radius_m
        self.floor = min(c.min_speed_mps / st.cruise_speed_mps, 1.0)
        self.settings = settings
        self.vel = np.array([complex(*z.velocity_mps) for z in scenario.nfz])
        self.r_field = np.array([z.enlarged_radius_m for z in scenario.nfz])
        self.dest = np.asarray(field.destination_m, dtype=complex)
        self.doublet = np.conj(self.vel) * self.r_field**2  # conj(U R^2 / d^2) = conj(U) R^2 / conj(d)^2
        self.reach = settings.barrier_offset_m + settings.barrier_width_m

    def speed_factor(self, z: np.ndarray) -> np.ndarray:
        rho = np.minimum(np.abs(z - self.dest) / self.r_arrive, 1.0)
        return self.floor + (1.0 - self.floor) * rho * (2.0 - rho)

    def __call__(self, z: np.ndarray, t_s: float) -> np.ndarray:
        f = np.conj(self.field.derivative(z, t_s))
        s = self.speed_factor(z)
        vel = (self.v_cruise * s / np.maximum(np.abs(f), 1e-300)) * f
        if not self.r_field.size:
            return vel
        d = z[:, None] - self.field.centres_at(t_s)
        if self.settings.moving_frame:
            vel = vel + s * np.sum(self.doublet / np.conj(d) ** 2, axis=-1)
        dist = np.abs(d)
        gap = dist - self.r_field
        if not self.settings.barrier or not (gap < self.reach).any():
            return vel
        normal = d / dist
        inward = np.maximum(-np.real((vel[:, None] - self.vel) * np.conj(normal)), 0.0)
        weight = 1.0 - _smoothstep((gap - self.settings.barrier_offset_m) / self.settings.barrier_width_m)
        return vel + np.sum(weight * inward * normal, axis=-1)


def _check_start(scenario: Scenario, z0: complex, label: str) -> None:
    if not scenario.airspace.contains(z0.real, z0.imag):
        raise PlannerError(f"{label}: start [{z0.real:g}, {z0.imag:g}] is outside the airspace")
    zones = scenario.nfz_set
    gaps = zones.clearance_m((z0.real, z0.imag), 0.0) - zones.margin_m
    for zone, gap in zip(scenario.nfz, gaps, strict=True):
        if gap < 0.0:
            raise PlannerError(
                f"{label}: start [{z0.real:g}, {z0.imag:g}] is inside NFZ {zone.name!r} "
                f"(radius + margin {zone.enlarged_radius_m:g} m)"
            )


def _integrate(
    scenario: Scenario, fleet: Sequence[Uas], starts: np.ndarray, settings: PlannerSettings
) -> list[Reference]:
    dt, n_sub = scenario.control.dt_s, settings.n_substeps
    h = dt / n_sub
    field = fleet_field(scenario, fleet, starts, settings)
    law = _FlightLaw(scenario, field, settings)
    z = starts.astype(complex).copy()
    if field.source_m is not None:  # the start is the source's singularity: leave along the rest of the field
        f0 = _FlightLaw(scenario, field.without_source(), settings)(z, 0.0)
        z = z + settings.start_nudge_m * f0 / np.abs(f0)
    n_max = int(np.floor(scenario.stream.max_duration_s / dt + 1e-9))
    tol = scenario.control.min_speed_mps * dt
    k = len(fleet)
    active = np.ones(k, dtype=bool)
    end = np.full(k, n_max)
    fine_z = [z.copy()]
    t = 0.0
    for n in range(n_max):
        for _ in range(n_sub):
            mask = active.astype(float)
            k1 = law(z, t) * mask
            k2 = law(z + 0.5 * h * k1, t + 0.5 * h) * mask
            k3 = law(z + 0.5 * h * k2, t + 0.5 * h) * mask
            k4 = law(z + h * k3, t + h) * mask
            z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t += h
            fine_z.append(z.copy())
        done = active & (np.abs(z - law.dest) <= tol)
        end[done] = n + 1
        active &= ~done
        if not active.any():
            break
    fz = np.array(fine_z)[::n_sub]  # (samples, K)
    n_samples = fz.shape[0]
    vs = np.empty_like(fz)
    acc = np.empty_like(fz)
    eps = settings.derivative_step_s
    for n in range(n_samples):
        t_n = n * dt
        vs[n] = law(fz[n], t_n)
        # u = d vel / dt along the flow: central difference over +-eps on the flow's tangent line
        # (the O(eps^2) curvature shift is symmetric and cancels; error O(eps^2), rounding ~1e-11).
        ahead = law(fz[n] + eps * vs[n], t_n + eps)
        if n == 0:  # one-sided at the start (a source may sit just behind it)
            ahead2 = law(fz[n] + 2.0 * eps * vs[n], t_n + 2.0 * eps)
            acc[n] = (4.0 * ahead - ahead2 - 3.0 * vs[n]) / (2.0 * eps)
        else:
            acc[n] = (ahead - law(fz[n] - eps * vs[n], t_n - eps)) / (2.0 * eps)
    refs = []
    for i, vehicle in enumerate(fleet):
        m = min(end[i] + 1, n_samples)
        zs, vi, ai = fz[:m, i], vs[:m, i], acc[:m, i]
        state = np.column_stack([zs.real, zs.imag, np.unwrap(np.angle(vi)), np.abs(vi)])
        arrived = bool(scenario.has_arrived(vehicle, (zs[-1].real, zs[-1].imag)))
        refs.append(
            Reference(
                uas_id=vehicle.id,
                dt_s=dt,
                t_s=np.arange(m) * dt,
                state=state,
                u=np.column_stack([ai.real, ai.imag]),
                arrived=arrived,
            )
        )
    return refs


def plan_references(scenario: Scenario, settings: PlannerSettings = PlannerSettings()) -> dict[int, Reference]:
    """References of every UAS of ``scenario`` from its start, keyed by UAS id."""
    starts = np.array([complex(*u.start_m) for u in scenario.uas])
    for vehicle, z0 in zip(scenario.uas, starts, strict=True):
        _check_start(scenario, z0, f"UAS {vehicle.id}")
    refs = _integrate(scenario, scenario.uas, starts, settings)
    return {ref.uas_id: _repaired(scenario, u, ref, settings) for u, ref in zip(scenario.uas, refs, strict=True)}


def plan_reference(
    scenario: Scenario,
    uas: Uas,
    start_override: tuple[float, float] | None = None,
    settings: PlannerSettings = PlannerSettings(),
) -> Reference:
    """The reference of one UAS, from ``start_override`` (e.g. a boundary entry point) if given."""
    z0 = complex(*(uas.start_m if start_override is None else start_override))
    _check_start(scenario, z0, f"UAS {uas.id}")
    return _repaired(scenario, uas, _integrate(scenario, [uas], np.array([z0]), settings)[0], settings)


def _repaired(scenario: Scenario, uas: Uas, ref: Reference, settings: PlannerSettings) -> Reference:
    """``ref`` unchanged when it keeps every guarantee, else repaired (:mod:`gcs_bs.planner.repair`)."""
    if not settings.repair:
        return ref
    return repair_reference(
        scenario,
        uas,
        ref,
        stall_fraction=settings.stall_fraction,
        stall_s=settings.stall_s,
        lead_s=settings.repair_lead_s,
        fallback=settings.fallback,
    )


def nfz_tracks(scenario: Scenario, t_s: np.ndarray) -> list[NfzTrack]:
    """Every NFZ's centre at the times ``t_s`` (file order)."""
    t = np.asarray(t_s, dtype=float)
    centres = scenario.nfz_set.centres_at(t)  # (len(t), M, 2)
    return [
        NfzTrack(zone.name, t, centres[..., m, 0], centres[..., m, 1], zone.radius_m, zone.margin_m)
        for m, zone in enumerate(scenario.nfz)
    ]


def min_clearance(ref: Reference, scenario: Scenario) -> dict[str, float]:
    """Per NFZ, min over samples of (distance to its centre at that time - physical radius), metres.

    Between samples (<= v dt apart) a path bending round a circle of radius R sags at most
    (v dt)^2 / (8 R) inside the chord: 3.6 mm at 1 m and 35 m.
    """
    return scenario.nfz_set.min_clearance_m(ref.state[:, :2], ref.t_s)
