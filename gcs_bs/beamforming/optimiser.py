"""The per-slot SWIPT optimiser of Section V-B: alternating beamforming and power splitting.

``SlotOptimiser.solve(request, scheme, previous)`` returns a :class:`BeamformingDecision`.
Schemes (paper Section VI):

* ``exact`` - for fixed alpha the beam problem with ``SINR_k >= g_min`` is a linear SDP
  (Clarabel, built once per shape); for fixed beams alpha has a closed form; alternated
  until the objective changes by less than ``tolerance`` (relative) or ``max_iterations``.
* ``paper`` - Algorithm 2 as written: SDR + SCA problem ``p4`` and problem ``p6`` in cvxpy.
* ``fairness`` - maximise ``min_k P^e_k / ell_k`` (same AO, epigraph SDP).
* ``mrt`` - MRT beam directions, optimised beam powers (an LP) and split.
* ``random-ps`` - alpha drawn uniformly in (0, 1) from the seeded generator, beams optimised.

Every scheme ends with the exact rank-one construction (NOTES 5). Infeasibility never
raises: a UAS that cannot reach ``g_min`` even alone at Pmax, or that is jointly
infeasible with the others, gets no data stream this slot (its beam power is energy,
alpha = 0) and is flagged; an unreachable ``P^e_min`` drops that UAS's EH floor, flagged.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from gcs_bs.beamforming.ao import conic_ao
from gcs_bs.beamforming.budget import SlotBudget, SlotClock, SlotDeadline, is_deadline, preempting
from gcs_bs.beamforming.conic import BeamConic
from gcs_bs.beamforming.decision import (
    SCHEMES,
    BeamformingDecision,
    BeamformingError,
    FeasibilityCertificate,
    SlotRequest,
)
from gcs_bs.beamforming.dual import warm_up
from gcs_bs.beamforming.dual_conic import BEAM_SOLVERS, CertificateLog, DualConic
from gcs_bs.beamforming.fallback import deadline_decision
from gcs_bs.beamforming.feasibility import MinPower, min_power, servable_subsets
from gcs_bs.beamforming.geometry import (
    ReducedChannels,
    closed_form_alpha,
    numerical_rank,
    rank_one_construction,
    reduce_channels,
    unitary_real_transform,
)
from gcs_bs.beamforming.probe import AoState, ProbePolicy
from gcs_bs.beamforming.problem import AoResult, SlotProblem, alpha_max, fbl_formula_factor
from gcs_bs.solver_guard import FaultInjector
from protocol.link import (
    SinrThresholds,
    block_error_probability,
    channel_matrix,
    fbl_rate,
    harvested_power_w,
    signal_interference_w,
    sinr,
)
from protocol.scenario import BaseStation, LinkSettings

__all__ = ["SlotOptimiser", "solve_slot"]

#: An AO start: the split it starts from (NaN: the default split there; None: the default
#: split everywhere) and the probe policy's state for the run.
_Start = tuple[np.ndarray | None, AoState]


class SlotOptimiser:
    """Solves slots for one BS and link configuration, caching solver structures per shape."""

    def __init__(
        self,
        bs: BaseStation,
        link: LinkSettings,
        *,
        max_iterations: int = 20,
        tolerance: float = 1e-6,
        warm_tolerance: float = 1e-4,
        probe_interval: int = 10,
        beam_solver: str = "dual",
        search_factor: float = 0.1,
        max_search_solves: int = 12,
        faults: FaultInjector | None = None,
        budget: SlotBudget | None = None,
    ) -> None:
        if probe_interval < 1:
            raise BeamformingError(f"probe_interval must be >= 1 slot, got {probe_interval}")
        fbl_formula_factor(link.fbl_formula)  # an unknown formula is an error here, not at the first slot
        if beam_solver not in BEAM_SOLVERS:
            raise BeamformingError(f"unknown beam solver {beam_solver!r} (choose from {', '.join(BEAM_SOLVERS)})")
        #: ``beam_solver``: ``dual`` solves the fixed-alpha SDP without fairness by its dual
        #: (certified each call, Clarabel as fallback; ``dual_conic``), ``clarabel`` by Clarabel.
        self.beam_solver = beam_solver
        if beam_solver == "dual":
            warm_up()  # the compiled kernels loaded now, not in the first slot (~0.5 s a process)
        self.certificates = CertificateLog()
        self.bs, self.link = bs, link
        self.max_iterations = max_iterations
        #: ``tolerance``: a cold start iterates until an iteration gains less than this
        #: (relative). ``warm_tolerance``: a slot warm-started from the previous one stops
        #: there: in steady flight one AO iteration a slot, the optimum being tracked across
        #: slots (the real-time-iteration idea of NMPC). ``probe_interval``: a warm slot probes
        #: other splits only if the previous slot's probes gained, or this many slots after the
        #: last probe (1 probes every slot). ``lawn-swipt bench slot`` measures the trade.
        self.policy = ProbePolicy(tolerance, warm_tolerance, probe_interval)
        #: the quasi-Newton split search after the AO (``exact``): it stops once a step's
        #: predicted gain is below ``search_factor`` times the AO's tolerance (relative: 1e-7
        #: cold, 1e-5 warm) or after ``max_search_solves`` solves (0: no search, the AO alone).
        self.search_factor, self.max_search_solves = search_factor, max_search_solves
        self._curvature: np.ndarray | None = None
        self._conics: dict[tuple[str, int, int, bool], BeamConic] = {}
        #: every solver call is guarded (a failure raises SolverFailure, for the caller's
        #: fallback); ``faults`` injects failures for tests (gcs_bs.solver_guard)
        self.faults = faults
        #: ``budget``: when a slot's solve may stop refining (:mod:`~gcs_bs.beamforming.budget`;
        #: None: never, the lockstep default); ``_clock`` counts the current slot against it
        self.budget = budget
        self._clock = SlotClock(None)
        #: the current slot's warm start for the drop decision: the previous slot's kept set,
        #: its split and probe state (None: no previous drop decision to start from)
        self._warm_drop: tuple[np.ndarray, np.ndarray, AoState] | None = None
        #: a real-time slot's AO on the previous slot's kept set, solved before this slot's drop
        #: decision (:meth:`_keep_first`): the certified point the deadline falls back on
        self._kept_first: tuple[AoResult, SlotProblem] | None = None
        #: the previous slot's dual point of the whole set's test (its feasibility certificate)
        self._whole_start: np.ndarray | None = None
        self._gmin = SinrThresholds(link.blocklength, link.target_eps, link.fbl_formula)
        self._real_transform = unitary_real_transform(bs.n_antennas)

    # ---------------------------------------------------------------------------------
    def g_min(self, rate_req: np.ndarray) -> np.ndarray:
        """``g_min`` per UAS for the link's blocklength, target eps and FBL formula (cached)."""
        return np.array([self._gmin(float(rate)) for rate in rate_req], dtype=float).reshape(rate_req.shape)

    def _conic(self, kind: str, k: int, r: int, fairness: bool) -> BeamConic:
        key = (kind, k, r, fairness)
        if key not in self._conics:
            if kind == "psd" and not fairness and self.beam_solver == "dual":
                self._conics[key] = DualConic(k, r, self.certificates, self.faults)
            else:
                self._conics[key] = BeamConic(kind, k, r, fairness, self.faults)  # type: ignore[arg-type]
        return self._conics[key]

    def problem(self, request: SlotRequest) -> tuple[SlotProblem, list[str]]:
        """The slot's problem, its streams and EH floors cut to what each UAS can reach alone,
        and the reason for every cut."""
        bs = self.bs
        h = channel_matrix(bs, request.position_m, request.altitude_m)
        red = reduce_channels(h, bs.pmax_w, bs.noise_w, self._real_transform)
        g = self.g_min(request.rate_req)
        n_p = bs.processing_noise_w / bs.noise_w
        pe = self.link.pe_min_w / bs.noise_w
        served, eh_active, reasons = _precheck(red, g, request.eh_efficiency, n_p, pe)
        problem = SlotProblem(
            h=h,
            red=red,
            g_min=g,
            eta=request.eh_efficiency,
            ell=request.mpc_cost,
            rate_req=request.rate_req,
            n_p=n_p,
            pe=pe,
            pmax_w=bs.pmax_w,
            noise_w=bs.noise_w,
            served=served,
            eh_active=eh_active,
        )
        return problem, reasons

    # ---------------------------------------------------------------------------------
    def solve(
        self,
        request: SlotRequest,
        scheme: str = "exact",
        previous: BeamformingDecision | None = None,
        rng: np.random.Generator | None = None,
    ) -> BeamformingDecision:
        """One slot: beams, energy covariance and PS ratios for the estimated positions."""
        if scheme not in SCHEMES:
            raise BeamformingError(f"unknown scheme {scheme!r} (choose from {', '.join(SCHEMES)})")
        if scheme == "random-ps" and rng is None:
            raise BeamformingError("the random-ps scheme needs a seeded numpy Generator")
        t0 = time.perf_counter()
        self.certificates.clear()
        self._clock = SlotClock(_hard_limit_if_safe(self.budget, previous, request.n_uas))
        #: the previous slot's split-search curvature scales this slot's first step
        self._curvature = None if previous is None else previous.search_curvature
        problem, reasons = self.problem(request)
        random_alpha = rng.uniform(0.0, 1.0, size=problem.n_uas) if rng is not None and scheme == "random-ps" else None
        starts = self._starts(scheme, problem.n_uas, previous, random_alpha)
        clock = self._clock
        self._kept_first = None
        try:
            with preempting(clock):
                with clock.phase("test"):
                    whole = self._whole_test(scheme, problem, previous)
                result, solved, certificate = self._solve_relaxing(scheme, problem, reasons, starts, whole)
        except (SlotDeadline, SystemError) as exc:  # the hard limit passed before a certified point
            if not is_deadline(exc):  # (the timer's signal inside a compiled call: a SystemError)
                raise
            if self._kept_first is not None and previous is not None:  # the kept set's certified point
                return self._finish_kept(scheme, problem, reasons, t0, previous)
            with clock.phase("finish"):
                d = deadline_decision(self, problem, list(reasons), scheme, previous, t0)
            return replace(d, certificate=self.certificates.summary(), cpu_s=clock.cpu_by_phase())
        age = self.policy.probe_age(result.probed, None if previous is None else previous.probe_age)
        with clock.phase("finish"):
            d = self._finish(scheme, solved, result, reasons, t0, age, certificate)
        return replace(d, cpu_s=clock.cpu_by_phase())

    def _finish_kept(
        self, scheme: str, problem: SlotProblem, reasons: list[str], t0: float, previous: BeamformingDecision
    ) -> BeamformingDecision:
        """The slot's decision on :meth:`_keep_first`'s point when the deadline passed during
        the drop decision: certified beams for the previous slot's kept set, which its
        certificate (carried over) proves servable then; flagged cut short."""
        assert self._kept_first is not None
        result, kept = self._kept_first
        for i in np.flatnonzero(problem.served & ~kept.served):
            reasons[i] = (
                f"{previous.reason[i] or 'dropped'} [the previous slot's test: this slot's deadline came first]"
            )
        age = self.policy.probe_age(result.probed, previous.probe_age)
        with self._clock.phase("finish"):
            d = self._finish(scheme, kept, result, reasons, t0, age, previous.feasibility)
        return replace(d, cut_short=True, cpu_s=self._clock.cpu_by_phase())

    def _starts(
        self, scheme: str, k: int, previous: BeamformingDecision | None, random_alpha: np.ndarray | None
    ) -> list[_Start]:
        """The AO's starts in turn: a random split; else the previous slot's, then the default."""
        policy = self.policy
        if previous is None or previous.alpha.shape != (k,):
            if random_alpha is not None:
                return [(random_alpha, policy.start("fixed", scheme))]
            return [(None, policy.start("cold", scheme))]
        probes = policy.warm_probes(previous.probe_gained, previous.probe_age)
        if random_alpha is not None:
            return [(random_alpha, policy.start("fixed", scheme, probes))]
        warm = np.where(previous.served & (previous.alpha > 0), previous.alpha, np.nan)
        return [(warm, policy.start("warm", scheme, probes)), (None, policy.start("cold", scheme))]

    def _whole_test(self, scheme: str, problem: SlotProblem, previous: BeamformingDecision | None) -> MinPower | None:
        """This slot's exact test of every reachable stream (``exact``), before the AO, when the
        warm start does not already serve them all: on a cold slot, after a slot that dropped
        streams (warm from its dual point) or when the reachable set changed. It lets
        :meth:`_solve_relaxing` skip the AO's starts on a set it proves unservable. Skipped
        (None) when the previous slot served the same set: the warm AO's certified solve is
        then the proof, and the test runs only if it fails. Also sets the drop decision's warm
        start (the previous slot's kept set and split)."""
        self._warm_drop = None
        self._whole_start = None
        if scheme != "exact":
            return None
        cert = None if previous is None else previous.feasibility
        if cert is not None and len(cert.full_lam) == problem.n_uas:
            self._whole_start = np.array(cert.full_lam, dtype=float)
        dropped = cert is not None and cert.method != "none"
        warm = previous is not None and previous.alpha.shape == (problem.n_uas,)
        if warm and not dropped and np.array_equal(previous.served, problem.served):  # type: ignore[union-attr]
            if cert is not None and cert.floors_dropped:
                # the previous slot served every stream without the EH floors: if this slot
                # must too, its AO without them starts from that split, warm (measured at
                # K=32: else 20 AO iterations a slot from the minimum-power split)
                assert previous is not None
                self._warm_drop = (previous.served & problem.served, *self._warm_split(scheme, previous))
            return None
        lam = None
        if warm and dropped and len(cert.full_lam) == problem.n_uas:  # type: ignore[union-attr]
            assert previous is not None and cert is not None
            lam = np.array(cert.full_lam, dtype=float)
            kept = previous.served & problem.served
            if np.any(kept):
                self._warm_drop = (kept, *self._warm_split(scheme, previous))
        self._clock.check()
        return min_power(problem.red.c, problem.g_min, 1.0 + problem.n_p, problem.served, start=lam)

    def _warm_split(self, scheme: str, previous: BeamformingDecision) -> tuple[np.ndarray, AoState]:
        """The previous slot's split (NaN where it served nothing) and its warm probe state."""
        alpha = np.where(previous.served & (previous.alpha > 0), previous.alpha, np.nan)
        probes = self.policy.warm_probes(previous.probe_gained, previous.probe_age)
        return alpha, self.policy.start("warm", scheme, probes)

    def _solve_relaxing(
        self,
        scheme: str,
        problem: SlotProblem,
        reasons: list[str],
        starts: list[_Start],
        whole: MinPower | None = None,
    ) -> tuple[AoResult, SlotProblem, FeasibilityCertificate | None]:
        """The AO from each start in turn; if none is feasible, the exact stream test decides
        whom to serve (:meth:`_decide_streams`); ``reasons`` gets each cut's reason.

        ``whole``: this slot's test of every reachable stream, when already run. If it proves
        them unservable (its certified lower bound is above Pmax) the AO's starts are skipped:
        a fixed-alpha beam problem feasible at any split, EH floors included, would be a point
        of the minimum-power problem at alpha = 1 without them (its rows' right-hand sides
        ``1 + n_p / alpha_k`` only fall as alpha_k rises to 1) within Pmax, which the bound
        excludes, so every start would fail."""
        if whole is not None and whole.lower > 1.0:
            attempt = AoResult.failed(_default_alpha(problem), ("skipped: certified unservable",), 0.0)
            self._keep_first(scheme, problem)
        else:
            attempt = self._first_ok(scheme, problem, starts)
            if attempt.ok:
                return attempt, problem, None
        fixed = starts[0][0] if starts[0][1].fixed_split else None  # random-ps keeps its split
        decided = self._decide_streams(scheme, problem, reasons, fixed, whole)
        if decided is not None:
            return decided
        # Not for the SDP schemes (the minimum-power point is a feasible start), but mrt's fixed
        # MRT directions may serve fewer streams than beamforming can: then, as before issue
        # 17, drop the weakest stream, then the EH floors, and again
        while True:
            problem = _relax(problem, reasons, attempt.statuses)
            attempt = self._first_ok(scheme, problem, starts)
            if attempt.ok:
                return attempt, problem, None

    def _keep_first(self, scheme: str, problem: SlotProblem) -> None:
        """Real time (a budget with a hard limit) only: the AO on the previous slot's kept set,
        warm from its split, before this slot's drop decision, so a certified point is in hand
        whatever the exact test costs (near the boundary of the servable sets its fixed points
        converge slowly: 30-60 ms measured late in the 20-UAS soak). The drop decision then
        reuses it when it keeps the same set (the same AO from the same start, as it would run
        it); if the deadline passes first, the slot ends on it (:meth:`solve`). The order of
        lockstep slots, with no hard limit, is unchanged."""
        self._kept_first = None
        warm = self._warm_drop
        if warm is None or not self._clock.has_deadline():
            return
        trial = replace(problem, served=warm[0].copy())
        alpha0 = np.where(trial.served & np.isfinite(warm[1]), warm[1], _default_alpha(trial))
        attempt = self._attempt(scheme, trial, alpha0, warm[2])
        if attempt.ok:
            self._kept_first = (attempt, trial)

    def _first_ok(self, scheme: str, problem: SlotProblem, starts: list[_Start]) -> AoResult:
        """The AO from each start in turn (a start's unserved or non-finite splits take the
        default): the first that solves, else the last attempt."""
        alpha0 = _default_alpha(problem)
        for start, state in starts:
            a0 = alpha0 if start is None else np.where(np.isfinite(start) & problem.served, start, alpha0)
            attempt = self._attempt(scheme, problem, a0, state)
            if attempt.ok:
                break
        return attempt

    def _decide_streams(
        self,
        scheme: str,
        problem: SlotProblem,
        reasons: list[str],
        fixed: np.ndarray | None = None,
        whole: MinPower | None = None,
    ) -> tuple[AoResult, SlotProblem, FeasibilityCertificate] | None:
        """Whom to serve when the AO's starts failed, by the exact minimum-power test
        (:mod:`~gcs_bs.beamforming.feasibility`): the most streams, then the most harvest.
        Each candidate set runs the AO from its minimum-power point (the previous slot's kept
        set from the previous split first, when it is a candidate), with the EH floors and,
        failing that, without them; a ``fixed`` split (``random-ps``) is tested and kept as
        it is. ``whole``: the test of every reachable stream, when already run. Once one
        candidate is solved a spent budget skips the rest. None if no candidate's AO succeeds."""
        red, g, n_p = problem.red, problem.g_min, problem.n_p
        with np.errstate(divide="ignore"):
            rhs = 1.0 + n_p if fixed is None else 1.0 + n_p / np.where(fixed > 0, fixed, 1e-300)
        warm = self._warm_drop if fixed is None else None
        kept = None if warm is None else warm[0]
        self._clock.check()
        with self._clock.phase("test"):
            if whole is None and fixed is None and self._whole_start is not None:
                # the whole set's test from the previous slot's dual point (the same fixed point,
                # fewer iterations: from 0 it took up to ~1 s at K=32 after a floor-free slot)
                whole = min_power(red.c, g, rhs, problem.served, start=self._whole_start)
            candidates, whole, method, tests = servable_subsets(
                red.c, g, rhs, problem.served, whole=whole, warm_kept=kept
            )
        if warm is not None:  # the previous slot's kept set first: its AO starts warm
            candidates = sorted(candidates, key=lambda t: not np.array_equal(t.served, warm[0]))
        best: tuple[AoResult, SlotProblem, MinPower, bool] | None = None
        for test in candidates:
            if best is not None and self._clock.exhausted():
                break
            trial = replace(problem, served=test.served.copy())
            start = warm if warm is not None and np.array_equal(test.served, warm[0]) else None
            first = self._kept_first
            if start is not None and first is not None:  # solved already, from the same start
                got: tuple[AoResult, SlotProblem, bool] | None = (first[0], first[1], False)
            else:
                got = self._from_min_power(scheme, trial, test, fixed, start)
            if got is not None and (best is None or got[0].harvest[-1] > best[0].harvest[-1]):
                best = (got[0], got[1], test, got[2])
        if best is None:
            return None
        result, chosen, test, floors_dropped = best
        to_w = problem.pmax_w
        for i in np.flatnonzero(problem.served & ~chosen.served):
            reasons[i] = (
                f"jointly infeasible at Pmax: serving all {int(np.sum(problem.served))} streams needs >= "
                f"{whole.lower * to_w:.4g} W (certified) > Pmax {to_w:.4g} W; the {int(np.sum(chosen.served))} "
                f"kept need {test.upper * to_w:.4g} W ({method}): no data stream this slot"
            )
        if floors_dropped:
            for i in np.flatnonzero(problem.eh_active):
                if not reasons[i]:
                    reasons[i] = "P^e_min unreachable with the streams served: EH floor dropped this slot"
        certificate = FeasibilityCertificate(
            method=method,
            full_lower_w=whole.lower * to_w,
            full_upper_w=whole.upper * to_w,
            kept_power_w=test.upper * to_w,
            tests=tests,
            floors_dropped=floors_dropped,
            full_lam=tuple(float(v) for v in whole.lam),
        )
        return result, chosen, certificate

    def _from_min_power(
        self,
        scheme: str,
        problem: SlotProblem,
        test: MinPower,
        fixed: np.ndarray | None = None,
        warm: tuple[np.ndarray, np.ndarray, AoState] | None = None,
    ) -> tuple[AoResult, SlotProblem, bool] | None:
        """The AO from the split at which the minimum-power point, scaled onto Pmax, meets
        every SINR row with slack (or from the ``fixed`` split); with the EH floors, else
        without them. ``warm``: the previous slot's split for this set (NaN where it had
        none: the minimum-power split there) and probe state, tried first."""
        for floors in (True, False):
            trial = problem if floors else problem.without_eh_floors()
            if not floors and not np.any(problem.eh_active):
                break
            if fixed is None:
                a0, state = _min_power_alpha(trial, test), self.policy.start("cold", scheme)
            else:
                a0, state = np.where(trial.served, fixed, 0.0), self.policy.start("fixed", scheme)
            if warm is not None:
                a_warm = np.where(trial.served & np.isfinite(warm[1]), warm[1], a0)
                attempt = self._attempt(scheme, trial, a_warm, warm[2])
                if attempt.ok:
                    return attempt, trial, not floors
            attempt = self._attempt(scheme, trial, a0, state)
            if attempt.ok:
                return attempt, trial, not floors
        return None

    def _attempt(self, scheme: str, problem: SlotProblem, alpha0: np.ndarray, state: AoState) -> AoResult:
        """One AO run from ``alpha0``."""
        k, r = problem.red.c.shape
        if scheme != "paper":
            kind = "mrt" if scheme == "mrt" else "psd"
            conic = self._conic(kind, k, r, scheme == "fairness")
            timed = self._clock.has_deadline()  # Clarabel's iterations ask the deadline too
            conic.stop, conic.hold = (self._clock.past_deadline, self._clock.held) if timed else (None, None)
            with self._clock.phase("ao"):
                return conic_ao(
                    problem,
                    conic,
                    alpha0,
                    state,
                    self.policy,
                    self.max_iterations,
                    self.search_factor,
                    self.max_search_solves,
                    self._curvature,
                    self._clock,
                )
        from gcs_bs.beamforming.paper import paper_ao  # cvxpy is heavy: import on use

        # SCA needs a feasible point to linearise at: the fixed-alpha SDP solution at alpha0.
        start = self._conic("psd", k, r, False).solve(problem, np.where(problem.served, alpha0, 0.0))
        if not start.ok:
            return AoResult.failed(alpha0, (f"start:{start.status}",), 0.0)
        return paper_ao(
            problem, self.link, alpha0, start.received, self.max_iterations, self.policy.tolerance, self.faults
        )

    # ---------------------------------------------------------------------------------
    def _finish(
        self,
        scheme: str,
        problem: SlotProblem,
        res: AoResult,
        reasons: list[str],
        t0: float,
        probe_age: int,
        certificate: FeasibilityCertificate | None = None,
    ) -> BeamformingDecision:
        """Rank-one construction, final split and the predicted per-UAS link."""
        bs, link = self.bs, self.link
        served, eh_active, eta, g = problem.served, problem.eh_active, problem.eta, problem.g_min
        w, cov, ranks = _beams(problem, res)
        s, i = signal_interference_w(w, cov, problem.h)
        p_r = s + i + bs.noise_w
        alpha = np.where(served, res.alpha, 0.0)
        if scheme not in ("paper", "random-ps"):  # the exact split for the rank-one beams
            a_max = alpha_max(eta, p_r, link.pe_min_w, eh_active)
            cf, _ = closed_form_alpha(s, i + bs.noise_w, g, bs.processing_noise_w, a_max)
            alpha = np.where(served, cf, 0.0)
        gamma = sinr(s, i, alpha, bs.noise_w, bs.processing_noise_w)
        p_e = harvested_power_w(eta, alpha, p_r)
        feasible = _feasibility(problem, gamma, p_e, link.pe_min_w, reasons)
        return BeamformingDecision(
            scheme=scheme,
            fbl_formula=link.fbl_formula,
            w=w,
            cov_w=cov,
            alpha=alpha,
            sinr=gamma,
            g_min=g,
            rate_bits=fbl_rate(gamma, link.blocklength, link.target_eps, link.fbl_formula),
            rate_req=problem.rate_req.copy(),
            block_error=block_error_probability(gamma, problem.rate_req, link.blocklength, link.fbl_formula),
            received_w=p_r,
            harvested_w=p_e,
            served=served.copy(),
            feasible=feasible,
            reason=tuple(reasons),
            mpc_cost=problem.ell.copy(),
            iterations=res.iterations,
            objective_history=res.objective,
            harvest_history_w=res.harvest,
            solver_time_s=res.solver_time_s,
            wall_time_s=time.perf_counter() - t0,
            solver_status=res.statuses,
            sdp_rank=ranks,
            probe_age=probe_age,
            probe_gained=res.probe_gained,
            certificate=self.certificates.summary(),
            search_solves=res.search_solves,
            search_curvature=res.search_curvature,
            feasibility=certificate,
            cut_short=self._clock.cut_short,
        )


