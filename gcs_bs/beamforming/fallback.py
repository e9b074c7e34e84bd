"""The safe decision of a slot whose solver failed: no solver, only closed forms.

Two candidates, each finished like any scheme (the exact rank-one construction, then the
closed-form split for the rank-one beams and the predicted link, so the decision is
self-consistent and within Pmax):

* ``previous`` - the previous slot's beams ``w_k`` and V (same UAS), rescaled to Pmax, at
  this slot's channels (the geometry moves a few metres a slot, so they still point close);
* ``mrt`` - maximum-ratio beams sharing Pmax equally (the AO's own default start).

The one serving more UAS feasibly wins, then the larger harvest. A UAS that cannot be served
with these beams gets a reason, as in any degraded slot; nothing here can fail on a solver.

The same candidates are a slot's safe decision when its deadline passed before a certified
point (:func:`deadline_decision`, ``gcs_bs.beamforming.budget``): then the streams the previous
slot's exact test dropped stay dropped (its certificate carries over, so the next slot's test
and AO start warm from it, as after any slot), and the split search's curvature carries over.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Protocol

import numpy as np

from gcs_bs.beamforming.decision import BeamformingDecision, FeasibilityCertificate, SlotRequest
from gcs_bs.beamforming.problem import AoResult, SlotProblem

__all__ = ["deadline_decision", "fallback_decision", "warm_stub"]


class SlotOptimiser(Protocol):
    """What of ``gcs_bs.beamforming.optimiser.SlotOptimiser`` the safe decisions use (a
    protocol: the optimiser calls :func:`deadline_decision`, so this module cannot import it)."""

    def problem(self, request: SlotRequest) -> tuple[SlotProblem, list[str]]: ...

    def _finish(
        self,
        scheme: str,
        problem: SlotProblem,
        res: AoResult,
        reasons: list[str],
        t0: float,
        probe_age: int,
        certificate: FeasibilityCertificate | None = None,
    ) -> BeamformingDecision: ...


def _mrt_blocks(problem: SlotProblem) -> np.ndarray:
    """``W_k = (Pmax / K) u_k u_k^H`` with ``u_k = h_k / |h_k|``, V = 0; ``(K + 1, Nt, Nt)``."""
    h = problem.h
    k, nt = h.shape
    u = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    blocks = np.zeros((k + 1, nt, nt), dtype=complex)
    blocks[:k] = problem.pmax_w / k * np.einsum("ki,kj->kij", u, np.conj(u))
    return blocks


def _previous_blocks(problem: SlotProblem, previous: BeamformingDecision) -> np.ndarray | None:
    """The previous slot's ``w_k w_k^H`` and V scaled to Pmax, if it had the same shape."""
    k, nt = problem.h.shape
    if previous.w.shape != (k, nt) or previous.total_power_w <= 0.0:
        return None
    blocks = np.zeros((k + 1, nt, nt), dtype=complex)
    blocks[:k] = np.einsum("ki,kj->kij", previous.w, np.conj(previous.w))
    blocks[k] = previous.cov_w
    return blocks * (problem.pmax_w / previous.total_power_w)


def _safest(
    optimiser: SlotOptimiser, problem: SlotProblem, reasons: list[str], previous: BeamformingDecision | None, t0: float
) -> BeamformingDecision:
    """The candidate serving the most UAS feasibly, then the most harvest (module docstring)."""
    candidates = [("mrt", _mrt_blocks(problem))]
    if previous is not None and (blocks := _previous_blocks(problem, previous)) is not None:
        candidates.insert(0, ("previous", blocks))
    best: tuple[tuple[int, float], BeamformingDecision] | None = None
    zeros = np.zeros(problem.n_uas)
    for name, blocks in candidates:
        res = AoResult(True, blocks, zeros, 0, (), (), (f"fallback:{name}",), 0.0)
        # the optimiser's own finish: rank-one beams, closed-form split, predicted link
        why = list(reasons)
        d = optimiser._finish("mrt", problem, res, why, t0, 0)
        bad = problem.served & ~(np.isfinite(d.alpha) & (d.alpha > 0.0))
        if np.any(bad):  # no split reaches g_min with these beams (the closed form went negative)
            for i in np.flatnonzero(bad):
                why[i] = f"the {name} beams do not reach g_min here: no data stream this slot"
            d = optimiser._finish("mrt", replace(problem, served=problem.served & ~bad), res, why, t0, 0)
        key = (int(np.sum(d.feasible)), d.sum_harvested_w if math.isfinite(d.sum_harvested_w) else 0.0)
        if best is None or key > best[0]:
            best = (key, d)
    assert best is not None
    return best[1]


