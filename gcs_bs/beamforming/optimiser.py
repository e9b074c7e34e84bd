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
from dataclasses import dataclass

import numpy as np

from gcs_bs.beamforming.conic import BeamConic
from gcs_bs.beamforming.decision import SCHEMES, BeamformingDecision, BeamformingError, SlotRequest
from gcs_bs.beamforming.geometry import (
    ReducedChannels,
    closed_form_alpha,
    lift,
    numerical_rank,
    rank_one_construction,
    reduce_channels,
    unitary_real_transform,
)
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

#: The AO probes a halved split once an iteration gains less than this (relative).
_PROBE_BELOW = 0.05


@dataclass(frozen=True, eq=False)
class _AoResult:
    """Outcome of one AO run in normalised units (blocks: W_1..W_K then V, fractions of Pmax)."""

    ok: bool
    w_blocks: np.ndarray  # (K+1, Nt, Nt) complex, physical watts
    alpha: np.ndarray
    iterations: int
    objective: tuple[float, ...]
    harvest: tuple[float, ...]
    statuses: tuple[str, ...]
    solver_time_s: float
    probed: bool = False  # some split probe was tried
    probe_gained: bool = False  # and one improved the objective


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
    ) -> None:
        if probe_interval < 1:
            raise BeamformingError(f"probe_interval must be >= 1 slot, got {probe_interval}")
        self.bs, self.link = bs, link
        self.max_iterations, self.tolerance = max_iterations, tolerance
        #: A slot warm-started from the previous one stops once an iteration gains less than
        #: this (relative): in steady flight that is one AO iteration a slot, the optimum being
        #: tracked across slots (the real-time-iteration idea of NMPC). Along the default
        #: flight: 1.0 instead of 1.6 conic solves a slot (without probes) for 7e-7 of the
        #: summed harvest. Cold starts iterate to ``tolerance``.
        self.warm_tolerance = warm_tolerance
        #: On a warm-started slot the AO probes other splits (see ``_conic_ao``) only if the
        #: previous slot's probes gained, or ``probe_interval`` slots after the last probe.
        #: Along the default flight probing every slot costs 4.3 conic solves a slot for 0.13 %
        #: more harvest than never probing warm (1.6 solves); 1 probes every slot.
        self.probe_interval = probe_interval
        self._conics: dict[tuple[str, int, int, bool], BeamConic] = {}
        self._gmin = SinrThresholds(link.blocklength, link.target_eps, link.fbl_formula)
        self._real_transform = unitary_real_transform(bs.n_antennas)

    # ---------------------------------------------------------------------------------
    def g_min(self, rate_req: np.ndarray) -> np.ndarray:
        """``g_min`` per UAS for the link's blocklength, target eps and FBL formula (cached)."""
        return np.array([self._gmin(float(rate)) for rate in rate_req], dtype=float).reshape(rate_req.shape)

    def _conic(self, kind: str, k: int, r: int, fairness: bool) -> BeamConic:
        key = (kind, k, r, fairness)
        if key not in self._conics:
            self._conics[key] = BeamConic(kind, k, r, fairness)  # type: ignore[arg-type]
        return self._conics[key]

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
        bs, k = self.bs, request.n_uas
        h = channel_matrix(bs, request.position_m, request.altitude_m)
        red = reduce_channels(h, bs.pmax_w, bs.noise_w, self._real_transform)
        g = self.g_min(request.rate_req)
        eta = request.eh_efficiency
        n_p = bs.processing_noise_w / bs.noise_w
        pe = self.link.pe_min_w / bs.noise_w
        served, eh_active, reasons = self._precheck(red, g, eta, n_p, pe)
        random_alpha = rng.uniform(0.0, 1.0, size=k) if scheme == "random-ps" else None
        warm = None
        allow_probes = True
        if previous is not None and previous.alpha.shape == (k,):
            warm = np.where(previous.served & (previous.alpha > 0), previous.alpha, np.nan)
            allow_probes = previous.probe_gained or previous.probe_age + 1 >= self.probe_interval
        result: _AoResult | None = None
        while result is None:
            starts = [random_alpha] if random_alpha is not None else [warm, None]
            for start in starts:
                alpha0 = self._default_alpha(red, g, eta, n_p, pe, served, eh_active)
                if start is not None:
                    alpha0 = np.where(np.isfinite(start) & served, start, alpha0)
                warm_start = start is not None and random_alpha is None
                attempt = self._run(
                    scheme,
                    h,
                    red,
                    alpha0,
                    g,
                    eta,
                    n_p,
                    pe,
                    served,
                    eh_active,
                    request,
                    allow_probes or start is None,
                    self.warm_tolerance if warm_start else self.tolerance,
                )
                if attempt.ok:
                    result = attempt
                    break
            if result is None:
                if np.any(served):
                    weakest = int(np.argmin(np.where(served, red.norms2, np.inf)))
                    served[weakest] = False
                    reasons[weakest] = "jointly infeasible with the other UAS at Pmax: no data stream this slot"
                elif np.any(eh_active):
                    for i in np.flatnonzero(eh_active):
                        reasons[i] = "P^e_min jointly unreachable: EH floor dropped this slot"
                    eh_active[:] = False
                else:  # cannot happen: harvest maximisation under the power budget is always feasible
                    raise RuntimeError(f"beamforming problem infeasible without constraints: {attempt.statuses}")
        age = 0 if result.probed or previous is None else previous.probe_age + 1
        return self._finish(
            scheme,
            h,
            result,
            g,
            served,
            eh_active,
            reasons,
            request,
            t0,
            closed_form=scheme not in ("paper", "random-ps"),
            probe_age=age,
        )

    # ---------------------------------------------------------------------------------
    def _precheck(
        self, red: ReducedChannels, g: np.ndarray, eta: np.ndarray, n_p: float, pe: float
    ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Single-UAS bounds at Pmax: can UAS k alone reach ``P^e_min`` and ``g_min``?"""
        s_max = red.norms2  # MRT at full power, normalised by sigma_k^2
        p_r = s_max + 1.0
        eh_active = eta * p_r >= pe
        alpha_max = np.where(eh_active, 1.0 - pe / (eta * p_r), 1.0)
        best = sinr(s_max, 0.0, alpha_max, 1.0, n_p)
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

    def _default_alpha(
        self,
        red: ReducedChannels,
        g: np.ndarray,
        eta: np.ndarray,
        n_p: float,
        pe: float,
        served: np.ndarray,
        eh_active: np.ndarray,
    ) -> np.ndarray:
        """A feasible start: the closed-form alpha of MRT beams sharing Pmax equally."""
        n_s = max(int(np.sum(served)), 1)
        dirs = red.c / np.sqrt(red.norms2)[:, None]
        rec = (red.c @ dirs.T) ** 2 / n_s * served[None, :]
        s = np.diag(rec)
        i = rec.sum(axis=1) - s
        p_r = rec.sum(axis=1) + 1.0
        alpha_max = np.where(eh_active, 1.0 - pe / (eta * p_r), 1.0)
        alpha, ok = closed_form_alpha(s, i + 1.0, g, n_p, np.maximum(alpha_max, 1e-12))
        # 0.1 % above the exact split: the MRT point then meets SINR with slack, an interior start.
        alpha = np.where(ok, np.minimum(alpha * 1.001, alpha_max), np.minimum(0.5, np.maximum(alpha_max, 1e-3)))
        return np.where(served, alpha, 0.0)

    def _run(
        self,
        scheme: str,
        h: np.ndarray,
        red: ReducedChannels,
        alpha0: np.ndarray,
        g: np.ndarray,
        eta: np.ndarray,
        n_p: float,
        pe: float,
        served: np.ndarray,
        eh_active: np.ndarray,
        request: SlotRequest,
        allow_probes: bool,
        tolerance: float,
    ) -> _AoResult:
        if scheme == "paper":
            from gcs_bs.beamforming.paper import paper_ao  # cvxpy is heavy: import on use

            # SCA needs a feasible point to linearise at: the fixed-alpha SDP solution at alpha0.
            k, r = red.c.shape
            start = self._conic("psd", k, r, False).solve(
                red.c, np.where(served, alpha0, 0.0), g, eta, 1.0, n_p, pe, served, eh_active
            )
            if not start.ok:
                return _AoResult(False, np.zeros(0), alpha0, 0, (), (), (f"start:{start.status}",), 0.0)
            return paper_ao(
                h,
                self.bs,
                alpha0,
                g,
                eta,
                n_p,
                pe,
                served,
                eh_active,
                request.rate_req,
                self.link,
                self.max_iterations,
                self.tolerance,
                start.received,
            )
        return self._conic_ao(
            scheme, red, alpha0, g, eta, n_p, pe, served, eh_active, request.mpc_cost, allow_probes, tolerance
        )

    def _conic_ao(
        self,
        scheme: str,
        red: ReducedChannels,
        alpha0: np.ndarray,
        g: np.ndarray,
        eta: np.ndarray,
        n_p: float,
        pe: float,
        served: np.ndarray,
        eh_active: np.ndarray,
        ell: np.ndarray,
        allow_probes: bool,
        tolerance: float,
    ) -> _AoResult:
        """Alternate the fixed-alpha conic beam problem and the closed-form alpha."""
        k, r = red.c.shape
        kind = "mrt" if scheme == "mrt" else "psd"
        fair = scheme == "fairness"
        conic = self._conic(kind, k, r, fair)
        dirs = red.c / np.sqrt(red.norms2)[:, None] if kind == "mrt" else None
        alpha = alpha0.copy()
        objective: list[float] = []
        harvest: list[float] = []
        statuses: list[str] = []
        solver_time = 0.0
        best = None
        reference = None
        probing, may_probe = False, allow_probes
        probed = gained = converged = False
        # Probes tried in turn when the AO stalls: halve the costliest split; for ``exact`` also
        # double every split (a warm start from the previous slot can leave alpha too small,
        # where the SINR rows bind and the AO cannot raise it by itself).
        probe_kinds = ("halve", "double") if scheme == "exact" else ("halve",)
        pending: list[str] = []
        for it in range(1, self.max_iterations + 1):
            res = conic.solve(red.c, np.where(served, alpha, 0.0), g, eta, 1.0, n_p, pe, served, eh_active, ell, dirs)
            statuses.append(res.status)
            solver_time += res.solve_time_s
            if not res.ok:
                if probing:  # the probed split was infeasible: next probe, else back to the plain AO
                    alpha, probing = self._next_probe(pending, best[1], served, p_best)
                    may_probe = probing
                    if not probing and converged:
                        break  # the AO had converged before the probes: nothing left to do
                    continue
                break
            y, rec = res.y, res.received
            trace = float(np.sum(np.trace(y, axis1=1, axis2=2)))
            if trace > 1.0:  # solver round-off beyond the budget: scale back onto it
                y, rec = y / trace, rec / trace
            own = rec[np.arange(k), np.arange(k)]
            p_r = rec.sum(axis=1) + 1.0
            if scheme == "random-ps":
                new_alpha = alpha
            else:
                alpha_max = np.where(eh_active, 1.0 - pe / (eta * p_r), 1.0)
                cf, _ = closed_form_alpha(own, p_r - own, g, n_p, alpha_max)
                new_alpha = np.where(served, cf, 0.0)
            pe_before = eta * (1.0 - np.where(served, alpha, 0.0)) * p_r
            pe_after = eta * (1.0 - new_alpha) * p_r
            value = (lambda p: float(np.min(p / ell))) if fair else (lambda p: float(np.sum(p)))
            if probing:
                probing = False
                if value(pe_after) <= reference * (1.0 + self.tolerance):
                    # no gain: the next probe, else back to the plain AO (unless it had converged:
                    # the step from the best split is one its stopping rule already declined)
                    alpha, probing = self._next_probe(pending, best[1], served, p_best)
                    may_probe = probing
                    if not probing and converged:
                        break
                    continue
                pending = []
                gained = True
            if reference is None:
                reference = value(pe_before)
            objective.append(value(pe_after) * self.bs.noise_w)
            harvest.append(float(np.sum(pe_after)) * self.bs.noise_w)
            best = (y, new_alpha)
            p_best = pe_after
            change = abs(value(pe_after) - reference) / max(abs(value(pe_after)), 1e-300)
            reference = value(pe_after)
            alpha = new_alpha
            if scheme == "random-ps":
                break
            if change <= _PROBE_BELOW and may_probe and np.any(served & (alpha > 1e-9)):
                # AO stalls or creeps where the SINRs bind (alpha* = alpha). Probe other splits
                # (``probe_kinds``): only an improvement is kept, so the sequence stays monotone.
                pending = list(probe_kinds)
                probed = True
                converged = change <= tolerance
                alpha, probing = self._next_probe(pending, alpha, served, p_best)
                may_probe = probing
                continue
            if change <= tolerance:
                break
            may_probe = allow_probes and (may_probe or change > _PROBE_BELOW)
        if best is None:
            return _AoResult(False, np.zeros(0), alpha0, 0, (), (), tuple(statuses), solver_time)
        y, alpha = best
        if kind == "mrt":
            basis_dirs = dirs @ red.basis.T  # (K, Nt): physical unit directions
            w_blocks = np.zeros((k + 1,) + (red.basis.shape[0],) * 2, dtype=complex)
            w_blocks[:k] = (
                self.bs.pmax_w * y[:, 0, 0, None, None] * np.einsum("ki,kj->kij", basis_dirs, np.conj(basis_dirs))
            )
        else:
            w_blocks = lift(y, red, self.bs.pmax_w)
        return _AoResult(
            True,
            w_blocks,
            alpha,
            len(objective),
            tuple(objective),
            tuple(harvest),
            tuple(statuses),
            solver_time,
            probed,
            gained,
        )

    @staticmethod
    def _next_probe(
        pending: list[str], alpha: np.ndarray, served: np.ndarray, p_best: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """The next probed split from the best one so far, or (best, False) when none is left."""
        if not pending:
            return alpha, False
        kind = pending.pop(0)
        out = alpha.copy()
        if kind == "halve":
            gain = np.where(served, alpha * p_best / np.maximum(1.0 - alpha, 1e-12), -1.0)
            out[int(np.argmax(gain))] *= 0.5  # the UAS whose split costs the most harvest
        else:  # double every split, staying strictly below 1
            out = np.where(served & (alpha > 0), np.minimum(2.0 * alpha, 0.5 * (1.0 + alpha)), alpha)
        return out, True

    # ---------------------------------------------------------------------------------
    def _finish(
        self,
        scheme: str,
        h: np.ndarray,
        res: _AoResult,
        g: np.ndarray,
        served: np.ndarray,
        eh_active: np.ndarray,
        reasons: list[str],
        request: SlotRequest,
        t0: float,
        closed_form: bool,
        probe_age: int = 0,
    ) -> BeamformingDecision:
        """Rank-one construction, final split and the predicted per-UAS link."""
        bs, link = self.bs, self.link
        k = h.shape[0]
        w_mats, cov = res.w_blocks[:k], res.w_blocks[k]
        ranks = np.where(served, numerical_rank(w_mats), 0)
        w, cov = rank_one_construction(w_mats, cov, h, served)
        total = float(np.sum(np.abs(w) ** 2) + np.real(np.trace(cov)))
        if total > bs.pmax_w:
            w, cov = w * math.sqrt(bs.pmax_w / total), cov * (bs.pmax_w / total)
        s, i = signal_interference_w(w, cov, h)
        p_r = s + i + bs.noise_w
        eta = request.eh_efficiency
        pe_min = link.pe_min_w
        alpha = np.where(served, res.alpha, 0.0)
        if closed_form:
            alpha_max = np.where(eh_active, 1.0 - pe_min / (eta * p_r), 1.0)
            cf, _ = closed_form_alpha(s, i + bs.noise_w, g, bs.processing_noise_w, alpha_max)
            alpha = np.where(served, cf, 0.0)
        gamma = sinr(s, i, alpha, bs.noise_w, bs.processing_noise_w)
        rate = fbl_rate(gamma, link.blocklength, link.target_eps, link.fbl_formula)
        err = block_error_probability(gamma, request.rate_req, link.blocklength, link.fbl_formula)
        p_e = harvested_power_w(eta, alpha, p_r)
        sinr_ok = gamma >= g * (1.0 - 1e-7)
        eh_ok = p_e >= pe_min * (1.0 - 1e-6)
        feasible = served & sinr_ok & eh_ok & eh_active
        for idx in range(k):
            if served[idx] and not sinr_ok[idx] and not reasons[idx]:
                reasons[idx] = f"SINR {gamma[idx]:.4g} below g_min {g[idx]:.4g}"
            if eh_active[idx] and not eh_ok[idx] and not reasons[idx]:
                reasons[idx] = f"harvested {p_e[idx]:.3g} W below P^e_min"
        return BeamformingDecision(
            scheme=scheme,
            fbl_formula=link.fbl_formula,
            w=w,
            cov_w=cov,
            alpha=alpha,
            sinr=gamma,
            g_min=g,
            rate_bits=rate,
            rate_req=request.rate_req.copy(),
            block_error=err,
            received_w=p_r,
            harvested_w=p_e,
            served=served.copy(),
            feasible=feasible,
            reason=tuple(reasons),
            mpc_cost=request.mpc_cost.copy(),
            iterations=res.iterations,
            objective_history=res.objective,
            harvest_history_w=res.harvest,
            solver_time_s=res.solver_time_s,
            wall_time_s=time.perf_counter() - t0,
            solver_status=res.statuses,
            sdp_rank=ranks,
            probe_age=probe_age,
            probe_gained=res.probe_gained,
        )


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
