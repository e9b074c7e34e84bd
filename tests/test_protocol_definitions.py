"""The one definitions in ``protocol``: NFZ motion and clearance, arrival, the receiver's link
quantities, the seeded streams; and ``SlotRequest.for_scenario``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bs.beamforming import SlotRequest
from gcs_bs.control.keep_out import KeepOutZones
from gcs_bs.planner import GuidanceField, min_clearance, plan_references
from protocol.link import beam_powers_w, beam_signal_interference_w, evaluate_downlink, signal_interference_w
from protocol.mavlink import SlotCommand, TxConfig
from protocol.scenario import Nfz, NfzSet
from protocol.scenario_load import load_scenario
from protocol.seeding import decode_uniform, entry_point_rng, random_ps_rng, tool_rng, wind_rng
from uas_sim.receiver import Receiver

MOVING = Nfz("m", (100.0, 200.0), 30.0, (1.5, -0.5), 10.0)
STATIC = Nfz("s", (400.0, 50.0), 20.0, (0.0, 0.0), 5.0)


def test_nfz_centre_at_hand_computed_and_vectorised() -> None:
    # c(t) = centre + v t: at t = 10 s, (100 + 15, 200 - 5)
    assert MOVING.centre_at(10.0).tolist() == [115.0, 195.0]
    assert MOVING.centre_at(0.0).tolist() == [100.0, 200.0]
    assert STATIC.centre_at(123.0).tolist() == [400.0, 50.0]
    t = np.array([[0.0, 2.0, 4.0], [6.0, 8.0, 10.0]])
    c = MOVING.centre_at(t)
    assert c.shape == (2, 3, 2)
    assert c[1, 2].tolist() == [115.0, 195.0] and c[0, 1].tolist() == [103.0, 199.0]
    zones = NfzSet.of((MOVING, STATIC))
    both = zones.centres_at(t)
    assert both.shape == (2, 3, 2, 2) and len(zones) == 2
    np.testing.assert_array_equal(both[..., 0, :], c)
    np.testing.assert_array_equal(both[..., 1, :], np.broadcast_to([400.0, 50.0], (2, 3, 2)))
    assert zones.centres_at(5.0).shape == (2, 2)
    empty = NfzSet.of(())
    assert (
        empty.centres_at(np.zeros(4)).shape == (4, 0, 2) and empty.min_clearance_m(np.zeros((4, 2)), np.zeros(4)) == {}
    )


def test_clearance_is_distance_to_the_centre_at_that_time_minus_the_radius() -> None:
    zones = NfzSet.of((MOVING, STATIC))
    # at t = 10 s the moving centre is (115, 195): a point 40 m east of it is 40 - 30 = 10 m clear
    c = zones.clearance_m((155.0, 195.0), 10.0)
    assert c.shape == (2,)
    assert c[0] == pytest.approx(10.0, abs=1e-12)
    assert c[1] == pytest.approx(math.hypot(155.0 - 400.0, 195.0 - 50.0) - 20.0, rel=1e-15)
    assert zones.clearance_m((115.0, 195.0), 10.0)[0] == -30.0  # on the centre: minus the radius
    assert MOVING.enlarged_radius_m == 40.0  # radius + margin, what the planner goes round
    xy = np.array([[155.0, 195.0], [115.0, 205.0], [0.0, 0.0]])
    t = np.array([10.0, 10.0, 0.0])
    assert zones.clearance_m(xy, t).shape == (3, 2)
    m = zones.min_clearance_m(xy, t)
    assert list(m) == ["m", "s"] and m["m"] == pytest.approx(-20.0, abs=1e-12)


def test_every_layer_places_the_nfzs_with_the_protocol_definition() -> None:
    sc = load_scenario()
    t = np.linspace(0.0, 60.0, 7)
    expected = sc.nfz_set.centres_at(t)  # (7, M, 2)
    keep_out = KeepOutZones.for_scenario(sc, sc.control.horizon).centres_at(t)  # (M, 7, 2)
    np.testing.assert_array_equal(np.swapaxes(keep_out, 0, 1), expected)
    field = GuidanceField.from_scenario(sc, sc.uas[0])
    for j, tj in enumerate(t):
        b = field.centres_at(tj)
        np.testing.assert_array_equal(np.column_stack([b.real, b.imag]), expected[j])
        for m, zone in enumerate(sc.nfz):
            np.testing.assert_array_equal(zone.centre_at(tj), expected[j, m])
    ref = plan_references(sc)[sc.uas[0].id]
    assert min_clearance(ref, sc) == sc.nfz_set.min_clearance_m(ref.state[:, :2], ref.t_s)


def test_arrival_uses_the_scenario_radius() -> None:
    sc = load_scenario()
    uas = sc.uas[0]
    r = sc.stream.arrival_radius_m
    dx, dy = uas.destination_m
    assert bool(sc.has_arrived(uas, (dx + r, dy)))  # on the circle: arrived
    assert not bool(sc.has_arrived(uas, (dx + r * (1 + 1e-9), dy)))
    pts = np.array([[[dx, dy], [dx, dy - 0.5 * r]], [[dx + 2 * r, dy], [dx - r, dy + r]]])
    got = sc.has_arrived(uas, pts)
    assert got.shape == (2, 2) and got.tolist() == [[True, True], [False, False]]


def _crandn(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


def test_receiver_agrees_with_protocol_link() -> None:
    """The vehicle's reception (side channel's beams, true position) is ``evaluate_downlink``'s
    link at that position: V travels as energy beams (an eigendecomposition, round-off 1e-15)."""
    sc = load_scenario()
    bs, link = sc.base_station, sc.link
    rng = np.random.default_rng(11)
    k, nt = len(sc.uas), bs.n_antennas
    w = _crandn(rng, k, nt) * 0.05
    x = _crandn(rng, nt, 2) * 0.05
    cov = x @ x.conj().T
    pos = np.array([[250.0, 120.0], [90.0, 330.0], [410.0, 260.0]])[:k]
    alpha = np.array([0.3, 0.6, 0.9])[:k]
    rate = 0.4
    ids = tuple(u.id for u in sc.uas)
    tx = TxConfig.from_covariance(5, 500_000, ids, w, cov)
    ref = evaluate_downlink(
        bs,
        pos,
        [u.altitude_m for u in sc.uas],
        w,
        cov,
        alpha,
        [u.eh_efficiency for u in sc.uas],
        link.blocklength,
        link.target_eps,
        rate,
        link.fbl_formula,
    )
    for i, uas in enumerate(sc.uas):
        cmd = SlotCommand(uas.id, 5, 500_000, 0.0, 0.0, float(alpha[i]), rate, link.target_eps, link.blocklength)
        got = Receiver(bs, uas, link, seed=7).receive(cmd, tx, pos[i])
        assert got.signal_power_w == pytest.approx(ref.signal_w[i], rel=1e-12)
        assert got.interference_power_w == pytest.approx(ref.interference_w[i], rel=1e-12)
        assert got.received_power_w == pytest.approx(ref.received_w[i], rel=1e-12)
        assert got.harvested_power_w == pytest.approx(ref.harvested_w[i], rel=1e-12)
        assert got.sinr == pytest.approx(ref.sinr[i], rel=1e-12)
        assert got.eps == pytest.approx(ref.block_error[i], rel=1e-9, abs=1e-300)  # Q of a 1e-12-exact argument
        assert got.uniform == decode_uniform(7, uas.id, 5)
    # a UAS with no beam this slot: everything radiated is interference
    h = beam_powers_w(np.ones(nt), w)
    s, i_w = beam_signal_interference_w(np.ones(nt), w, np.zeros((0, nt)), None)
    assert s == 0.0 and i_w == pytest.approx(float(np.sum(h)), rel=1e-15)
    # and the BS-side form is the same quantity as the one-receiver form
    hk = np.array([np.exp(1j * np.arange(nt) * 0.3 * (j + 1)) * 1e-3 for j in range(k)])
    s_all, i_all = signal_interference_w(w, cov, hk)
    for j in range(k):
        sj, ij = beam_signal_interference_w(hk[j], w, tx.energy_beams, j)
        assert sj == pytest.approx(s_all[j], rel=1e-12) and ij == pytest.approx(i_all[j], rel=1e-12)


def test_seeded_streams_are_the_documented_entropy() -> None:
    """Bit for bit the streams runs were recorded with (changing one changes every run)."""
    same = [
        (wind_rng(7, 2, 3), np.random.default_rng([7, 3, 2])),
        (wind_rng(7, 2), np.random.default_rng([7, 0, 2])),
        (entry_point_rng(7, 4), np.random.default_rng([7, 4, 0])),
        (random_ps_rng(7), np.random.default_rng([7, 0, 0, 2])),
        (tool_rng(7), np.random.default_rng(7)),
    ]
    for got, want in same:
        assert got.random(5).tolist() == want.random(5).tolist()
    assert decode_uniform(7, 2, 40) == np.random.default_rng([7, 0, 2, 40, 1]).random()
    assert decode_uniform(7, 2, 40, 3) == np.random.default_rng([7, 3, 2, 40, 1]).random()


def test_slot_request_for_scenario() -> None:
    sc = load_scenario()
    pos = [[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]]
    req = SlotRequest.for_scenario(sc, pos, 0.5, [1.0, 2.0, 3.0])
    want = SlotRequest.build(
        pos, [u.altitude_m for u in sc.uas], 0.5, [1.0, 2.0, 3.0], [u.eh_efficiency for u in sc.uas]
    )
    for name in ("position_m", "altitude_m", "rate_req", "mpc_cost", "eh_efficiency"):
        np.testing.assert_array_equal(getattr(req, name), getattr(want, name))
    last = sc.uas[-1]
    one = SlotRequest.for_scenario(sc, [[1.0, 2.0]], 0.1, uas_ids=[last.id])
    assert one.altitude_m.tolist() == [last.altitude_m] and one.eh_efficiency.tolist() == [last.eh_efficiency]
    with pytest.raises(KeyError):
        SlotRequest.for_scenario(sc, [[1.0, 2.0]], 0.1, uas_ids=[999])
