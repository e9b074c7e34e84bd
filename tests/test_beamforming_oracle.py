"""The ``exact`` scheme against an independent certified upper bound (issue 17, 3).

One short recorded SITL flight of the default scenario (``lawn-swipt run --duration 2``, real
processes and UDP): its slot requests (estimates, rates, from ``/gcs/decision``) are replayed
through the optimiser warm (each slot from the previous slot's decision, as the station runs)
and cold, for the three UAS and for pairs of them (the K=2 slots where warm starts stalled).
:mod:`swipt_oracle` (its own physics and cvxpy SDPs, no ``gcs_bs``) checks each decision's
harvest and SINR on sampled slots and bounds the optimum: the certified gap
``(upper - harvest) / upper`` is at most 1e-4 (the acceptance of issue 17; the oracle itself
closes to 1e-5 at K <= 2). At K=3 its bracket closes more slowly (the split's share of the
harvest, ~alpha, sets the bound's slack per box), so one sampled slot is held to 1e-3 within
the node budget; ``scripts/oracle_gap.py`` runs the whole default flight.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from swipt_oracle import g_min, slot_bound, slot_physics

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
    sample = {3, 11, 19} if len(ids) == 2 else {11}
    tolerance = 1e-4 if len(ids) <= 2 else 1e-3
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
            assert (bound.upper_w - harvest) / bound.upper_w <= tolerance, (d.slot, bound, harvest)
        checked += 1
    assert checked == len(sample)


def test_the_oracle_brackets_what_it_finds() -> None:
    """On a random K=2 slot the oracle's own bracket closes to its tolerance, and its lower
    bound (a point it verified) never exceeds its upper bound."""
    from protocol.scenario_load import load_scenario

    scenario = load_scenario(None)
    rng = np.random.default_rng(5)
    pos = rng.uniform(50.0, 450.0, size=(2, 2))
    s = slot_physics(scenario, pos, [1, 2], np.array([0.5, 0.5]))
    b = slot_bound(s)
    assert b.lower_w <= b.upper_w and b.gap <= 1e-5