def fallback_decision(
    optimiser: SlotOptimiser,
    request: SlotRequest,
    scheme: str,
    previous: BeamformingDecision | None,
) -> tuple[BeamformingDecision, str]:
    """The slot's safe decision, labelled ``scheme``, and which candidate it is."""
    t0 = time.perf_counter()
    problem, reasons = optimiser.problem(request)
    d = _safest(optimiser, problem, reasons, previous, t0)
    return replace(
        d,
        scheme=scheme,
        solver_status=("solver_failure", *d.solver_status),
        objective_history=(d.sum_harvested_w,),
        harvest_history_w=(d.sum_harvested_w,),
        wall_time_s=time.perf_counter() - t0,
        reason=tuple(r or "" for r in d.reason),
    ), d.solver_status[0].removeprefix("fallback:")


def deadline_decision(
    optimiser: SlotOptimiser,
    problem: SlotProblem,
    reasons: list[str],
    scheme: str,
    previous: BeamformingDecision | None,
    t0: float,
) -> BeamformingDecision:
    """The safe decision of a slot whose deadline passed (module docstring): flagged
    ``deadline`` and ``cut_short``, its status ``deadline, fallback:<candidate>``."""
    feasibility, curvature = None, None
    if previous is not None and previous.alpha.shape == (problem.n_uas,):
        feasibility, curvature = previous.feasibility, previous.search_curvature
        if feasibility is not None and feasibility.method != "none":
            kept = problem.served & previous.served
            for i in np.flatnonzero(problem.served & ~kept):
                reasons[i] = (
                    f"{previous.reason[i] or 'dropped'} [the previous slot's test: this slot's deadline came first]"
                )
            problem = replace(problem, served=kept)
    d = _safest(optimiser, problem, reasons, previous, t0)
    return replace(
        d,
        scheme=scheme,
        solver_status=("deadline", *d.solver_status),
        objective_history=(d.sum_harvested_w,),
        harvest_history_w=(d.sum_harvested_w,),
        wall_time_s=time.perf_counter() - t0,
        reason=tuple(r or "" for r in d.reason),
        probe_age=0 if previous is None else previous.probe_age,
        probe_gained=False,
        search_curvature=curvature,
        feasibility=feasibility,
        cut_short=True,
        deadline=True,
    )


def warm_stub(alpha: np.ndarray, served: np.ndarray, probe_age: int, probe_gained: bool) -> BeamformingDecision:
    """A previous decision carrying only what a warm start reads (the split, who was served
    and the probe state): how ``lawn-swipt slot --replay`` restarts a logged slot as it ran."""
    k = int(alpha.shape[0])
    z = np.zeros(k)
    return BeamformingDecision(
        scheme="replay",
        fbl_formula="correct",
        w=np.zeros((k, 1), dtype=complex),
        cov_w=np.zeros((1, 1), dtype=complex),
        alpha=np.asarray(alpha, dtype=float),
        sinr=z,
        g_min=z,
        rate_bits=z,
        rate_req=z,
        block_error=z,
        received_w=z,
        harvested_w=z,
        served=np.asarray(served, dtype=bool),
        feasible=np.zeros(k, dtype=bool),
        reason=("",) * k,
        mpc_cost=np.ones(k),
        iterations=0,
        objective_history=(),
        harvest_history_w=(),
        solver_time_s=0.0,
        wall_time_s=0.0,
        solver_status=(),
        sdp_rank=np.zeros(k, dtype=int),
        probe_age=int(probe_age),
        probe_gained=bool(probe_gained),
    )
