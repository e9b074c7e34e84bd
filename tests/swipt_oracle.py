"""An independent certified upper bound on one slot's harvest, for the tests (issue 17, 3).

Nothing here imports ``gcs_bs``: the physics is the paper's (eqs. ``channelgain``,
``steering``, the SINR with power splitting, ``fblca`` with the log2(e) factor of NOTES 1)
written again, and the bounds are cvxpy SDPs of its own plus a dual function evaluated here.

The joint problem over beams, energy covariance and PS ratios (noise-normalised: sigma^2 = 1,
powers in units of Pmax, so ``P_k = h_k^H S h_k + 1`` is an SNR) is

    max  sum_k eta_k (1 - alpha_k) P_k   s.t.  alpha_k X_k >= n_p,  X_k = (1 + 1/g_k) s_k - P_k,
         eta_k (1 - alpha_k) P_k >= pe,  tr S <= 1,  0 < alpha_k <= 1,

with ``s_k = h_k^H W_k h_k`` and ``S = sum_j W_j + V``. In the split's share of the harvest,
``G_k = eta_k alpha_k P_k``, it is exactly

    max  sum_k (eta_k P_k - G_k)  s.t.  G_k X_k >= n_p eta_k P_k,  0 <= G_k <= eta_k P_k - pe, ...

linear but for one term: ``sqrt(G_k X_k)`` is concave (a geometric mean) and the right side
``sqrt(n_p eta_k P_k)`` is concave too. On a node ``P_k in [lo_k, hi_k]`` the chord ``ell_k(P)``
of ``sqrt(n_p eta_k P)`` lies below it, so ``G_k X_k >= ell_k(P_k)^2`` (a second-order cone)
relaxes the node: an SDP whose slack is second order in the box width (the old relaxation, a
box on the margin ``X_k / P_k``, was first order in it and in alpha). Branch and bound on the
received powers (split the coordinate whose chord gives away most at the node's solution)
closes the bracket in a few nodes at K = 3.

Certified, whatever the solver's accuracy: a node's bound is not the SDP's value but the
node's Lagrange dual function at the solver's multipliers (``nu`` for the received powers,
``lam`` for the SINR rows; ``dual_bound``), which by weak duality bounds the node for any
multipliers: the beams' part is ``mu = max_j lambda_max(sum_k nu_k h_k h_k^H + a_j lam_j h_j
h_j^H)`` (eigvalsh), each UAS's part a closed form in (G, X) and a concave function of P
bounded by tangents. Float64 round-off is covered by ``ROUNDING_MARGIN`` times the magnitude
of the terms. A node whose SDP fails is bounded with its parent's multipliers. The lower
bound is the exact harvest of a node's own beams (PSD parts, the power budget, the split
``n_p / X_k``), recomputed here.
"""

from __future__ import annotations

import heapq
import math
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtri

__all__ = ["OracleBound", "SlotPhysics", "dual_bound", "g_min", "slot_bound", "slot_physics"]

#: float64 round-off in the dual function, relative to the magnitude of its terms
ROUNDING_MARGIN = 1e-12
#: the price per unit of scaled received power of a node's point outside its box
BOX_PRICE = 1e3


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
    #: nodes whose SDP ended neither optimal nor optimal_inaccurate (bounded by the parent's multipliers)
    inaccurate: int = 0

    @property
    def gap(self) -> float:
        return (self.upper_w - self.lower_w) / self.upper_w


def _phi(eta: float, n_p: float, pe: float, nu: float, lam: float, lo: float, hi: float) -> float:
    """``sup (eta - nu - lam) P - G - lam X`` over one UAS's node set ``C_k`` (the module
    docstring), exactly: for fixed P the best (G, X) is closed-form, and the rest is a concave
    function of P on [lo, hi], bounded above rigorously by bisection on its derivative's sign
    and the tangent at the last point where it is non-negative."""
    root = math.sqrt(n_p * eta) / (math.sqrt(lo) + math.sqrt(hi))
    cross = math.sqrt(lo * hi)
    coef = eta - nu - lam

    def value_slope(p: float) -> tuple[float, float]:
        ell, gm = root * (p + cross), eta * p - pe  # the chord of sqrt(n_p eta P); the cap on G
        if lam == 0.0:
            return coef * p, coef
        if gm <= 0.0:
            return -math.inf, math.inf
        if ell * math.sqrt(lam) <= gm:  # the best G, ell sqrt(lam), is below its cap
            return coef * p - 2.0 * math.sqrt(lam) * ell, coef - 2.0 * math.sqrt(lam) * root
        psi = gm + lam * ell * ell / gm
        return coef * p - psi, coef - (eta + lam * (2.0 * ell * root * gm - ell * ell * eta) / (gm * gm))

    a, b = max(lo, pe / eta), hi
    if a > b:
        return -math.inf
    fb, db = value_slope(b)
    if db >= 0.0:
        return fb
    fa, da = value_slope(a)
    if da <= 0.0:
        return fa
    for _ in range(200):  # the maximiser lies in [a, b]: f'(a) > 0 > f'(b)
        m = 0.5 * (a + b)
        if not a < m < b:
            break
        fm, dm = value_slope(m)
        if dm >= 0.0:
            a, fa, da = m, fm, dm
        else:
            b, fb, db = m, fm, dm
    # both tangents bound f on [a, b] (the one at a only if f(a) is finite, a > pe / eta)
    return min(fb - db * (b - a), fa + da * (b - a) if math.isfinite(fa) else math.inf)


