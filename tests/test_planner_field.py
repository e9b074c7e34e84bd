"""The guidance field: harmonic, Cauchy-Riemann, exact circle streamline for one NFZ (NOTES 3)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bs.planner import FieldZone, GuidanceField
from protocol.scenario_load import load_scenario


def _paper_field(**kw) -> GuidanceField:
    sc = load_scenario()
    return GuidanceField.from_scenario(sc, sc.uas[0], sign_blend_rad=0.1, **kw)


def _away_points(field: GuidanceField, rng: np.random.Generator, n: int, t_s: float) -> np.ndarray:
    """Random airspace points outside every enlarged NFZ by >= 5 m and >= 20 m from the sink."""
    z = rng.uniform(0, 500, n) + 1j * rng.uniform(0, 500, n)
    b = field.centres_at(t_s)
    radii = np.array([zone.radius_m for zone in field.zones])
    ok = np.all(np.abs(z[:, None] - b) > radii + 5.0, axis=1) & (np.abs(z - field.destination_m) > 20.0)
    return z[ok]


def _stencil_ok(field: GuidanceField, z: np.ndarray, h: float, t_s: float) -> np.ndarray:
    """Points whose whole stencil shares one S(Theta) per NFZ (w is analytic there)."""
    pts = z[:, None] + np.asarray(h)[..., None] * np.array([0, 1, -1, 1j, -1j])
    s = field.vortex_signs(pts, t_s)
    return np.all(np.abs(np.abs(s) - (np.abs(s) > 0)) == 0, axis=(1, 2)) & np.all(s == s[:, :1], axis=(1, 2))


def _poles(field: GuidanceField, z: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Every point singularity p and |coefficient| of its log term, per query point."""
    b = field.centres_at(t_s)
    r2 = np.array([zone.radius_m for zone in field.zones]) ** 2
    inverse = b + r2 / np.conj(field.destination_m - b)
    k_sink = field.c0 * (len(field.zones) if field.superposition == "paper" else 1)
    locs = np.concatenate([[field.destination_m], inverse, b])
    k = np.concatenate([[k_sink], np.full(len(b), field.c0), np.full(len(b), field.c0)])
    vortex = 2 * np.abs(field.vortex_strengths(z, t_s))  # (n, M), added at b
    locs = np.broadcast_to(locs, (len(z), len(locs)))
    k = np.concatenate([np.broadcast_to(k, (len(z), len(k))), vortex], axis=1)
    locs = np.concatenate([locs, np.broadcast_to(b, (len(z), len(b)))], axis=1)
    return locs, k


def test_psi_is_harmonic_away_from_singularities():
    rng = np.random.default_rng(11)
    base = _paper_field()
    for superposition in ("sink_once", "paper"):
        for vortex in ("relative", "paper"):
            field = GuidanceField(
                base.destination_m,
                base.zones,
                c0=5.0,
                cv=1.2,
                theta1_rad=math.pi / 6,
                theta2_rad=5 * math.pi / 6,
                superposition=superposition,
                vortex_scaling=vortex,
                sign_blend_rad=0.1,
                cruise_speed_mps=10.0,
            )
            t = 12.0
            z = _away_points(field, rng, 400, t)
            locs, k = _poles(field, z, t)
            dist = np.abs(z[:, None] - locs)
            # Step h = 5e-4 d (d: nearest singularity). For each k ln term the 5-point truncation is
            # h^2/(2 r^2) <= 1.25e-7 of its second derivative k/r^2; rounding 4 eps |psi| / h^2 is
            # <= 4 * 2.2e-16 * 50 / (2.5e-7 * 5) ~ 4e-8 of it. The scale is sum |k| / r^2 over terms.
            h = 5e-4 * dist.min(axis=1)
            keep = _stencil_ok(field, z, h, t)
            z, h, k, dist = z[keep], h[keep], k[keep], dist[keep]
            assert len(z) > 150
            c = field.stream(z, t)
            lap = (
                field.stream(z + h, t)
                + field.stream(z - h, t)
                + field.stream(z + 1j * h, t)
                + field.stream(z - 1j * h, t)
                - 4 * c
            ) / h**2
            scale = np.sum(k / dist**2, axis=1)
            assert np.all(np.abs(lap) <= 1e-6 * scale), np.max(np.abs(lap) / scale)
            # and it is not trivially zero: a non-harmonic psi (|z|^2) is caught at this step
            bad = (
                np.abs(z + h) ** 2
                + np.abs(z - h) ** 2
                + np.abs(z + 1j * h) ** 2
                + np.abs(z - 1j * h) ** 2
                - 4 * np.abs(z) ** 2
            ) / h**2
            assert np.all(np.abs(bad - 4.0) < 1e-2)


