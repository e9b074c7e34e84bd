"""An independent certified upper bound on one slot's harvest, for the tests (issue 17, 3).

Nothing here imports ``gcs_bs``: the physics is the paper's (eqs. ``channelgain``,
``steering``, the SINR with power splitting, ``fblca`` with the log2(e) factor of NOTES 1)
written again, and the bounds are cvxpy SDPs of its own.

The joint problem over beams, energy covariance and PS ratios (noise-normalised: sigma^2 = 1,
powers in units of Pmax, so ``P_k = h_k^H S h_k + 1`` is an SNR) is

    max  sum_k eta_k (1 - alpha_k) P_k   s.t.  alpha_k X_k >= n_p,  X_k = (1 + 1/g_k) s_k - P_k,
         eta_k (1 - alpha_k) P_k >= pe,  tr S <= 1,  0 < alpha_k <= 1,

with ``s_k = h_k^H W_k h_k`` and ``S = sum_j W_j + V``. For given beams the best split is the
smallest, ``alpha_k = n_p / X_k``, so with ``phi_k = X_k / P_k`` (the SINR margin per unit of
received power) the harvest is exactly ``eta_k (P_k - n_p / phi_k)``: the split's cost is a
function of ``phi_k`` alone. On a box ``phi in [lo, hi]`` the problem

    max  sum_k eta_k (P_k - n_p / hi_k)  s.t.  lo_k P_k <= X_k <= hi_k P_k,  hi_k P_k >= n_p,
         eta_k (P_k - n_p / hi_k) >= pe,  tr S <= 1,  W_k, V PSD

is a linear SDP whose value bounds the harvest of every point with ``phi`` in the box (each
constraint is implied, the objective dominates); its solution's own ``phi`` gives a feasible
point (the split ``n_p / X_k``; beams by the rank-one construction, which keeps every s_k,
P_k and the power), hence a lower bound. Branch and bound on ``phi`` (bisection in log phi
of the coordinate with the largest bound slack ``eta_k n_p (1/lo_k - 1/hi_k)``) closes the
gap. The SDP's value is taken with a relative margin of ``SOLVER_MARGIN`` (Clarabel's
relative gap and feasibility tolerances are 1e-8) so that the bound stays an upper bound,
``INACCURATE_MARGIN`` for a node Clarabel ends AlmostSolved (counted in the result).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtri

__all__ = ["OracleBound", "SlotPhysics", "g_min", "slot_bound", "slot_physics"]

SOLVER_MARGIN = 1e-7
INACCURATE_MARGIN = 1e-6


def g_min(rate_bits: float, blocklength: int, eps: float) -> float:
    """The SINR at which the normal-approximation rate (with log2 e) equals ``rate_bits``."""
    q = float(ndtri(1.0 - eps))

    def excess(g: float) -> float:
        v = 1.0 - (1.0 + g) ** -2
        return math.log2(1.0 + g) - math.sqrt(v / blocklength) * q / math.log(2.0) - rate_bits

    lo, hi = 1e-12, 1.0
    while excess(hi) <= 0.0:
        hi *= 2.0
    return float(brentq(excess, lo, hi, xtol=1e-15, rtol=1e-15))


@dataclass(frozen=True)
class SlotPhysics:
    """One slot in normalised units: channels ``h`` (K, Nt), thresholds, efficiencies, noises."""

    h: np.ndarray
    g: np.ndarray
    eta: np.ndarray
    n_p: float
    pe: float
    noise_w: float


def _db(x: float) -> float:
    return 10.0 ** (x / 10.0)


def slot_physics(scenario: object, position_m: np.ndarray, uas_ids: list[int], rate_bits: np.ndarray) -> SlotPhysics:
    """The slot of ``scenario`` (a protocol Scenario, read for its numbers only) with the UAS
    ``uas_ids`` at ``position_m`` needing ``rate_bits``: the paper's channel and FBL rate."""
    bs, link = scenario.base_station, scenario.link  # type: ignore[attr-defined]
    uas = {u.id: u for u in scenario.uas}  # type: ignore[attr-defined]
    pmax_w, noise_w = _db(bs.pmax_dbm) * 1e-3, _db(bs.noise_dbm) * 1e-3
    rows, etas = [], []
    for (x, y), k in zip(np.asarray(position_m, float), uas_ids, strict=True):
        dz = uas[k].altitude_m - bs.height_m
        d2 = (x - bs.position_m[0]) ** 2 + (y - bs.position_m[1]) ** 2 + dz**2
        cos_aod = dz / math.sqrt(d2)
        n = np.arange(bs.n_antennas)
        a = np.exp(1j * 2.0 * math.pi * bs.spacing_wavelengths * n * cos_aod)
        rows.append(math.sqrt(_db(bs.beta0_db) / d2) * a * math.sqrt(pmax_w / noise_w))
        etas.append(uas[k].eh_efficiency)
    g = np.array([g_min(float(r), link.blocklength, link.target_eps) for r in rate_bits])
    return SlotPhysics(
        h=np.array(rows),
        g=g,
        eta=np.array(etas),
        n_p=_db(bs.processing_noise_dbm) / _db(bs.noise_dbm),
        pe=_db(link.pe_min_dbm) * 1e-3 / noise_w,
        noise_w=noise_w,
    )


