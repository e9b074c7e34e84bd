"""The per-slot decision of the base station: the one place where a slot's decision is computed.

:class:`SlotDecider` runs every UAS's controller step on its estimate, ``R_req = max(R_st,
D/l, SE threshold)``, the beamforming optimiser (warm-started from the previous slot) and
builds the decision record the station logs. The station (:class:`gcs_bs.station.Station`)
and ``lawn-swipt verify`` (:func:`gcs_bs.verify.verify_run`) both call it, so a
recomputation cannot drift from what flew.

No solver failure stops the station: when the beamforming solver raises or panics
(:class:`~gcs_bs.solver_guard.SolverFailure`) the slot flies the safe decision of
:mod:`gcs_bs.beamforming.fallback` (the next slot warm-starts from it), and the outcome carries a
:class:`~logs.records.SolverFailureRecord` with the solver's input (``lawn-swipt slot
--replay``), counted in ``solver_failures``. ``inject_solver_failure_every`` (tests only)
makes the first solver call of every N-th slot fail.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcs_bs.beamforming import BeamformingDecision, SlotOptimiser, SlotRequest
from gcs_bs.beamforming.budget import SlotBudget
from gcs_bs.beamforming.decision import SlotCertificate
from gcs_bs.beamforming.fallback import fallback_decision
from gcs_bs.control import Command
from gcs_bs.control.bank import make_controller_bank
from gcs_bs.control.linearise import ReferenceRates
from gcs_bs.errors import GcsError
from gcs_bs.planner import Reference
from gcs_bs.solver_guard import FaultInjector, SolverFailure, is_solver_panic
from logs.records import (
    BeamformingRecord,
    CertificateRecord,
    DecisionRecord,
    EstimateRecord,
    SolverFailureRecord,
    UasDecisionRecord,
)
from protocol.link import block_error_probability, required_rate
from protocol.scenario import Scenario
from protocol.seeding import random_ps_rng

__all__ = ["SlotDecider", "SlotOutcome"]


@dataclass(frozen=True, eq=False)
class SlotOutcome:
    """One slot's decision: the estimates it used, the commands and the beamforming decision.

    Its log record comes from :meth:`SlotDecider.record`, so the station sends the slot's
    datagrams before it spends time on what only the log needs."""

    slot: int
    ids: tuple[int, ...]
    estimates: dict[int, np.ndarray]
    commands: dict[int, Command]
    rate_req: np.ndarray
    decision: BeamformingDecision
    mpc_s: float
    beamforming_s: float
    solver_failure: SolverFailureRecord | None = None


def _certificate(c: SlotCertificate | None) -> CertificateRecord | None:
    """The decision record's form of the slot's dual certificate."""
    if c is None:
        return None
    return CertificateRecord(
        c.solves, c.fallbacks, c.infeasible, c.fallback, c.gap_rel, c.residual_rel, c.mu, c.lam, c.method
    )


def _matrix(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(map(tuple, a.tolist()))


class SlotDecider:
    """Controllers (one per UAS), the slot optimiser and their memory: a slot's decision, pure of I/O.

    With ``controller_worker`` the controllers run in a worker process while this one solves
    the beamforming (every scheme but ``fairness``, whose weights are the MPC costs, and with
    the MPC or PID, whose rates come from the reference): the same numbers, on two cores.
    Call :meth:`close` to stop the worker."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        scheme: str,
        controller: str,
        frame_bits: int,
        references: Mapping[int, Reference],
        controller_worker: bool = False,
        inject_solver_failure_every: int = 0,
        beam_budget: SlotBudget | None = None,
    ) -> None:
        self.scenario, self.scheme, self.controller_kind = scenario, scheme, controller
        self.frame_bits = int(frame_bits)
        self.refs = dict(references)
        self.bank = make_controller_bank(scenario, controller, self.refs, controller_worker)
        #: the beamforming starts before the controllers finish: rates from the reference
        self.overlapped = controller in ("mpc", "pid") and scheme != "fairness"
        self._rates = ReferenceRates(scenario.control.dt_s, scenario.control.min_speed_mps)
        for ref in self.refs.values():  # the tables now, not in the first slot (~8 ms a UAS)
            self._rates.table(ref)
        self.faults = FaultInjector(inject_solver_failure_every) if inject_solver_failure_every else None
        #: ``beam_budget``: when a slot's beamforming stops refining (real time; None in lockstep)
        self.optimiser = SlotOptimiser(scenario.base_station, scenario.link, faults=self.faults, budget=beam_budget)
        self.solver_failures = 0  # slots whose beamforming flew the fallback decision
        #: slots by beamforming outcome (``logs.records.SummaryRecord.beamforming_slots``)
        self.beamforming_slots = dict.fromkeys(
            ("certified", "fallback", "uncertified", "deadline", "dropped", "cut_short"), 0
        )
        self.mpc_fallbacks = 0  # controller steps whose QP failed (Command.status "fallback (...)")
        self.rng = random_ps_rng(seed)  # the random-ps scheme's draws
        self.previous: BeamformingDecision | None = None
        self.applied_u = {u.id: np.zeros(2) for u in scenario.uas}
        self.sent_u: dict[int, np.ndarray] = {}

    def decide(
        self,
        n: int,
        estimates: Mapping[int, np.ndarray],
        on_beamforming: Callable[[BeamformingDecision], None] | None = None,
    ) -> SlotOutcome:
        """The decision of slot ``n`` for the UAS of ``estimates`` (in that order).

        ``on_beamforming`` is called with the beamforming decision as soon as it is known (its
        beams are final), before waiting for the controller worker: the station encodes the
        transmit configuration there, off the slot's critical path."""
        s = self.scenario
        ids = list(estimates)
        t0 = time.perf_counter()
        self.bank.submit(n, estimates)
        commands: dict[int, Command] | None = None
        if self.overlapped:
            r_st = [self._rates(self.refs[k], n) for k in ids]
        else:
            commands = self.bank.collect()
            r_st = [commands[k].r_st_bits for k in ids]
        t1 = time.perf_counter()
        l = s.link.blocklength
        rate_req = np.array([required_rate(r, self.frame_bits, l, s.link.se_threshold_bps_hz) for r in r_st])
        # the MPC costs weigh only the fairness scheme's objective: the others get them afterwards
        costs = [max(commands[k].cost, 1e-12) for k in ids] if commands is not None else 1.0
        request = SlotRequest.for_scenario(s, [np.asarray(estimates[k])[:2] for k in ids], rate_req, costs, ids)
        previous = self.previous if self.previous is not None and self.previous.alpha.shape == (len(ids),) else None
        decision, failure = self._beamforming(n, ids, request, previous)
        self._count(decision, failure is not None)
        t2 = time.perf_counter()
        if on_beamforming is not None:
            on_beamforming(decision)
        if commands is None:
            commands = self.bank.collect()
            if any(commands[k].r_st_bits != r for k, r in zip(ids, r_st, strict=True)):
                raise GcsError("controller rates differ from the reference's: the overlap is not valid here")
            decision = replace(decision, mpc_cost=np.array([max(commands[k].cost, 1e-12) for k in ids], dtype=float))
        t3 = time.perf_counter()  # mpc_s: the time the controllers added to the slot, beside the beamforming
        self.previous = decision
        for k in ids:
            self.sent_u[k] = np.asarray(commands[k].u, dtype=float)
            self.mpc_fallbacks += commands[k].status.startswith("fallback")
        estimates_used = {k: np.array(estimates[k], dtype=float) for k in ids}  # a copy: the record comes later
        return SlotOutcome(
            n, tuple(ids), estimates_used, commands, rate_req, decision, (t1 - t0) + (t3 - t2), t2 - t1, failure
        )

    def _count(self, d: BeamformingDecision, failed: bool) -> None:
        """Count the slot's beamforming outcome (a solver failure's fallback is uncertified; a
        slot whose deadline passed before a certified point flew the safe decision)."""
        c, counts = d.certificate, self.beamforming_slots
        if d.deadline:
            counts["deadline"] += 1
        elif failed or c is None:
            counts["uncertified"] += 1
        else:
            counts["fallback" if c.fallback else "certified"] += 1
        counts["dropped"] += d.feasibility is not None and d.feasibility.method != "none"
        counts["cut_short"] += d.cut_short

    def _beamforming(
        self, n: int, ids: list[int], request: SlotRequest, previous: BeamformingDecision | None
    ) -> tuple[BeamformingDecision, SolverFailureRecord | None]:
        """The optimiser's decision, or after a solver failure the safe one and its record."""
        if self.faults is not None:
            self.faults.arm(n)
        try:
            return self.optimiser.solve(request, self.scheme, previous, self.rng), None
        except SolverFailure as exc:
            failure = exc
        except BaseException as exc:  # a panic from a solver call no guard wraps yet
            if not is_solver_panic(exc):
                raise
            failure = SolverFailure("unguarded solver", f"panic: {exc}")
        self.solver_failures += 1
        decision, fallback = fallback_decision(self.optimiser, request, self.scheme, previous)
        record = SolverFailureRecord(
            slot=n,
            t_s=n * self.scenario.control.dt_s,
            scheme=self.scheme,
            solver=failure.solver,
            error=failure.detail,
            injected=failure.injected,
            fallback=fallback,
            uas_ids=tuple(ids),
            position_m=tuple((float(p[0]), float(p[1])) for p in request.position_m),
            altitude_m=tuple(request.altitude_m.tolist()),
            rate_req_bits_per_use=tuple(request.rate_req.tolist()),
            mpc_cost=tuple(request.mpc_cost.tolist()),
            eh_efficiency=tuple(request.eh_efficiency.tolist()),
            previous_alpha=None if previous is None else tuple(previous.alpha.tolist()),
            previous_served=None if previous is None else tuple(bool(v) for v in previous.served),
            previous_probe_age=0 if previous is None else previous.probe_age,
            previous_probe_gained=False if previous is None else previous.probe_gained,
        )
        return decision, record

    def record(self, out: SlotOutcome) -> DecisionRecord:
        """The decision record of ``out`` for the log (``/gcs/decision``), with the block error
        probability the GCS predicts for each UAS's command frame."""
        link = self.scenario.link
        l = link.blocklength
        eps_pred = block_error_probability(out.decision.sinr, self.frame_bits / l, l, link.fbl_formula)
        return self._record(
            out.slot,
            out.slot * self.scenario.control.dt_s,
            list(out.ids),
            out.estimates,
            out.commands,
            out.rate_req,
            out.decision,
            eps_pred,
        )

    def wait_ready(self) -> None:
        """Block until the controllers are set up (a worker process has imported)."""
        self.bank.wait_ready()

    def close(self) -> None:
        """Stop the controller worker, if any."""
        self.bank.close()

    def absorb(self, decoded: Mapping[int, bool]) -> None:
        """Keep each controller's memory equal to what its vehicle flew: ``decoded[k]`` of the slot's report."""
        hold = self.scenario.link.decode_failure_policy == "hold"
        for k, ok in decoded.items():
            if ok:
                self.applied_u[k] = self.sent_u[k]
            else:
                self.applied_u[k] = self.applied_u[k] if hold else np.zeros(2)
                self.bank.reset(k, self.applied_u[k])

    def _record(
        self,
        n: int,
        t_s: float,
        ids: list[int],
        estimates: Mapping[int, np.ndarray],
        commands: dict[int, Command],
        rate_req: np.ndarray,
        d: BeamformingDecision,
        eps_pred: np.ndarray,
    ) -> DecisionRecord:
        uas = []
        for i, k in enumerate(ids):
            est, c = np.asarray(estimates[k], dtype=float), commands[k]
            uas.append(
                UasDecisionRecord(
                    id=k,
                    estimate=EstimateRecord(float(est[0]), float(est[1]), float(est[2]), float(est[3])),
                    u_mps2=(float(c.u[0]), float(c.u[1])),
                    alpha=float(d.alpha[i]),
                    sinr=float(d.sinr[i]),
                    g_min=float(d.g_min[i]),
                    rate_bits_per_use=float(d.rate_bits[i]),
                    rate_req_bits_per_use=float(rate_req[i]),
                    eps=float(eps_pred[i]),
                    harvested_power_w=float(d.harvested_w[i]),
                    received_power_w=float(d.received_w[i]),
                    mpc_cost=float(c.cost),
                    r_st_bits=float(c.r_st_bits),
                    mpc_status=c.status,
                    served=bool(d.served[i]),
                    feasible=bool(d.feasible[i]),
                    reason=d.reason[i],
                )
            )
        objective = d.normalised_objective
        return DecisionRecord(
            slot=n,
            t_s=t_s,
            fbl_formula=self.scenario.link.fbl_formula,
            rate_req_bits_per_use=float(np.max(rate_req)),
            g_min=float(np.max(d.g_min)),
            frame_bits=self.frame_bits,
            scheme=d.scheme,
            controller=self.controller_kind,
            uas=tuple(uas),
            beamforming=BeamformingRecord(
                status=",".join(d.solver_status),
                objective=d.sum_harvested_w,
                total_power_w=d.total_power_w,
                iterations=d.iterations,
                objective_history=tuple(d.objective_history),
                sdp_rank=tuple(d.sdp_rank.tolist()),
                probe_age=d.probe_age,
                probe_gained=d.probe_gained,
                w_re=_matrix(np.real(d.w)),
                w_im=_matrix(np.imag(d.w)),
                v_re=_matrix(np.real(d.cov_w)),
                v_im=_matrix(np.imag(d.cov_w)),
                certificate=_certificate(d.certificate),
                search_solves=d.search_solves,
                **_feasibility_fields(d),
                cut_short=d.cut_short,
                deadline=d.deadline,
            ),
            objective=objective if math.isfinite(objective) else None,
            status="ok" if d.all_feasible else "degraded",
        )


def _feasibility_fields(d: BeamformingDecision) -> dict[str, Any]:
    """The decision record's fields of the exact stream test (none when it did not run)."""
    c = d.feasibility
    if c is None:
        return {}
    finite = math.isfinite(c.kept_power_w)
    return {
        "feasibility_method": c.method,
        "min_power_lower_w": c.full_lower_w,
        "min_power_w": c.kept_power_w if finite else None,
        "floors_dropped": c.floors_dropped,
    }