def dual_bound(s: SlotPhysics, coef: np.ndarray, lo: np.ndarray, hi: np.ndarray, mult: np.ndarray) -> float:
    """The Lagrange dual function of the node ``P in [lo, hi]`` at ``mult = (nu, lam)`` (noise
    units): by weak duality an upper bound on the node's harvest for any ``nu`` and ``lam >= 0``,
    whatever the solver that proposed them. ``coef`` are the channels in an orthonormal basis of
    their span (the complement only adds ``-mu I``). Float64 round-off (forming the matrices,
    ``eigvalsh``, the sums) is covered by ``ROUNDING_MARGIN`` times the magnitude of the terms."""
    k = len(lo)
    nu, lam = mult[:k], np.maximum(mult[k:], 0.0)
    a = 1.0 + 1.0 / s.g
    outer = [np.outer(c, np.conj(c)) for c in coef]
    base = sum(n * o for n, o in zip(nu, outer, strict=True))
    terms = float(np.sum((np.abs(nu) + a * lam) * np.real(np.sum(coef * np.conj(coef), axis=1))))
    mu = 0.0  # the smallest mu with mu I >= every W_j's (and V's) coefficient matrix
    for j in range(k):
        m = base + a[j] * lam[j] * outer[j]
        mu = max(mu, float(np.linalg.eigvalsh(m)[-1]) + ROUNDING_MARGIN * (float(np.linalg.norm(m)) + terms))
    total = mu + float(np.sum(nu))
    magnitude = abs(mu) + float(np.sum(np.abs(nu)))
    for j in range(k):
        phi = _phi(float(s.eta[j]), s.n_p, s.pe, float(nu[j]), float(lam[j]), float(lo[j]), float(hi[j]))
        total += phi
        magnitude += 2.0 * abs(s.eta[j] - nu[j] - lam[j]) * hi[j] + abs(phi)
    return total + ROUNDING_MARGIN * magnitude if math.isfinite(total) else -math.inf


