"""The ``exact`` scheme against an independent certified upper bound (issue 17, 3).

One short recorded SITL flight of the default scenario (``lawn-swipt run --duration 2``, real
processes and UDP): its slot requests (estimates, rates, from ``/gcs/decision``) are replayed
through the optimiser warm (each slot from the previous slot's decision, as the station runs)
and cold, for the three UAS and for pairs of them (the K=2 slots where warm starts stalled).
:mod:`swipt_oracle` (its own physics, cvxpy SDPs and dual function, no ``gcs_bs``) checks
each decision's harvest and SINR on sampled slots and bounds the optimum: the certified gap
``(upper - harvest) / upper`` is at most 1e-4 in each sampled slot. Issue 17 asks for 1e-4 in
>= 99 % of a flight's slots and 1e-3 in all; over the whole default flight (``scripts/
oracle_gap.py``) the worst slot is below 1e-4, so a handful of sampled slots is held to 1e-4
each, and the oracle's own bracket (1e-6, its default) is far inside that.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from swipt_oracle import dual_bound, g_min, slot_bound, slot_physics

from gcs_bs.beamforming import SlotOptimiser
from gcs_bs.beamforming.decision import BeamformingDecision, SlotRequest
from logs import open_run
from logs.records import DecisionRecord

CLI = [sys.executable, "-m", "lawn_swipt.cli"]


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, list[DecisionRecord]]:
    out = tmp_path_factory.mktemp("oracle") / "run"
    res = subprocess.run(
        [*CLI, "run", "--duration", "2", "--out", str(out), "--seed", "7"], capture_output=True, text=True, timeout=240
    )
    assert res.returncode == 0, res.stderr
    run = open_run(out)
    return run.scenario_value, run.records(DecisionRecord, "gcs")


def _request(scenario: object, d: DecisionRecord, ids: list[int]) -> SlotRequest:
    uas = [d.for_uas(k) for k in ids]
    return SlotRequest.for_scenario(
        scenario,  # type: ignore[arg-type]
        [(u.estimate.x_m, u.estimate.y_m) for u in uas if u is not None],
        [u.rate_req_bits_per_use for u in uas if u is not None],
        1.0,
        ids,
    )


def _independent_harvest(scenario: object, req: SlotRequest, ids: list[int], dec: BeamformingDecision) -> float:
    """The decision's harvest (W) by the oracle's physics, its SINRs checked against g_min."""
    s = slot_physics(scenario, req.position_m, ids, req.rate_req)
    pmax_w = 10.0 ** (scenario.base_station.pmax_dbm / 10) * 1e-3  # type: ignore[attr-defined]
    h = s.h * math.sqrt(s.noise_w / pmax_w)  # the physical channels (slot_physics normalises)
    scale = 1.0 / s.noise_w
    own = np.abs(np.conj(h) @ dec.w.T) ** 2 * scale  # (K users, K beams), SNR
    sig = np.diag(own)
    energy = np.real(np.einsum("ki,ij,kj->k", np.conj(h), dec.cov_w, h)) * scale
    p = own.sum(axis=1) + energy + 1.0
    alpha = dec.alpha
    sinr = alpha * sig / (alpha * (p - sig) + s.n_p)
    link = scenario.link  # type: ignore[attr-defined]
    g = np.array([g_min(float(r), link.blocklength, link.target_eps) for r in req.rate_req])
    assert np.all(sinr >= g * (1 - 1e-6)), (sinr, g)
    assert dec.total_power_w <= pmax_w * (1 + 1e-9)
    return float(np.sum(s.eta * (1 - alpha) * p) * s.noise_w)


@pytest.mark.parametrize("ids", [[1, 2, 3], [2, 3], [1, 3]])
def test_exact_is_within_1e_4_of_the_certified_optimum_warm_and_cold(
    flight: tuple[object, list[DecisionRecord]], ids: list[int]
) -> None:
    scenario, decisions = flight
    opt_warm, opt_cold = (
        SlotOptimiser(scenario.base_station, scenario.link),
        SlotOptimiser(  # type: ignore[attr-defined]
            scenario.base_station,  # type: ignore[attr-defined]
            scenario.link,  # type: ignore[attr-defined]
        ),
    )
    sample = {3, 11, 19}
    cache: dict = {}
    previous, checked = None, 0
    for d in decisions[:20]:
        req = _request(scenario, d, ids)
        previous = opt_warm.solve(req, "exact", previous)
        if d.slot not in sample:
            continue
        cold = opt_cold.solve(req, "exact")
        bound = slot_bound(slot_physics(scenario, req.position_m, ids, req.rate_req), cache=cache)
        for dec in (previous, cold):
            assert dec.all_feasible
            harvest = _independent_harvest(scenario, req, ids, dec)
            assert harvest == pytest.approx(dec.sum_harvested_w, rel=1e-9)
            assert harvest <= bound.upper_w
            assert (bound.upper_w - harvest) / bound.upper_w <= 1e-4, (d.slot, bound, harvest)
        assert bound.gap <= 1e-6, bound
        checked += 1
    assert checked == len(sample)


@pytest.mark.parametrize("k", [2, 4])
def test_the_oracle_brackets_what_it_finds(k: int) -> None:
    """On a random slot (K=2, and K=4 with a fourth UAS like the others) the oracle's own
    bracket closes to its tolerance, its lower bound (a point it verified) never exceeds its
    upper bound, and the dual function bounds that point for any multipliers (weak duality:
    the certificate does not depend on the solver that proposed them)."""
    import dataclasses
    import types

    from protocol.scenario_load import load_scenario

    scenario = load_scenario(None)
    if k > len(scenario.uas):
        extra = dataclasses.replace(scenario.uas[-1], id=max(u.id for u in scenario.uas) + 1)
        scenario = types.SimpleNamespace(
            base_station=scenario.base_station, link=scenario.link, uas=(*scenario.uas, extra)
        )
    rng = np.random.default_rng(5)
    pos = rng.uniform(50.0, 450.0, size=(k, 2))
    s = slot_physics(scenario, pos, [u.id for u in scenario.uas[:k]], np.full(k, 0.5))
    b = slot_bound(s)
    assert b.lower_w <= b.upper_w and b.gap <= 1e-6 and b.inaccurate == 0
    q, _ = np.linalg.qr(s.h.T)
    coef = (np.conj(q).T @ s.h.T).T
    lo, hi = np.maximum(1.0, s.pe / s.eta), np.real(np.sum(s.h * np.conj(s.h), axis=1)) + 1.0
    for _ in range(20):
        mult = np.concatenate([rng.normal(0.0, 2.0, k), rng.exponential(1.0, k)])
        assert dual_bound(s, coef, lo, hi, mult) * s.noise_w >= b.lower_w


def test_the_bound_brackets_the_closed_form_optimum_of_one_uas() -> None:
    """One UAS: all the power on its beam maximises both its received power and its signal,
    so the optimum is closed-form, eta (1 - n_p / X) (|h|^2 + 1) with X = |h|^2 / g - 1, and
    the certified bracket (1e-6) must hold it, far and near."""
    from protocol.scenario_load import load_scenario

    scenario = load_scenario(None)
    cache: dict = {}
    for pos in ([[210.0, 205.0]], [[420.0, 40.0]]):
        s = slot_physics(scenario, np.array(pos), [1], np.array([0.8]))
        h2 = float(np.sum(np.abs(s.h) ** 2))
        exact = s.eta[0] * (1.0 - s.n_p / (h2 / s.g[0] - 1.0)) * (h2 + 1.0) * s.noise_w
        b = slot_bound(s, cache=cache)
        assert b.lower_w <= exact * (1 + 1e-12) and exact <= b.upper_w * (1 + 1e-12) and b.gap <= 1e-6, (exact, b)