@dataclass(frozen=True)
class OracleBound:
    """The certified bracket of the optimal harvest (W): ``lower`` achieved, ``upper`` bound."""

    lower_w: float
    upper_w: float
    nodes: int
    #: nodes Clarabel ended AlmostSolved (bounded with INACCURATE_MARGIN) or "infeasible_inaccurate"
    inaccurate: int = 0

    @property
    def gap(self) -> float:
        return (self.upper_w - self.lower_w) / self.upper_w


class _BoxSdp:
    """The box relaxation of the module docstring as one cvxpy problem per K (DPP: compiled once).

    Exact range reduction: every quantity sees ``W`` only through ``h_k^H W h_k``, so ``W`` lives
    on span{h_k}: ``W = U Y U^H`` with U an orthonormal basis (QR), ``tr W = tr Y``. Every row
    of UAS k is divided by ``|h_k|^2`` (unit channel directions ``d_k``) for conditioning."""

    def __init__(self, k: int) -> None:
        self.k = k
        y = [cp.Variable((k, k), hermitian=True) for _ in range(k)]
        v = cp.Variable((k, k), hermitian=True)
        total = sum(y) + v
        self.dd = [cp.Parameter((k, k), hermitian=True) for _ in range(k)]  # d_k d_k^H
        self.a = cp.Parameter(k, nonneg=True)  # 1 + 1/g_k
        self.inv_scale = cp.Parameter(k, nonneg=True)  # 1 / |h_k|^2
        self.weight = cp.Parameter(k, nonneg=True)  # eta_k |h_k|^2 / norm
        self.lo = cp.Parameter(k, nonneg=True)
        self.hi = cp.Parameter(k, nonneg=True)
        self.np_scale = cp.Parameter(k, nonneg=True)  # n_p / |h_k|^2
        self.eh_rhs = cp.Parameter(k, nonneg=True)  # (pe / eta_k + n_p / hi_k) / |h_k|^2
        sig, p = cp.Variable(k), cp.Variable(k)  # s_k and P_k over |h_k|^2
        cons = [x >> 0 for x in y] + [v >> 0, cp.real(cp.trace(total)) <= 1.0]
        for i in range(k):
            cons += [
                sig[i] == cp.real(cp.trace(y[i] @ self.dd[i])),
                p[i] == cp.real(cp.trace(total @ self.dd[i])) + self.inv_scale[i],
            ]
        x = cp.multiply(self.a, sig) - p
        cons += [x >= cp.multiply(self.lo, p), x <= cp.multiply(self.hi, p), cp.multiply(self.hi, p) >= self.np_scale]
        cons += [p >= self.eh_rhs]
        self.problem = cp.Problem(cp.Maximize(self.weight @ p), cons)
        self.y, self.v, self.sig, self.p = y, v, sig, p

    def load(self, s: SlotPhysics) -> None:
        """This slot's numbers."""
        q, _ = np.linalg.qr(s.h.T)  # (Nt, K): orthonormal basis of span{h_k}
        c = (np.conj(q).T @ s.h.T).T  # (K, K): c_k = U^H h_k
        scale = np.real(np.sum(c * np.conj(c), axis=1))
        for i in range(self.k):
            d = c[i] / math.sqrt(scale[i])
            self.dd[i].value = np.outer(d, np.conj(d))
        self.s, self.scale = s, scale
        self.inaccurate = 0
        self.infeasible = 0
        self.a.value = 1.0 + 1.0 / s.g
        self.inv_scale.value = 1.0 / scale
        self.norm = float(np.sum(s.eta * scale))
        self.weight.value = s.eta * scale / self.norm
        self.np_scale.value = s.n_p / scale

    def solve(self, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float, np.ndarray] | None:
        """(upper bound, achieved harvest, the solution's own phi) of the box, normalised;
        None if it holds no point."""
        s = self.s
        self.lo.value, self.hi.value = lo, hi
        self.eh_rhs.value = (s.pe / s.eta + s.n_p / hi) / self.scale
        try:
            self.problem.solve(solver=cp.CLARABEL)
        except cp.SolverError:
            raise AssertionError(f"oracle SDP failed on box {lo}, {hi}") from None
        status = self.problem.status
        if status in ("infeasible", "infeasible_inaccurate"):
            # a box without a point (checked: infeasible_inaccurate boxes lie where phi_k P_k
            # cannot reach n_p, far below the optimum); counted
            self.infeasible += status == "infeasible_inaccurate"
            return None
        # Clarabel's AlmostSolved (residuals within 1e-4 of its tolerances): counted, and bounded
        # with a wider margin.
        assert status in ("optimal", "optimal_inaccurate"), status
        self.inaccurate += status == "optimal_inaccurate"
        upper = float(self.problem.value) * self.norm - float(np.sum(s.eta * s.n_p / hi))  # P_k holds the noise
        upper *= 1.0 + (SOLVER_MARGIN if status == "optimal" else INACCURATE_MARGIN)
        # the box's own point: exact s_k, P_k of its blocks and the split n_p / X_k
        dd = [m.value for m in self.dd]
        yk = [m.value for m in self.y]
        tot = sum(yk) + self.v.value
        sig = np.array([float(np.real(np.trace(yk[i] @ dd[i]))) for i in range(self.k)]) * self.scale
        p = np.array([float(np.real(np.trace(tot @ dd[i]))) for i in range(self.k)]) * self.scale + 1.0
        power = float(np.real(np.trace(tot)))
        if power > 1.0:  # solver round-off beyond the budget: scale the point back onto it
            sig, p = sig / power, (p - 1.0) / power + 1.0
        x = (1.0 + 1.0 / s.g) * sig - p
        alpha = np.where(x > 0, s.n_p / np.maximum(x, 1e-300), np.inf)
        harvest = s.eta * (1.0 - alpha) * p
        ok = np.all(alpha <= 1.0) and np.all(harvest >= s.pe * (1 - 1e-9))
        lower = float(np.sum(harvest)) if ok else -np.inf
        return upper, lower, np.clip(x / p, lo, hi)