class _NodeSdp:
    """The node relaxation of the module docstring as one cvxpy problem per K (DPP: compiled once).

    Exact range reduction: every quantity sees ``W`` only through ``h_k^H W h_k``, so ``W`` lives
    on span{h_k}: ``W = U Y U^H`` with U an orthonormal basis (QR), ``tr W = tr Y``. Scaled for
    conditioning: ``p_k = P_k / |h_k|^2``, ``sig_k = s_k / |h_k|^2``, ``gam_k = G_k / (eta_k |h_k|^2)``
    (= alpha_k p_k) and ``xr_k = X_k / n_p`` (= 1 / alpha_k at the exact split), so the cone reads
    ``gam_k xr_k >= ell_k(p_k)^2`` with ``ell`` the chord of sqrt on the node's [pl, pu]."""

    def __init__(self, k: int) -> None:
        self.k = k
        y = [cp.Variable((k, k), hermitian=True) for _ in range(k)]
        v = cp.Variable((k, k), hermitian=True)
        total = sum(y) + v
        self.dd = [cp.Parameter((k, k), hermitian=True) for _ in range(k)]  # d_k d_k^H
        self.a = cp.Parameter(k, nonneg=True)  # 1 + 1/g_k
        self.inv_scale = cp.Parameter(k, nonneg=True)  # 1 / |h_k|^2
        self.weight = cp.Parameter(k, nonneg=True)  # eta_k |h_k|^2 / norm
        self.c = cp.Parameter(k, nonneg=True)  # n_p / |h_k|^2
        self.eh_rhs = cp.Parameter(k, nonneg=True)  # pe / (eta_k |h_k|^2)
        self.pl = cp.Parameter(k, nonneg=True)
        self.pu = cp.Parameter(k, nonneg=True)
        self.slope = cp.Parameter(k, nonneg=True)  # chord: ell(p) = slope p + icpt
        self.icpt = cp.Parameter(k, nonneg=True)
        self.ct = cp.Parameter(k, nonneg=True)  # c tau
        self.wt = cp.Parameter(k, nonneg=True)  # weight / tau
        self.itau = cp.Parameter(k, nonneg=True)  # 1 / tau
        # gt = tau gam, xt = xr / tau: both O(p) with tau ~ 1/alpha (the cone's balance)
        sig, p, gt, xt = cp.Variable(k), cp.Variable(k), cp.Variable(k), cp.Variable(k)
        cons = [m >> 0 for m in y] + [v >> 0, cp.real(cp.trace(total)) <= 1.0]
        self.p_rows, self.x_rows = [], []
        for i in range(k):
            cons.append(sig[i] == cp.real(cp.trace(y[i] @ self.dd[i])))
            self.p_rows.append(p[i] == cp.real(cp.trace(total @ self.dd[i])) + self.inv_scale[i])
        self.x_rows = [cp.multiply(self.ct, xt) <= cp.multiply(self.a, sig) - p]
        ell = cp.multiply(self.slope, p) + self.icpt
        for i in range(k):
            cons.append(cp.SOC(gt[i] + xt[i], cp.hstack([2.0 * ell[i], gt[i] - xt[i]])))
        cons += self.p_rows + self.x_rows
        # the box is soft (slack r at a price BOX_PRICE, far above any objective weight): every
        # node is then feasible, and where the hard box holds no point the multipliers drive the
        # (hard-box) dual function below the incumbent
        r = cp.Variable(k, nonneg=True)
        cons += [gt >= 0, p - cp.multiply(self.itau, gt) >= self.eh_rhs, p >= self.pl - r, p <= self.pu + r]
        self.problem = cp.Problem(cp.Maximize(self.weight @ p - self.wt @ gt - BOX_PRICE * cp.sum(r)), cons)
        self.y, self.v, self.p, self.gt, self.xt = y, v, p, gt, xt

    def load(self, s: SlotPhysics) -> None:
        """This slot's numbers."""
        q, _ = np.linalg.qr(s.h.T)  # (Nt, K): orthonormal basis of span{h_k}
        self.coef = (np.conj(q).T @ s.h.T).T  # (K, K): c_k = U^H h_k
        scale = np.real(np.sum(self.coef * np.conj(self.coef), axis=1))
        for i in range(self.k):
            d = self.coef[i] / math.sqrt(scale[i])
            self.dd[i].value = np.outer(d, np.conj(d))
        self.s, self.scale = s, scale
        self.a.value = 1.0 + 1.0 / s.g
        self.inv_scale.value = 1.0 / scale
        self.norm = float(np.sum(s.eta * scale))
        self.weight.value = s.eta * scale / self.norm
        self.c.value = s.n_p / scale
        self.eh_rhs.value = s.pe / (s.eta * scale)
        self.failed = 0

    def solve(self, lo: np.ndarray, hi: np.ndarray, fallback: np.ndarray | None, tau: np.ndarray) -> _Node | None:
        """The node ``P in [lo, hi]`` (noise units): its certified bound (the dual function at
        the solver's multipliers, or at ``fallback``'s if the solve gives none), the harvest of
        its own point, and its multipliers; None if the dual function proves it below -inf."""
        s = self.s
        self.pl.value, self.pu.value = lo / self.scale, hi / self.scale
        rl, ru = np.sqrt(self.pl.value), np.sqrt(self.pu.value)
        self.slope.value, self.icpt.value = 1.0 / (rl + ru), rl * ru / (rl + ru)
        self.ct.value, self.wt.value, self.itau.value = self.c.value * tau, self.weight.value / tau, 1.0 / tau
        status = "failed"
        for solver in (cp.CLARABEL, cp.SCS):  # SCS only where Clarabel raises (its multipliers bound too)
            try:
                with warnings.catch_warnings():  # "optimal_inaccurate": the status is what counts
                    warnings.simplefilter("ignore", UserWarning)
                    self.problem.solve(solver=solver)
                status = self.problem.status
                break
            except cp.SolverError:
                continue
        duals = None
        if status in ("optimal", "optimal_inaccurate"):
            # cvxpy's multipliers of the scaled rows, in noise units (rows divided by |h_k|^2,
            # objective by norm): nu for P_k = h_k^H S h_k + 1, lam >= 0 for X_k <= a s_k - P_k
            nu = np.array([float(r.dual_value) for r in self.p_rows]) * self.norm / self.scale
            lam = np.asarray(self.x_rows[0].dual_value, float) * self.norm / self.scale
            duals = np.concatenate([nu, np.maximum(lam, 0.0)])
        else:
            self.failed += 1
        cands = [d for d in (duals, fallback) if d is not None]
        if not cands:
            raise AssertionError(f"oracle SDP {status} at the root box {lo}, {hi}")
        bounds = [dual_bound(s, self.coef, lo, hi, d) for d in cands]
        best = int(np.argmin(bounds))
        upper, mult = bounds[best], cands[best]
        if not np.isfinite(upper):
            return None
        lower, p_sol, loss = -np.inf, np.sqrt(lo * hi), np.log(hi / lo)
        if duals is not None:
            lower, _ = self._point()
            # what the chord gives away at the solution: the split's share G it lets go unpaid
            ps, gt, xt = (np.asarray(v.value, float) for v in (self.p, self.gt, self.xt))
            gam, xr = np.maximum(gt / tau, 1e-300), np.maximum(xt * tau, 1e-300)
            p_sol, loss = ps * self.scale, self.norm * self.weight.value * np.maximum(ps / xr - gam, 0.0)
            tau = np.sqrt(xr / gam)
        return _Node(upper, lower, lo, hi, np.clip(p_sol, lo, hi), mult, loss, tau)

    def _point(self) -> tuple[float, np.ndarray]:
        """The exact harvest of the solution's own beams (PSD parts, power <= 1, the split
        n_p / X_k), and its received powers; -inf if some UAS misses its SINR or harvest."""
        s = self.s

        def psd(m: np.ndarray) -> np.ndarray:
            w, u = np.linalg.eigh(m)
            return (u * np.maximum(w, 0.0)) @ np.conj(u).T

        yk = [psd(m.value) for m in self.y]
        tot = sum(yk) + psd(self.v.value)
        power = float(np.real(np.trace(tot)))
        if power > 1.0:  # solver round-off beyond the budget: scale the point back onto it
            yk, tot = [m / power for m in yk], tot / power
        c = self.coef
        sig = np.array([float(np.real(np.conj(c[i]) @ yk[i] @ c[i])) for i in range(self.k)])
        p = np.real(np.einsum("ki,ij,kj->k", np.conj(c), tot, c)) + 1.0
        x = (1.0 + 1.0 / s.g) * sig - p
        alpha = np.where(x > 0, s.n_p / np.maximum(x, 1e-300), np.inf)
        harvest = s.eta * (1.0 - alpha) * p
        ok = np.all(alpha <= 1.0) and np.all(harvest >= s.pe)
        return (float(np.sum(harvest)) if ok else -np.inf), p


