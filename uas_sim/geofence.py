"""The vehicle-side geofence: every command is checked against the airspace and the NFZs before it flies.

As an autopilot's fence (ArduPilot's FENCE_ACTION, PX4's geofence) it acts whatever the
command's source (slot command, held command, external setpoint, failsafe hold). The vehicle
knows the zones because the scenario is the contract both ends share; the fence keeps the
vehicle out of each zone's *physical* radius (the margin is the planner's and the MPC's).

Test (a viability check, not a distance threshold): a requested input ``u`` is accepted when,
after flying ``u`` for one slot, at least one *escape* manoeuvre keeps the predicted path clear
of every zone (at its position at that time) by ``buffer_m`` and inside the airspace for the
horizon (the stopping time at max speed and max deceleration, ``v_max / (2 a_max)``, plus three
seconds to turn away: 5 s by default). An escape is a course-and-speed law: hold course
``psi_away + delta`` (``psi_away`` points away from the nearby zones and edges, weighted by
inverse squared clearance; ``delta`` in 0, +-45, +-90 (tangential), +-135 deg) at the hold speed
(brake) or the max speed (outrun a mover), the input either clipped per axis to the box or
scaled into it. Otherwise the fence replaces ``u`` with the first input of the clear escape
nearest to ``u`` (the least intervention; none clear, e.g. already in breach: the escape that
ends clearest). The prediction uses the truth model's kinematics, actuator box and speed
envelope, the wind measured now held over the horizon, and a clearance allowance that grows with
the gust's position spread (:class:`FenceSettings`); it is recomputed every slot. A horizon that
ends still closing on a zone or an edge faster than it could brake (``closing^2 / a_max``) is
not clear. After a limit the command must clear with 1 m more before it flies again
(hysteresis).

The escape set also holds open-loop *primitives* (:mod:`uas_sim.fence_primitives`: constant turn
rate, speed toward the hold, max or current speed, inputs inside the box), predicted in one numpy
pass; the closed-loop escapes need a Python loop over the horizon (3-9 ms a slot), so the test
runs in three stages, each exact for acceptance: (1) :meth:`Geofence.reach_bound_m`, a proven
lower bound on every margin from the vehicle's reachable set (no prediction; zones it shows out
of reach are left out of stage 2); (2) the primitives after the requested input; (3) the
closed-loop escapes. The first stage that finds a clear escape accepts; a limit picks the least
intervention among every clear escape of both kinds.

:class:`Geofence` is the stateless test; :class:`FenceMonitor` is one vehicle's bookkeeping
(counts, the first-limit-per-episode announcement, the health bit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from protocol.scenario import Airspace, NfzSet, Scenario
from uas_sim.dynamics import VehicleLimits
from uas_sim.fence_primitives import EscapePrimitives

__all__ = [
    "FENCE_TYPES",
    "FenceDecision",
    "FenceMonitor",
    "FenceOutcome",
    "FenceSettings",
    "Geofence",
    "VehicleFence",
    "airspace_clearance_m",
]

#: What a vehicle's fence keeps (as ArduPilot's FENCE_TYPE): NFZs and the airspace, NFZs only, nothing.
FENCE_TYPES = ("all", "nfz", "off")

#: Escape course offsets from the away direction (rad) and their speed targets (hold, max).
_DELTAS_RAD = (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4, -3 * math.pi / 4)
_COURSE_GAIN_PER_S = 3.0
_SPEED_GAIN_PER_S = 2.0
#: A limit more than this long after the previous one starts a new episode (announced again).
EPISODE_GAP_S = 1.0


@dataclass(frozen=True)
class FenceSettings:
    """How far ahead the fence looks and how much clearance it keeps.

    The NFZs are kept by ``buffer_m`` plus ``gust_sigmas`` standard deviations of the gust's
    position spread at each look-ahead time (:meth:`buffer_at_m`): the prediction holds the
    wind measured now, and the gust moves the path by about that much before the horizon ends.
    The airspace edge is kept with ``airspace_buffer_m`` (0: the boundary itself is inside, as
    :meth:`Airspace.contains` says) and ``airspace_gust_sigmas`` (default 0: the paper's shared
    destination lies 1 m from two edges, and a gust allowance there keeps the vehicles from
    arriving); under a saturated command into an edge the truth may then cross it by the gust's
    drift (up to 2.5 m measured).
    """

    horizon_s: float
    buffer_m: float = 1.0
    airspace_buffer_m: float = 0.0
    brake_speed_mps: float = 4.0
    gust_sigma_mps: float = 0.0
    gust_tau_s: float = 1.0
    gust_sigmas: float = 2.0
    airspace_gust_sigmas: float = 0.0
    enabled: bool = True

    def buffer_at_m(self, t_s: np.ndarray | float) -> np.ndarray:
        """The clearance kept at ``t_s`` ahead: ``buffer_m`` plus ``gust_sigmas`` standard deviations of
        the position an Ornstein-Uhlenbeck gust moves in that time (``sigma sqrt(2 t^3 / (3 tau))``
        for ``t`` below ``tau``, ``sigma sqrt(2 tau t)`` beyond: the smaller of the two)."""
        t = np.asarray(t_s, dtype=float)
        tau = self.gust_tau_s
        std = self.gust_sigma_mps * np.sqrt(np.minimum(2.0 * t**3 / (3.0 * tau), 2.0 * tau * t))
        return self.buffer_m + self.gust_sigmas * std

    @classmethod
    def for_scenario(cls, scenario: Scenario, brake_speed_mps: float) -> FenceSettings:
        """Horizon: stopping time from max speed at the smallest deceleration bound, plus 3 s to turn away."""
        c, w = scenario.control, scenario.wind
        a_max = min(abs(c.u_min_mps2[0]), abs(c.u_max_mps2[0]), abs(c.u_min_mps2[1]), abs(c.u_max_mps2[1]))
        return cls(
            c.max_speed_mps / (2.0 * max(a_max, 1e-6)) + 3.0,
            brake_speed_mps=brake_speed_mps,
            gust_sigma_mps=w.gust_sigma_mps,
            gust_tau_s=w.gust_tau_s,
        )


@dataclass(frozen=True)
class FenceDecision:
    """What the fence did with one requested input: ``u_mps2`` is what flies.

    ``reason`` is ``""`` (accepted), ``"nfz"`` or ``"airspace"`` (what the requested input's
    best continuation would breach first); ``zone`` names the NFZ (or ``"airspace"``);
    ``clearance_m`` is the requested path's smallest predicted clearance (m, negative: breach).
    """

    u_mps2: tuple[float, float]
    limited: bool
    reason: str = ""
    zone: str = ""
    clearance_m: float = math.inf


def airspace_clearance_m(airspace: Airspace, position_m: ArrayLike) -> np.ndarray:
    """Distance of ``position_m`` ``(..., 2)`` inside the airspace's nearest edge: ``(...)``, negative outside."""
    p = np.asarray(position_m, dtype=float)
    x, y = p[..., 0], p[..., 1]
    return np.minimum(
        np.minimum(x - airspace.x_min_m, airspace.x_max_m - x), np.minimum(y - airspace.y_min_m, airspace.y_max_m - y)
    )