def test_cauchy_riemann_against_the_analytic_velocity():
    rng = np.random.default_rng(5)
    field = _paper_field()
    t = 20.0
    z = _away_points(field, rng, 400, t)
    h = 1e-3  # central differences: (h/d)^2/6 < 1e-8 at d >= 5 m; rounding 1e-16*100/1e-3 = 1e-11 m/s
    z = z[_stencil_ok(field, z, h, t)]
    b = field.centres_at(t)
    # phi of a vortex is -2K arg(z - b): keep the stencil off its cut (the ray west of b)
    off_cut = np.all((np.abs(z[:, None].imag - b.imag) > 3 * h) | (z[:, None].real > b.real), axis=1)
    z = z[off_cut]
    vel = field.velocity(z, t)
    phi_x = (field.phi(z + h, t) - field.phi(z - h, t)) / (2 * h)
    phi_y = (field.phi(z + 1j * h, t) - field.phi(z - 1j * h, t)) / (2 * h)
    psi_x = (field.stream(z + h, t) - field.stream(z - h, t)) / (2 * h)
    psi_y = (field.stream(z + 1j * h, t) - field.stream(z - 1j * h, t)) / (2 * h)
    tol = 1e-6 * np.abs(vel) + 1e-10
    assert np.all(np.abs(phi_x - vel.real) <= tol)
    assert np.all(np.abs(psi_y - vel.real) <= tol)
    assert np.all(np.abs(phi_y - vel.imag) <= tol)
    assert np.all(np.abs(-psi_x - vel.imag) <= tol)


coords = st.floats(0.0, 500.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    zf=st.tuples(coords, coords),
    b=st.tuples(st.floats(60, 440), st.floats(60, 440)),
    radius=st.floats(5.0, 60.0),
    vel=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    source=st.booleans(),
    paper=st.booleans(),
)
def test_one_nfz_circle_is_a_streamline(zf, b, radius, vel, source, paper):
    zf, b = complex(*zf), complex(*b)
    if abs(zf - b) < radius + 1.0:
        return
    zone = FieldZone(b, complex(*vel), radius)
    field = GuidanceField(
        zf,
        [zone],
        c0=5.0,
        cv=1.2,
        theta1_rad=math.pi / 6,
        theta2_rad=5 * math.pi / 6,
        superposition="paper" if paper else "sink_once",
        source_m=(500 + 250j) if source and abs(500 + 250j - b) > radius + 1 else None,
    )
    theta = np.linspace(0.0, 2 * np.pi, 721, endpoint=False)
    n = np.exp(1j * theta)
    vel_c = field.velocity(b + radius * n, 0.0)
    normal = np.real(vel_c * np.conj(n))
    # analytic: zero; double rounding of 1/(z - p) terms is ~1e-15 of the largest speed
    assert np.max(np.abs(normal)) <= 1e-9 * np.max(np.abs(vel_c))


def test_paper_literal_image_would_leak():
    """The test above can fail: the paper's origin-based image (NOTES 3) has inflow on the circle."""
    zf, b, radius = 300 + 120j, 150 + 200j, 30.0
    theta = np.linspace(0.0, 2 * np.pi, 721, endpoint=False)
    z = b + radius * np.exp(1j * theta)
    inverse = b + radius**2 / np.conj(0 - b)  # image placed as if the sink were at the origin
    dw = -5.0 / (z - zf) - 5.0 / (z - inverse) + 5.0 / (z - b)
    vel = np.conj(dw)
    normal = np.real(vel * np.conj(np.exp(1j * theta)))
    assert np.max(np.abs(normal)) > 0.1 * np.max(np.abs(vel))