def _hard_limit_if_safe(budget: SlotBudget | None, previous: BeamformingDecision | None, k: int) -> SlotBudget | None:
    """``budget``, without its hard limit when no safe decision stands behind it: no previous
    decision of the same UAS, or a solver failure's fallback (``gcs_bs.beamforming.fallback``);
    that slot then runs to its first certified point. A previous safe decision is one: its
    beams are the last certified ones (each safe decision carries them on), its split and
    link recomputed at this slot's channels."""
    if budget is None or (budget.deadline_s is None and budget.deadline_solves is None):
        return budget
    if previous is not None and previous.alpha.shape == (k,) and previous.solver_status[:1] != ("solver_failure",):
        return budget
    return replace(budget, deadline_s=None, deadline_solves=None, preempt=False)


def _precheck(
    red: ReducedChannels, g: np.ndarray, eta: np.ndarray, n_p: float, pe: float
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Single-UAS bounds at Pmax: can UAS k alone reach ``P^e_min`` and ``g_min``?"""
    s_max = red.norms2  # MRT at full power, normalised by sigma_k^2
    p_r = s_max + 1.0
    eh_active = eta * p_r >= pe
    best = sinr(s_max, 0.0, alpha_max(eta, p_r, pe, eh_active), 1.0, n_p)
    served = best >= g
    reasons = [""] * g.shape[0]
    for i in range(g.shape[0]):
        if not eh_active[i]:
            reasons[i] = "P^e_min out of reach even with all of Pmax: EH floor dropped"
        if not served[i]:
            reasons[i] = (
                f"too far for R_req at Pmax (best SINR {best[i]:.3g} < g_min {g[i]:.3g}): no data stream this slot"
            )
    return served, eh_active, reasons


def _default_alpha(problem: SlotProblem) -> np.ndarray:
    """A feasible start: the closed-form alpha of MRT beams sharing Pmax equally."""
    red, served = problem.red, problem.served
    n_s = max(int(np.sum(served)), 1)
    dirs = red.c / np.sqrt(red.norms2)[:, None]
    rec = (red.c @ dirs.T) ** 2 / n_s * served[None, :]
    s = np.diag(rec)
    i = rec.sum(axis=1) - s
    p_r = rec.sum(axis=1) + 1.0
    a_max = problem.alpha_max(p_r)
    alpha, ok = closed_form_alpha(s, i + 1.0, problem.g_min, problem.n_p, np.maximum(a_max, 1e-12))
    # 0.1 % above the exact split: the MRT point then meets SINR with slack, an interior start.
    alpha = np.where(ok, np.minimum(alpha * 1.001, a_max), np.minimum(0.5, np.maximum(a_max, 1e-3)))
    return np.where(served, alpha, 0.0)


def _min_power_alpha(problem: SlotProblem, test: MinPower) -> np.ndarray:
    """The closed-form split (0.1 % above, an interior start) of the minimum-power point
    scaled onto the whole budget: with power left over, every served split is below 1."""
    total = max(float(np.sum(test.powers)), 1e-300)
    p = test.powers / total
    gram = (problem.red.c @ test.beams.T) ** 2 * p[None, :]  # received from each beam
    s = np.diag(gram)
    p_r = gram.sum(axis=1) + 1.0
    a_max = problem.alpha_max(p_r)
    alpha, ok = closed_form_alpha(s, p_r - s, problem.g_min, problem.n_p, np.maximum(a_max, 1e-12))
    alpha = np.where(ok, np.minimum(alpha * 1.001, np.maximum(a_max, 1e-12)), np.minimum(0.5, np.maximum(a_max, 1e-3)))
    return np.where(problem.served, alpha, 0.0)


def _relax(problem: SlotProblem, reasons: list[str], statuses: tuple[str, ...]) -> SlotProblem:
    """An infeasible slot without its weakest stream, or (no stream left) without its EH floors."""
    if np.any(problem.served):
        weakest = int(np.argmin(np.where(problem.served, problem.red.norms2, np.inf)))
        reasons[weakest] = "jointly infeasible with the other UAS at Pmax: no data stream this slot"
        return problem.without_stream(weakest)
    if np.any(problem.eh_active):
        for i in np.flatnonzero(problem.eh_active):
            reasons[i] = "P^e_min jointly unreachable: EH floor dropped this slot"
        return problem.without_eh_floors()
    # cannot happen: harvest maximisation under the power budget is always feasible
    raise RuntimeError(f"beamforming problem infeasible without constraints: {statuses}")


def _beams(problem: SlotProblem, res: AoResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rank-one beams, energy covariance (both within Pmax) and each SDP block's rank."""
    k, pmax_w = problem.n_uas, problem.pmax_w
    w_mats, cov = res.w_blocks[:k], res.w_blocks[k]
    ranks = np.where(problem.served, _ranks(w_mats), 0)
    w, cov = rank_one_construction(w_mats, cov, problem.h, problem.served)
    total = float(np.sum(np.abs(w) ** 2) + np.real(np.trace(cov)))
    if total > pmax_w:
        w, cov = w * math.sqrt(pmax_w / total), cov * (pmax_w / total)
    return w, cov, ranks


def _ranks(mats: np.ndarray) -> np.ndarray:
    """:func:`numerical_rank` of PSD blocks, with a shortcut for those that are rank one: with
    eigenvalues ``l_1 >= l_2 >= ... >= 0``, ``tr^2 - |W|_F^2 = 2 sum_{i<j} l_i l_j >= 2 l_1 l_2``
    and ``l_1 >= |W|_F^2 / tr``, so ``l_2 / l_1 <= (tr^2 - |W|_F^2) tr^2 / (2 |W|_F^4)``; below
    1e-8 (the rank tolerance 1e-6, a factor 100 to spare) the rank is 1 without the
    eigenvalues (at K=50 on 64 antennas those cost ~0.18 s a slot; the dual's beams are rank
    one by construction)."""
    tr = np.real(np.trace(mats, axis1=-2, axis2=-1))
    fro2 = np.sum(np.abs(mats) ** 2, axis=(-2, -1))
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (tr**2 - fro2) * tr**2 / (2.0 * fro2**2)
    one = (tr > 0) & (fro2 > 0) & (bound < 1e-8)
    out = np.ones(mats.shape[:-2], dtype=int)
    rest = ~one
    if np.any(rest):
        out[rest] = numerical_rank(mats[rest])
    return out


def _feasibility(
    problem: SlotProblem, gamma: np.ndarray, p_e: np.ndarray, pe_min_w: float, reasons: list[str]
) -> np.ndarray:
    """Which UAS meet every constraint of their own; ``reasons`` gets each miss not yet explained."""
    served, eh_active, g = problem.served, problem.eh_active, problem.g_min
    sinr_ok = gamma >= g * (1.0 - 1e-7)
    eh_ok = p_e >= pe_min_w * (1.0 - 1e-6)
    for idx in range(problem.n_uas):
        if served[idx] and not sinr_ok[idx] and not reasons[idx]:
            reasons[idx] = f"SINR {gamma[idx]:.4g} below g_min {g[idx]:.4g}"
        if eh_active[idx] and not eh_ok[idx] and not reasons[idx]:
            reasons[idx] = f"harvested {p_e[idx]:.3g} W below P^e_min"
    return served & sinr_ok & eh_ok & eh_active


def solve_slot(
    bs: BaseStation,
    link: LinkSettings,
    request: SlotRequest,
    scheme: str = "exact",
    previous: BeamformingDecision | None = None,
    rng: np.random.Generator | None = None,
) -> BeamformingDecision:
    """One-off convenience: a fresh :class:`SlotOptimiser` solving one slot."""
    return SlotOptimiser(bs, link).solve(request, scheme, previous, rng)