@dataclass(frozen=True)
class _Node:
    upper: float
    lower: float
    lo: np.ndarray
    hi: np.ndarray
    p: np.ndarray
    mult: np.ndarray
    loss: np.ndarray
    tau: np.ndarray


def slot_bound(
    s: SlotPhysics, tolerance: float = 1e-6, max_nodes: int = 200, cache: dict[int, _NodeSdp] | None = None
) -> OracleBound:
    """Branch and bound on the received powers until the bracket is within ``tolerance``
    (relative); ``cache`` keeps the compiled problem per K between calls."""
    cache = {} if cache is None else cache
    k = s.h.shape[0]
    if k not in cache:
        cache[k] = _NodeSdp(k)
    sdp = cache[k]
    sdp.load(s)
    scale = np.real(np.sum(s.h * np.conj(s.h), axis=1))
    lo = np.maximum(1.0, s.pe / s.eta)  # the noise alone; the harvest floor
    hi = scale + 1.0  # all the power on one UAS
    root = sdp.solve(lo, hi, None, np.ones(k))
    root = sdp.solve(lo, hi, None if root is None else root.mult, np.ones(k) if root is None else root.tau)
    if root is None:
        raise AssertionError("the slot is infeasible: the oracle bounds feasible slots only")
    heap: list[tuple[float, int, _Node]] = [(-root.upper, 0, root)]
    nodes, best, closed = 1, root.lower, -np.inf
    while heap and -heap[0][0] > best * (1.0 + tolerance) and nodes < max_nodes:
        _, _, node = heapq.heappop(heap)
        i = int(np.argmax(node.loss))
        w = node.hi[i] - node.lo[i]
        cut = float(np.clip(node.p[i], node.lo[i] + 0.2 * w, node.hi[i] - 0.2 * w))
        for a, b in ((node.lo[i], cut), (cut, node.hi[i])):
            nlo, nhi = node.lo.copy(), node.hi.copy()
            nlo[i], nhi[i] = a, b
            child = sdp.solve(nlo, nhi, node.mult, node.tau)
            nodes += 1
            if child is None:
                continue
            best = max(best, child.lower)
            heapq.heappush(heap, (-min(child.upper, node.upper), nodes, child))
        while heap and -heap[0][0] <= best * (1.0 + tolerance):  # within tolerance: closed
            closed = max(closed, -heapq.heappop(heap)[0])
    upper = max([best, closed] + [-e[0] for e in heap])
    return OracleBound(float(best * s.noise_w), float(upper * s.noise_w), nodes, sdp.failed)