def slot_bound(
    s: SlotPhysics, tolerance: float = 1e-5, max_nodes: int = 200, cache: dict[int, _BoxSdp] | None = None
) -> OracleBound:
    """Branch and bound on ``phi`` until the bracket is within ``tolerance`` (relative);
    ``cache`` keeps the compiled problem per K between calls."""
    cache = {} if cache is None else cache
    k = s.h.shape[0]
    if k not in cache:
        cache[k] = _BoxSdp(k)
    sdp = cache[k]
    sdp.load(s)
    scale = np.real(np.sum(s.h * np.conj(s.h), axis=1))
    lo = s.n_p / (scale + 1.0)  # phi P >= n_p with P <= |h_k|^2 + 1
    hi = 1.0 / s.g  # X <= s/g with s <= P
    heap: list[tuple[float, int, np.ndarray, np.ndarray, np.ndarray]] = []
    first = sdp.solve(lo, hi)
    if first is None:
        raise AssertionError("the slot is infeasible: the oracle bounds feasible slots only")
    nodes, best, pruned = 1, first[1], -np.inf
    heapq.heappush(heap, (-first[0], 0, lo, hi, first[2]))
    while heap and -heap[0][0] > best * (1.0 + tolerance) and nodes < max_nodes:
        _, _, blo, bhi, phi = heapq.heappop(heap)
        # split where the box's own solution loses most to the bound, between its phi and hi
        loss = s.eta * s.n_p * (1.0 / phi - 1.0 / bhi)
        i = int(np.argmax(loss))
        cut = math.sqrt(max(phi[i], blo[i] * 1.0001) * bhi[i]) if loss[i] > 0 else math.sqrt(blo[i] * bhi[i])
        for a, b in ((blo[i], cut), (cut, bhi[i])):
            nlo, nhi = blo.copy(), bhi.copy()
            nlo[i], nhi[i] = a, b
            got = sdp.solve(nlo, nhi)
            nodes += 1
            if got is None:
                continue
            best = max(best, got[1])
            heapq.heappush(heap, (-got[0], nodes, nlo, nhi, got[2]))
        while heap and -heap[0][0] <= best * (1.0 + tolerance):  # within tolerance: closed
            pruned = max(pruned, -heapq.heappop(heap)[0])
    upper = max([best, pruned] + [-e[0] for e in heap])
    return OracleBound(best * s.noise_w, upper * s.noise_w, nodes, sdp.inaccurate + sdp.infeasible)
