"""FBL rate, block error, g_min and the link formulas of protocol.link (NOTES 1, 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtri

from protocol.errors import ProtocolError
from protocol.link import (
    LOG2_E,
    SinrThresholds,
    block_error_probability,
    channel_matrix,
    channel_vector,
    fbl_rate,
    harvested_power_w,
    received_power_w,
    required_rate,
    signal_interference_w,
    sinr,
    sinr_threshold,
    steering_vector,
)
from protocol.scenario_load import load_scenario


def test_correct_and_paper_differ_by_log2e():
    g = np.logspace(-3, 3, 50)
    l, eps = 200, 1e-5
    shannon = np.log2(1 + g)
    penalty_correct = shannon - fbl_rate(g, l, eps, "correct")
    penalty_paper = shannon - fbl_rate(g, l, eps, "paper")
    # Same expression up to the constant factor: exact to round-off (1e-12 relative).
    np.testing.assert_allclose(penalty_correct, LOG2_E * penalty_paper, rtol=1e-12)
    assert pytest.approx(1.4426950408889634, rel=1e-15) == LOG2_E


def test_notes_numbers():
    # NOTES 1 quotes l = 200, eps = 1e-5: -0.06 at g = 0.03 (the correct formula gives -0.0616,
    # the paper's -0.0296) and +0.11 at g = 1, which neither formula gives (0.623 / 0.739);
    # +0.10 is the correct formula's value at g = 0.3. The quoted sign pattern holds.
    assert float(fbl_rate(0.03, 200, 1e-5, "correct")) == pytest.approx(-0.0616, abs=5e-4)
    assert float(fbl_rate(0.03, 200, 1e-5, "paper")) == pytest.approx(-0.0296, abs=5e-4)
    assert float(fbl_rate(1.0, 200, 1e-5, "correct")) == pytest.approx(0.6232, abs=5e-4)
    assert float(fbl_rate(0.3, 200, 1e-5, "correct")) == pytest.approx(0.1005, abs=5e-4)


@settings(max_examples=60, deadline=None)
@given(
    g=st.floats(1e-3, 1e4),
    l=st.integers(16, 4096),
    eps=st.floats(1e-9, 0.3),
    formula=st.sampled_from(["correct", "paper"]),
)
def test_block_error_inverts_rate(g, l, eps, formula):
    rate = fbl_rate(g, l, eps, formula)
    # Q(Qinv(eps)) round trip through ndtr/ndtri: relative 1e-9 is far above double round-off.
    assert float(block_error_probability(g, rate, l, formula)) == pytest.approx(eps, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    rate=st.floats(0.0, 6.0),
    l=st.integers(32, 2048),
    eps=st.floats(1e-8, 0.1),
    formula=st.sampled_from(["correct", "paper"]),
)
def test_g_min_is_the_unique_threshold(rate, l, eps, formula):
    g_min = sinr_threshold(rate, l, eps, formula)
    lhs = lambda g: fbl_rate(g, l, eps, formula) - rate  # noqa: E731
    assert abs(float(lhs(g_min))) <= 1e-12 * max(1.0, rate)  # brentq to full precision
    above = g_min * np.logspace(1e-9, 4, 400)
    assert np.all(lhs(above) >= -1e-12)  # the constraint holds for every g >= g_min
    below = g_min * np.logspace(-8, -1e-6, 400)
    assert np.all(lhs(below) < 0)  # and fails for every g in (0, g_min): the root is unique


def test_threshold_table_equals_the_one_off_solve_and_stays_bounded():
    """The cached thresholds are the same numbers as sinr_threshold (same bracket, same root),
    and the cache keeps only the last max_cached rates."""
    table = SinrThresholds(1024, 1e-3, "correct", max_cached=8)
    rates = np.linspace(0.05, 3.0, 30)
    for r in [*rates, *rates[:5]]:
        assert table(float(r)) == sinr_threshold(float(r), 1024, 1e-3, "correct")
    assert len(table._cache) == 8
    assert SinrThresholds(1024, 1e-3, "correct", max_cached=0)(0.5) == sinr_threshold(0.5, 1024, 1e-3, "correct")
    with pytest.raises(ProtocolError, match="required rate"):
        table(float("nan"))


def test_rate_is_unimodal_negative_dip():
    g = np.logspace(-8, 4, 20000)
    r = fbl_rate(g, 200, 1e-5, "correct")
    d = np.diff(r)
    turn = int(np.argmax(d > 0))
    assert turn > 0 and np.all(d[:turn] <= 0) and np.all(d[turn:] > 0)
    assert r[turn] < 0


def test_block_error_is_one_at_zero_sinr():
    assert float(block_error_probability(0.0, 1.0, 256)) == 1.0


def test_required_rate():
    assert required_rate(0.0, 384, 256, 0.5) == pytest.approx(1.5)
    assert required_rate(2.0, 384, 256, 0.5) == 2.0
    assert required_rate(0.0, 384, 256, 3.0) == 3.0


def test_channel_and_powers_match_the_paper_formulas():
    bs = load_scenario().base_station
    q, hk = np.array([320.0, 140.0]), 20.0
    d2 = np.sum((q - np.array(bs.position_m)) ** 2) + (hk - bs.height_m) ** 2
    phi = math.acos((hk - bs.height_m) / math.sqrt(d2))
    a = np.array([np.exp(1j * 2 * math.pi * 0.5 * n * math.cos(phi)) for n in range(6)])
    expected = math.sqrt(bs.beta0 / d2) * a
    np.testing.assert_allclose(channel_vector(bs, q, hk), expected, rtol=1e-13)
    np.testing.assert_allclose(steering_vector(6, 0.5, phi), a, rtol=1e-13)
    rng = np.random.default_rng(3)
    h = channel_matrix(bs, [[320, 140], [100, 400]], 20.0)
    w = rng.normal(size=(2, 6)) + 1j * rng.normal(size=(2, 6))
    x = rng.normal(size=(6, 3)) + 1j * rng.normal(size=(6, 3))
    cov = x @ x.conj().T
    s, i = signal_interference_w(w, cov, h)
    for k in range(2):
        hk = np.outer(h[k], h[k].conj())

        def tr(m: np.ndarray, hk: np.ndarray = hk) -> float:
            return float(np.real(np.trace(m @ hk)))

        ws = [np.outer(w[j], w[j].conj()) for j in range(2)]
        assert s[k] == pytest.approx(tr(ws[k]), rel=1e-12)
        assert i[k] == pytest.approx(tr(ws[1 - k]) + tr(cov), rel=1e-12)
        assert received_power_w(w, cov, h, 1e-11)[k] == pytest.approx(
            tr(ws[0]) + tr(ws[1]) + tr(cov) + 1e-11, rel=1e-12
        )
    g = sinr(s, i, 0.3, 1e-11, 2e-11)
    np.testing.assert_allclose(g, 0.3 * s / (0.3 * (i + 1e-11) + 2e-11), rtol=1e-14)
    assert float(harvested_power_w(0.8, 0.25, 2.0)) == pytest.approx(1.2)


def test_qinv_is_scipy():
    # The FBL penalty uses scipy's ndtri: sqrt(V/l) Qinv(eps) with Qinv(1e-3) = 3.0902...
    g, l = 1.0, 100
    penalty = math.log2(2.0) - float(fbl_rate(g, l, 1e-3, "paper"))
    assert penalty == pytest.approx(math.sqrt(0.75 / l) * float(ndtri(1 - 1e-3)), rel=1e-14)