class Geofence:
    """The fence test of one scenario: airspace, zones, actuator limits and slot length."""

    def __init__(
        self, airspace: Airspace, zones: NfzSet, limits: VehicleLimits, dt_s: float, settings: FenceSettings
    ) -> None:
        self.airspace = airspace
        self.zones = zones
        self.limits = limits
        self.dt_s = dt_s
        self.settings = settings
        self.steps = max(1, int(math.ceil(settings.horizon_s / dt_s)))
        speeds = (max(limits.min_speed_mps, min(settings.brake_speed_mps, limits.max_speed_mps)), limits.max_speed_mps)
        combos = [(d, v, scaled) for d in _DELTAS_RAD for v in speeds for scaled in (False, True)]
        self._delta = np.array([c[0] for c in combos])
        self._vd = np.array([c[1] for c in combos])
        self._scaled = np.array([c[2] for c in combos])
        self._lo = np.asarray(limits.u_min_mps2, dtype=float)
        self._hi = np.asarray(limits.u_max_mps2, dtype=float)
        ahead = (np.arange(self.steps) + 1) * dt_s
        self._grow = settings.buffer_at_m(ahead) - settings.buffer_m
        self._grow_air = self._grow * (settings.airspace_gust_sigmas / max(settings.gust_sigmas, 1e-9))
        self._a_max = max(float(np.min(np.abs(np.concatenate([self._lo, self._hi])))), 1e-6)
        self._a_box = float(np.hypot(*np.maximum(np.abs(self._lo), np.abs(self._hi))))
        self._primitives = EscapePrimitives(limits, dt_s, speeds[0])
        self._first_rows = np.array(EscapePrimitives.FIRST_ROWS)
        self._ahead_s = ahead
        # any finite edge (``nfz``: none, every airspace term is +inf and is skipped)
        self._bounded = bool(
            np.any(np.isfinite([airspace.x_min_m, airspace.x_max_m, airspace.y_min_m, airspace.y_max_m]))
        )
        self._zone_c = zones.centre_m[:, 0] + 1j * zones.centre_m[:, 1] if len(zones) else np.zeros(0, complex)
        self._zone_v = zones.velocity_mps[:, 0] + 1j * zones.velocity_mps[:, 1] if len(zones) else np.zeros(0, complex)
        self._zone_speed = np.abs(self._zone_v)
        self._grow_max = float(self._grow.max())
        self._grow_air_max = float(self._grow_air.max())
        self._reach_speed = (np.arange(self.steps) + 0.5) * dt_s * self._a_box

    @classmethod
    def for_scenario(cls, scenario: Scenario, brake_speed_mps: float, fence_type: str = "all") -> Geofence:
        """The fence of ``scenario``; ``fence_type`` one of :data:`FENCE_TYPES` (``nfz``: an unbounded airspace)."""
        a = scenario.airspace
        if fence_type == "nfz":
            a = Airspace(-math.inf, math.inf, -math.inf, math.inf)
        settings = FenceSettings.for_scenario(scenario, brake_speed_mps)
        return cls(
            a,
            scenario.nfz_set,
            VehicleLimits.from_control(scenario.control),
            scenario.control.dt_s,
            replace(settings, enabled=fence_type != "off"),
        )

    # ------------------------------------------------------------------ geometry
    def clearance(self, position_m: ArrayLike, t_s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per point ``(...)``: the NFZ clearance (m, physical radius), the index of that zone (-1: none)
        and the airspace clearance (m)."""
        p = np.asarray(position_m, dtype=float)
        air = airspace_clearance_m(self.airspace, p)
        if not len(self.zones):
            return np.full(air.shape, np.inf), np.full(air.shape, -1), air
        c = self.zones.clearance_m(p, t_s)
        idx = np.argmin(c, axis=-1)
        return np.take_along_axis(c, idx[..., None], axis=-1)[..., 0], idx, air

    def breach(self, position_m: ArrayLike, t_s: float) -> str:
        """``""`` when the point is clear, else the NFZ's name it is inside or ``"airspace"``."""
        nfz, idx, air = self.clearance(np.asarray(position_m, dtype=float)[:2], t_s)
        if float(nfz) < 0.0:
            return self.zones.names[int(idx)]
        return "airspace" if float(air) < 0.0 else ""

    def _geometry(self, p: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """At points ``(K, 2)`` and time ``t_s``: the nearest NFZ's clearance and index, the airspace
        clearance, and the course away from the zones and edges (inverse-square weighted)."""
        a = self.airspace
        x, y = p[:, 0], p[:, 1]
        gx = np.maximum(x - a.x_min_m, 0.5) ** -2 - np.maximum(a.x_max_m - x, 0.5) ** -2
        gy = np.maximum(y - a.y_min_m, 0.5) ** -2 - np.maximum(a.y_max_m - y, 0.5) ** -2
        air = np.minimum(np.minimum(x - a.x_min_m, a.x_max_m - x), np.minimum(y - a.y_min_m, a.y_max_m - y))
        if len(self.zones):
            c = self.zones.centre_m + self.zones.velocity_mps * t_s
            dx, dy = x[:, None] - c[:, 0], y[:, None] - c[:, 1]
            r = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
            clr = r - self.zones.radius_m
            wgt = 1.0 / (r * np.maximum(clr, 0.5) ** 2)
            gx = gx + np.sum(dx * wgt, axis=1)
            gy = gy + np.sum(dy * wgt, axis=1)
            idx = np.argmin(clr, axis=1)
            nfz = clr[np.arange(clr.shape[0]), idx]
        else:
            idx = np.full(air.shape, -1)
            nfz = np.full(air.shape, np.inf)
        return nfz, idx, air, np.arctan2(gy, gx)

    def _escape_u(self, x: np.ndarray, away_rad: np.ndarray) -> np.ndarray:
        """The escape laws' inputs at states ``x`` ``(K, 4)``: course ``away + delta``, speed ``vd``, in the box."""
        err = (away_rad + self._delta - x[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        a_t = _SPEED_GAIN_PER_S * (self._vd - x[:, 3])
        a_n = x[:, 3] * _COURSE_GAIN_PER_S * err
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        u = np.empty((x.shape[0], 2))
        u[:, 0] = a_t * c - a_n * s
        u[:, 1] = a_t * s + a_n * c
        # two allocations into the box: each axis clipped (brakes hardest) or the vector scaled
        # as a whole (keeps the turn's direction); the rollout keeps whichever escapes better
        over = np.maximum(np.maximum(np.maximum(u / self._hi, u / self._lo).max(axis=1), 1.0), 1.0)
        clipped = np.minimum(np.maximum(u, self._lo), self._hi)
        return np.where(self._scaled[:, None], u / over[:, None], clipped)

    def _step(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """One slot of the truth kinematics (midpoint rule), box-clipped input, speed envelope."""
        lim, h = self.limits, self.dt_s
        th, v = x[:, 2], x[:, 3]
        c, s = np.cos(th), np.sin(th)
        vdot = u[:, 0] * c + u[:, 1] * s
        vdot = np.where(((v <= lim.min_speed_mps) & (vdot < 0)) | ((v >= lim.max_speed_mps) & (vdot > 0)), 0.0, vdot)
        omega = (-u[:, 0] * s + u[:, 1] * c) / np.maximum(v, lim.min_speed_mps)
        th_m = th + 0.5 * h * omega
        v_m = np.minimum(np.maximum(v + 0.5 * h * vdot, lim.min_speed_mps), lim.max_speed_mps)
        out = np.empty_like(x)
        out[:, 0] = x[:, 0] + h * (v_m * np.cos(th_m) + wind[0])
        out[:, 1] = x[:, 1] + h * (v_m * np.sin(th_m) + wind[1])
        out[:, 2] = th + h * omega
        out[:, 3] = np.minimum(np.maximum(v + h * vdot, lim.min_speed_mps), lim.max_speed_mps)
        return out

    def _step_one(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """:meth:`_step` of one state in scalar arithmetic (the same formulas, a few microseconds)."""
        lim, h = self.limits, self.dt_s
        th, v = float(x[2]), float(x[3])
        c, s = math.cos(th), math.sin(th)
        u0, u1 = float(u[0]), float(u[1])
        vdot = u0 * c + u1 * s
        if (v <= lim.min_speed_mps and vdot < 0) or (v >= lim.max_speed_mps and vdot > 0):
            vdot = 0.0
        omega = (-u0 * s + u1 * c) / max(v, lim.min_speed_mps)
        th_m = th + 0.5 * h * omega
        v_m = min(max(v + 0.5 * h * vdot, lim.min_speed_mps), lim.max_speed_mps)
        return np.array(
            [
                float(x[0]) + h * (v_m * math.cos(th_m) + float(wind[0])),
                float(x[1]) + h * (v_m * math.sin(th_m) + float(wind[1])),
                th + h * omega,
                min(max(v + h * vdot, lim.min_speed_mps), lim.max_speed_mps),
            ]
        )

    def _rollout(
        self, x0: np.ndarray, t0_s: float, wind: np.ndarray, first_u: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every escape from ``x0`` (after ``first_u`` for one slot, if given): per escape the smallest
        margin over the horizon, the margin at its end, the zone index (-1: airspace) of the
        smallest margin, and the escape's first input."""
        k = self._delta.shape[0]
        x = np.repeat(x0[None, :], k, axis=0)
        worst = np.full(k, np.inf)
        which = np.full(k, -1)
        first = np.empty((k, 2))
        away = self._geometry(x[:, :2], t0_s)[3]
        for n in range(self.steps):
            t = t0_s + (n + 1) * self.dt_s
            if n == 0 and first_u is not None:
                u = np.repeat(np.minimum(np.maximum(first_u, self._lo), self._hi)[None, :], k, axis=0)
            else:
                u = self._escape_u(x, away)
            if n == 0:
                first = u
            x = self._step(x, u, wind)
            nfz, idx, air, away = self._geometry(x[:, :2], t)
            m_nfz = nfz - self.settings.buffer_m - self._grow[n]
            m_air = air - self.settings.airspace_buffer_m - self._grow_air[n]
            m = np.minimum(m_nfz, m_air)
            better = m < worst
            worst = np.where(better, m, worst)
            which = np.where(better, np.where(m_nfz <= m_air, idx, -1), which)
        m_end = self._terminal_margin(x, t0_s + self.steps * self.dt_s, wind, m_nfz, idx, m_air)
        better = m_end < worst
        return np.where(better, m_end, worst), m, which, first

    def _terminal_margin(
        self, x: np.ndarray, t_s: float, wind: np.ndarray, m_nfz: np.ndarray, idx: np.ndarray, m_air: np.ndarray
    ) -> np.ndarray:
        """The horizon's last margins less the braking distance of the speed still closing on them,
        ``closing^2 / (2 a_max)``: a path that ends heading into a zone or an edge is not clear."""
        vg = np.stack([x[:, 3] * np.cos(x[:, 2]), x[:, 3] * np.sin(x[:, 2])], axis=1) + wind
        a2 = self._a_max  # half the bound: the escape brakes while it turns
        out = m_air.copy()
        a = self.airspace
        for axis, lo, hi in ((0, a.x_min_m, a.x_max_m), (1, a.y_min_m, a.y_max_m)) if self._bounded else ():
            out = np.minimum(out, x[:, axis] - lo - np.maximum(-vg[:, axis], 0.0) ** 2 / a2)
            out = np.minimum(out, hi - x[:, axis] - np.maximum(vg[:, axis], 0.0) ** 2 / a2)
        if len(self.zones):
            d = x[:, :2] - self.zones.centres_at(t_s)[idx]
            r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
            closing = np.maximum(-np.sum((vg - self.zones.velocity_mps[idx]) * d, axis=1) / r, 0.0)
            out = np.minimum(out, m_nfz - closing**2 / a2)
        return out

    def reach_bound_m(self, x0: np.ndarray, t_s: float, wind: np.ndarray) -> float:
        """A lower bound on every margin the test computes from ``x0`` (every escape, closed-loop or
        primitive, after any first input in the box), without predicting any path.

        Proof. In the fence's model (:meth:`_step`) a step changes the speed by ``h |v'| <= h A``
        (``A``: the box's largest input norm) and keeps it in ``[v_min, v_max]``, and moves the
        point by ``h |v_m e(theta_m) + w| <= h (v_m + |w|)`` with the midpoint speed
        ``v_m <= min(v_max, v_0 + (k + 1/2) h A)``; so after ``n <= N`` steps the point is within
        ``D = sum_k h (min(v_max, v_0 + (k + 1/2) h A) + |w|)`` of ``x0``. A zone's clearance is
        1-Lipschitz in the point and its centre moves ``|v_z| N h`` at most, so every step's NFZ
        margin is at least ``c_z - D - |v_z| N h - buffer - max grow`` (``c_z`` its clearance
        now). The terminal term subtracts ``closing^2 / a`` with ``closing <= v_end + |w| + |v_z|``
        and ``v_end <= min(v_max, v_0 + N h A)``. The airspace clearance is 1-Lipschitz too, and
        its terminal term subtracts at most ``(v_end + |w|)^2 / a``. The smallest of these is
        below every margin of every candidate, hence below the test's best one: when it is at
        least the release margin the test accepts, and :meth:`check` skips the prediction.
        """
        air, zones = self._bounds(x0, t_s, wind)
        return min(air, float(np.min(zones))) if zones.size else air

    def _bounds(self, x0: np.ndarray, t_s: float, wind: np.ndarray) -> tuple[float, np.ndarray]:
        """:meth:`reach_bound_m`'s airspace bound and its bound per zone ``(M,)``."""
        n, h = self.steps, self.dt_s
        v0 = float(x0[3])
        w = float(np.hypot(wind[0], wind[1]))
        disp = h * (float(np.sum(np.minimum(self.limits.max_speed_mps, v0 + self._reach_speed))) + n * w)
        v_end = min(self.limits.max_speed_mps, v0 + n * h * self._a_box)
        a_term = self._a_max
        air = float(airspace_clearance_m(self.airspace, x0[:2]))
        air = air - disp - self.settings.airspace_buffer_m - self._grow_air_max - (v_end + w) ** 2 / a_term
        if not len(self.zones):
            return air, np.zeros(0)
        vz = self._zone_speed
        here = np.abs(complex(x0[0], x0[1]) - (self._zone_c + self._zone_v * t_s)) - self.zones.radius_m
        lb = here - disp - vz * n * h - self.settings.buffer_m - self._grow_max
        return air, lb - (v_end + w + vz) ** 2 / a_term

    def _primitive_margins(
        self,
        x: np.ndarray,
        t_s: float,
        wind: np.ndarray,
        offset: int,
        before: np.ndarray | None = None,
        zones: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The primitives (:mod:`uas_sim.fence_primitives`) from ``x`` at ``t_s``, which is step ``offset``
        of the horizon (1: after the requested input's slot, whose end ``x`` is); ``before`` the
        positions ``(m, 2)`` already flown in the horizon's first ``offset`` steps; ``zones`` the indices
        of the zones to look at (default all). Per primitive as :meth:`_rollout`: the smallest margin,
        the end margin, its zone (-1: airspace), the first input. ``rows``: a subset of the primitives.

        With a subset, a zone left out must have :meth:`_bounds` at least ``r``: then the smallest
        margin found is ``>= r`` exactly when the one over all zones is (the left-out zones' margins,
        the terminal one included, are all ``>= r``), so the acceptance test is unchanged."""
        paths = self._primitives.predict(x, wind, self.steps - offset, rows)
        pos = paths.position_m  # complex (P, n)
        if before is not None and offset:
            pos = np.concatenate([np.broadcast_to(before[None, :], (pos.shape[0], before.shape[0])), pos], axis=1)
        t = t_s - offset * self.dt_s + self._ahead_s
        if self._bounded:
            m_air = airspace_clearance_m(self.airspace, np.stack([pos.real, pos.imag], axis=-1))
            m_air = m_air - self.settings.airspace_buffer_m - self._grow_air
        else:
            m_air = np.full(pos.shape, np.inf)
        sel = np.arange(len(self.zones)) if zones is None else zones
        rows = np.arange(pos.shape[0])
        if sel.size:
            centres = self._zone_c[sel] + self._zone_v[sel] * t[:, None]  # (n, m) complex
            clr = np.abs(pos[:, :, None] - centres[None]) - self.zones.radius_m[sel]
            m_nfz = clr.min(axis=-1) - self.settings.buffer_m - self._grow
            idx_end = sel[np.argmin(clr[:, -1, :], axis=-1)]
        else:
            m_nfz = np.full(pos.shape, np.inf)
            idx_end = np.full(pos.shape[0], -1)
        m = np.minimum(m_nfz, m_air)
        at = np.argmin(m, axis=1)
        worst = m[rows, at]
        if sel.size:
            idx_at = sel[np.argmin(clr[rows, at, :], axis=-1)]
            which = np.where(m_nfz[rows, at] <= m_air[rows, at], idx_at, -1)
        else:
            which = np.full(pos.shape[0], -1)
        m_end = self._terminal_margin(paths.end_state, float(t[-1]), wind, m_nfz[:, -1], idx_end, m_air[:, -1])
        return np.minimum(worst, m_end), m[:, -1], which, paths.first_u_mps2

    # ------------------------------------------------------------------ the test
    def check(
        self, state: ArrayLike, t_s: float, u_mps2: ArrayLike, wind_mps: ArrayLike, release_m: float = 0.0
    ) -> FenceDecision:
        """The input to fly instead of ``u_mps2`` at truth ``state`` ``[x, y, theta, v]`` and time ``t_s``.

        ``release_m``: extra margin the requested input needs (hysteresis: :class:`FenceMonitor`
        asks for it in the slot after a limit, so the fence does not alternate with the command)."""
        x0 = np.asarray(state, dtype=float)
        u = np.asarray(u_mps2, dtype=float)
        wind = np.asarray(wind_mps, dtype=float)
        accept = FenceDecision((float(u[0]), float(u[1])), False)
        if not self.settings.enabled:
            return accept
        air_lb, zone_lb = self._bounds(x0, t_s, wind)
        near = np.nonzero(zone_lb < release_m)[0]
        if air_lb >= release_m and not near.size:  # nothing within reach: every candidate is clear
            return accept
        # the requested input for one slot, then the primitives (one numpy pass): the usual answer
        x1 = self._step_one(x0, np.minimum(np.maximum(u, self._lo), self._hi), wind)
        flown = np.array([complex(x1[0], x1[1])])
        p_worst, _, _, _ = self._primitive_margins(x1, t_s + self.dt_s, wind, 1, flown, near, self._first_rows)
        if float(np.max(p_worst)) >= release_m:
            return accept
        p_worst, _, p_which, _ = self._primitive_margins(x1, t_s + self.dt_s, wind, 1, flown, near)
        if float(np.max(p_worst)) >= release_m:
            return accept
        worst, _end, which, _ = self._rollout(x0, t_s, wind, u)
        if float(np.max(worst)) >= release_m:
            return accept
        if float(np.max(p_worst)) > float(np.max(worst)):
            worst, which = p_worst, p_which
        best = int(np.argmax(worst))
        zone_idx = int(which[best])
        zone = "airspace" if zone_idx < 0 else self.zones.names[zone_idx]
        e_worst, e_end, _, e_first = self._rollout(x0, t_s, wind, None)
        q_worst, q_end, _, q_first = self._primitive_margins(x0, t_s, wind, 0)
        e_worst, e_end = np.concatenate([e_worst, q_worst]), np.concatenate([e_end, q_end])
        e_first = np.concatenate([e_first, q_first])
        viable = e_worst >= 0.0
        if np.any(viable):  # the least intervention: the clear escape whose input is nearest the request
            gap = np.where(viable, np.hypot(e_first[:, 0] - u[0], e_first[:, 1] - u[1]), np.inf)
            pick = int(np.argmin(gap))
        else:  # no clear escape (in breach, or a mover too fast): the one that ends clearest
            pick = int(np.argmax(e_end + np.minimum(e_worst, 0.0)))
        applied = e_first[pick]
        clearance = float(worst[best]) + (self.settings.airspace_buffer_m if zone_idx < 0 else self.settings.buffer_m)
        return FenceDecision(
            (float(applied[0]), float(applied[1])),
            True,
            "airspace" if zone_idx < 0 else "nfz",
            zone,
            clearance,
        )


@dataclass
class FenceMonitor:
    """One vehicle's fence bookkeeping: counts, breaches, and when to announce a limit.

    ``limited_slots`` counts slots whose input the fence replaced, ``episodes`` the runs of
    limits separated by more than :data:`EPISODE_GAP_S` (each announced once by STATUSTEXT),
    ``breach_slots`` the slots begun inside a zone or outside the airspace and ``breaches``
    the entries into such a state (each announced too).
    """

    limited_slots: int = 0
    episodes: int = 0
    breach_slots: int = 0
    breaches: int = 0
    breached: str = ""
    _last_limit_t_s: float = -math.inf

    def note_state(self, breach: str) -> str | None:
        """Record where the slot begins (``breach`` from :meth:`Geofence.breach`); a text to announce, or None."""
        entered = bool(breach) and not self.breached
        self.breached = breach
        if breach:
            self.breach_slots += 1
        if entered:
            self.breaches += 1
            return f"Fence breach: {breach}"[:50]
        return None

    def note_decision(self, decision: FenceDecision, t_s: float) -> str | None:
        """Record one slot's decision; the text to announce at the first limit of an episode, or None."""
        if not decision.limited:
            return None
        self.limited_slots += 1
        new = t_s - self._last_limit_t_s > EPISODE_GAP_S + 1e-9
        self._last_limit_t_s = t_s
        if new:
            self.episodes += 1
            return f"Fence: command limited ({decision.zone})"[:50]
        return None

    @property
    def healthy(self) -> bool:
        """SYS_STATUS geofence health: false while the vehicle is in breach."""
        return not self.breached


@dataclass(frozen=True)
class FenceOutcome:
    """One slot through :class:`VehicleFence`: the input that flies, the decision, texts to announce."""

    u_mps2: np.ndarray
    decision: FenceDecision
    texts: tuple[str, ...]


class VehicleFence:
    """A vehicle's fence: the test plus its bookkeeping, applied to whatever input is about to fly.

    After a limit, the requested input must clear with :data:`RELEASE_M` more margin before it
    flies again (hysteresis, so command and fence action do not alternate slot by slot).
    """

    RELEASE_M = 1.0

    def __init__(self, fence: Geofence) -> None:
        self.fence = fence
        self.monitor = FenceMonitor()
        self._was_limited = False

    def apply(self, state: np.ndarray, t_s: float, u_mps2: np.ndarray, wind_mps: np.ndarray) -> FenceOutcome:
        """Count a breach at ``state``, test ``u_mps2``, and say what flies."""
        texts = []
        breach_text = self.monitor.note_state(self.fence.breach(state[:2], t_s))
        if breach_text is not None:
            texts.append(breach_text)
        decision = self.fence.check(state, t_s, u_mps2, wind_mps, self.RELEASE_M if self._was_limited else 0.0)
        self._was_limited = decision.limited
        limit_text = self.monitor.note_decision(decision, t_s)
        if limit_text is not None:
            texts.append(limit_text)
        u = np.array(decision.u_mps2) if decision.limited else u_mps2
        return FenceOutcome(u, decision, tuple(texts))
