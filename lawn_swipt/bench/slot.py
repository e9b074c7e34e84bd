"""``lawn-swipt bench slot``: per-slot optimiser speed, warm-started along a straight flight,
the structured dual solver beside the Clarabel path in the same run.

Two things are timed per case (K UAS, Nt antennas), slot by slot along the flight:

* ``fixed-alpha``: one fixed-alpha beam solve at the split and served set the previous slot's
  decision ended at, by the dual solver (warm from its own previous slot's duals, certificate checked: a
  solve that is not certified counts as a fallback and its Clarabel time is included) and by
  Clarabel (``BeamConic.solve``) on the same problem;
* ``(CPU)``: the process CPU time of the same fixed-alpha solves (on a loaded machine the
  wall time of a Python loop is mostly waiting for a core);
* ``slot``: the whole ``exact`` slot (``SlotOptimiser.solve``: channels, every AO iteration,
  the rank-one construction, the link prediction), with each beam solver.

A target of ``lawn_swipt.cli.bench_cmd`` (``NAME``, ``HELP``, ``add_arguments``, ``run``); the
measurements are :func:`bench_slots` and :func:`bench_case`, callable on their own.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from lawn_swipt.errors import LawnSwiptUserError

__all__ = ["HELP", "NAME", "CaseResult", "add_arguments", "bench_case", "bench_slots", "run"]

NAME = "slot"
HELP = "per-slot beamforming/PS solve: the dual solver beside Clarabel (fixed-alpha solve and whole slot)"

#: (K, Nt) -> p50 / p99 targets (ms) of one certified fixed-alpha solve (issue 17).
TARGETS: dict[tuple[int, int], tuple[float, float | None]] = {
    (3, 6): (0.3, None),
    (16, 32): (5.0, 20.0),
    (32, 64): (30.0, None),
}


def _flight(n_uas: int, n_antennas: int, seed: int) -> tuple[Any, Any, Any, Any]:
    """The scenario, the fleet's start, velocity and required rate of the bench flight."""
    from protocol.link import required_rate
    from protocol.mavlink import command_frame_bits
    from protocol.scenario_load import load_scenario, with_overrides
    from protocol.seeding import tool_rng

    sc = with_overrides(load_scenario(), {"base_station.n_antennas": n_antennas})
    rng = tool_rng(seed)
    start = rng.uniform(0, 500, size=(n_uas, 2))
    heading = rng.uniform(0, 2 * np.pi, size=n_uas)
    vel = 10.0 * np.column_stack([np.cos(heading), np.sin(heading)])
    # R_req = D/l over K streams sharing the array is only jointly feasible for few UAS;
    # the large cases use the SE floor alone so every UAS is served (what is timed is the SDP).
    frame = command_frame_bits(False) if n_uas <= 3 else 0
    rate = required_rate(0.0, frame, sc.link.blocklength, 0.2 if n_uas > 3 else sc.link.se_threshold_bps_hz)
    return sc, start, vel, rate


def bench_slots(
    n_uas: int, n_antennas: int, n_slots: int, scheme: str = "exact", seed: int = 7, beam_solver: str = "dual"
) -> np.ndarray:
    """Wall times (s) of ``n_slots`` consecutive warm-started slots along a straight flight."""
    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from protocol.seeding import tool_rng

    sc, start, vel, rate = _flight(n_uas, n_antennas, seed)
    rng = tool_rng(seed + 1)
    opt = SlotOptimiser(sc.base_station, sc.link, beam_solver=beam_solver)
    fleet = [sc.uas[i % len(sc.uas)].id for i in range(n_uas)]  # beyond the scenario's UAS: copies of them
    prev, times = None, []
    for n in range(n_slots):
        pos = np.clip(start + vel * n * sc.control.dt_s, 0, 500)
        req = SlotRequest.for_scenario(sc, pos, rate, uas_ids=fleet)
        t0 = time.perf_counter()
        prev = opt.solve(req, scheme, previous=prev, rng=rng)
        times.append(time.perf_counter() - t0)
    return np.array(times)


@dataclass
class CaseResult:
    """One case's figures (ms); ``None`` where not measured."""

    k: int
    nt: int
    slots: int
    dual_solve_ms: list[float] = field(default_factory=list)
    clarabel_solve_ms: list[float] = field(default_factory=list)
    dual_solve_cpu_ms: list[float] = field(default_factory=list)
    clarabel_solve_cpu_ms: list[float] = field(default_factory=list)
    dual_slot_ms: list[float] = field(default_factory=list)
    clarabel_slot_ms: list[float] = field(default_factory=list)
    dual_slot_cpu_ms: list[float] = field(default_factory=list)
    clarabel_slot_cpu_ms: list[float] = field(default_factory=list)
    certified_slots: int = 0  # timed dual slots whose every fixed-alpha solve was certified (or proved infeasible)
    certified: int = 0
    infeasible: int = 0
    infeasible_min_power: int = 0  # of ``infeasible``: proved by the min-power test (the dual could not)
    fallbacks: int = 0
    slot_fallbacks: int = 0  # the whole dual slots' fallbacks (Clarabel, or uncertified above K=16), slot 0 included
    max_gap_rel: float = 0.0
    max_residual_rel: float = 0.0
    max_objective_diff_rel: float = 0.0

    def summary(self) -> dict[str, Any]:
        def pct(v: list[float], q: float) -> float | None:
            return float(np.percentile(v, q)) if v else None

        out = {k: v for k, v in asdict(self).items() if not k.endswith("_ms")}
        for name in (
            "dual_solve_ms",
            "clarabel_solve_ms",
            "dual_solve_cpu_ms",
            "clarabel_solve_cpu_ms",
            "dual_slot_ms",
            "clarabel_slot_ms",
            "dual_slot_cpu_ms",
            "clarabel_slot_cpu_ms",
        ):
            vals = getattr(self, name)
            out[name] = {"n": len(vals), "p50": pct(vals, 50), "p99": pct(vals, 99)}
        return out


def bench_case(k: int, nt: int, n_slots: int, clarabel_slots: int, slot_slots: int, seed: int = 7) -> CaseResult:
    """Along the flight: each slot's fixed-alpha problem at the previous decision's split,
    solved by the dual (warm, certificate checked) and by Clarabel (the first
    ``clarabel_slots``), and the whole slot with each solver (the first ``slot_slots``)."""
    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from gcs_bs.beamforming.conic import BeamConic
    from gcs_bs.beamforming.dual import GAP_TOL, RESIDUAL_TOL
    from gcs_bs.beamforming.dual_conic import CertificateLog, DualConic

    sc, start, vel, rate = _flight(k, nt, seed)
    fleet = [sc.uas[i % len(sc.uas)].id for i in range(k)]
    opts = {s: SlotOptimiser(sc.base_station, sc.link, beam_solver=s) for s in ("dual", "clarabel")}
    out = CaseResult(k, nt, n_slots)
    log = CertificateLog()
    dual_conic: DualConic | None = None
    clar_conic: BeamConic | None = None
    prev: dict[str, Any] = {"dual": None, "clarabel": None}
    for n in range(n_slots + 1):
        pos = np.clip(start + vel * n * sc.control.dt_s, 0, 500)
        req = SlotRequest.for_scenario(sc, pos, rate, uas_ids=fleet)
        problem, _ = opts["dual"].problem(req)
        r = problem.red.c.shape[1]
        if prev["dual"] is not None:
            # the problem the previous decision solved last: its served set and split
            served = problem.served & prev["dual"].served
            problem = problem.__class__(**{**problem.__dict__, "served": served})
            alpha = np.where(served, prev["dual"].alpha, 0.0)
            if dual_conic is None:
                dual_conic, clar_conic = DualConic(k, r, log), BeamConic("psd", k, r, False)
            log.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            res = dual_conic.solve(problem, alpha)
            t_dual, c_dual = time.perf_counter() - t0, time.process_time() - c0
            cert = log.summary()
            if n > 1:  # slot 1's solve is the dual's cold start
                out.dual_solve_ms.append(t_dual * 1e3)
                out.dual_solve_cpu_ms.append(c_dual * 1e3)
                if cert is not None and cert.method == "dual":
                    ok = (cert.gap_rel or 0.0) <= GAP_TOL and (cert.residual_rel or 0.0) <= RESIDUAL_TOL
                    out.certified += int(ok)
                    out.max_gap_rel = max(out.max_gap_rel, abs(cert.gap_rel or 0.0))
                    out.max_residual_rel = max(out.max_residual_rel, cert.residual_rel or 0.0)
                elif cert is not None and cert.method in ("dual-infeasible", "minpower-infeasible"):
                    out.infeasible += 1
                    out.infeasible_min_power += cert.method == "minpower-infeasible"
                else:
                    out.fallbacks += 1
            if clar_conic is not None and len(out.clarabel_solve_ms) < clarabel_slots and n > 1:
                t0, c0 = time.perf_counter(), time.process_time()
                ref = clar_conic.solve(problem, alpha)
                out.clarabel_solve_ms.append((time.perf_counter() - t0) * 1e3)
                out.clarabel_solve_cpu_ms.append((time.process_time() - c0) * 1e3)
                if ref.ok and res.ok:
                    w = problem.eta * (1 - alpha)
                    p_ref, p_dual = float(w @ ref.received.sum(axis=1)), float(w @ res.received.sum(axis=1))
                    out.max_objective_diff_rel = max(out.max_objective_diff_rel, abs(p_dual - p_ref) / abs(p_ref))
        for name, opt in opts.items():
            if name == "clarabel" and (n > slot_slots or slot_slots == 0):
                continue  # (at 0 timed slots not even the untimed first: K=32's costs minutes)
            t0, c0 = time.perf_counter(), time.process_time()
            prev[name] = opt.solve(req, "exact", previous=prev[name])
            if n > 0:
                getattr(out, f"{name}_slot_ms").append((time.perf_counter() - t0) * 1e3)
                getattr(out, f"{name}_slot_cpu_ms").append((time.process_time() - c0) * 1e3)
                c = prev[name].certificate
                out.certified_slots += name == "dual" and c is not None and not c.fallback
        if n > slot_slots:
            prev["clarabel"] = None
    out.slot_fallbacks = opts["dual"].certificates.fallbacks_total
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--slots", type=int, default=40, help="slots per case (default 40)")
    parser.add_argument("--large-slots", type=int, default=10, help="slots of the K=16 and K=32 cases (default 10)")
    parser.add_argument(
        "--clarabel-slots", type=int, default=3, help="slots Clarabel is timed in the large cases (default 3)"
    )
    parser.add_argument("--no-large", action="store_true", help="only K=3/Nt=6")
    parser.add_argument(
        "--only", type=int, metavar="K", choices=[k for k, _ in TARGETS], help="only the case with K UAS (3, 16 or 32)"
    )
    parser.add_argument("--k", type=int, metavar="K", help="only a case of K UAS (with --nt; e.g. 50: the fleet run's)")
    parser.add_argument("--nt", type=int, metavar="NT", help="antennas of the --k case")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON to FILE")


def _row(case: str, solver: str, what: str, v: list[float], target: str) -> str:
    if not v:
        return f"{case:>14} {solver:>8} {what:>11} {0:>5} {'-':>9} {'-':>9}  {target}"
    return (
        f"{case:>14} {solver:>8} {what:>11} {len(v):>5} {np.percentile(v, 50):>9.3f} "
        f"{np.percentile(v, 99):>9.3f}  {target}"
    )


def run(args: argparse.Namespace) -> int:
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    cases = [(3, 6)] + ([] if args.no_large else [(16, 32), (32, 64)])
    if args.only is not None:
        cases = [c for c in cases if c[0] == args.only]
    if (args.k is None) != (args.nt is None) or (args.k is not None and min(args.k, args.nt) < 1):
        raise LawnSwiptUserError("--k and --nt go together, each >= 1")
    if args.k is not None:
        cases = [(args.k, args.nt)]
    print(f"{'case':>14} {'solver':>8} {'timed':>11} {'n':>5} {'p50_ms':>9} {'p99_ms':>9}  target / certificate")
    summaries: list[dict[str, Any]] = []
    for k, nt in cases:
        small = k <= 3
        slots = args.slots if small else args.large_slots
        # (above K=32 not even one Clarabel solve: its cost grows past minutes)
        clar = slots if small else (args.clarabel_slots if k <= 16 else (min(args.clarabel_slots, 1) if k <= 32 else 0))
        res = bench_case(k, nt, slots, clar, slots if small else (1 if k <= 16 else 0))
        case = f"K={k} Nt={nt}"
        p50, p99 = TARGETS.get((k, nt), (None, None))
        goal = f"p50 <= {p50:g} ms" + (f", p99 <= {p99:g} ms" if p99 else "") if p50 else ""
        cert = (
            f"{res.certified} certified, {res.infeasible} proved infeasible ({res.infeasible_min_power} by the "
            f"min-power test), {res.fallbacks} fallbacks (whole slots: {res.slot_fallbacks}); "
            f"gap <= {res.max_gap_rel:.1e}, residual <= {res.max_residual_rel:.1e}"
        )
        print(_row(case, "dual", "fixed-alpha", res.dual_solve_ms, goal))
        print(_row(case, "dual", "  (CPU)", res.dual_solve_cpu_ms, "process CPU time of the same solves"))
        print(
            _row(
                case,
                "clarabel",
                "fixed-alpha",
                res.clarabel_solve_ms,
                f"objective within {res.max_objective_diff_rel:.1e}",
            )
        )
        print(_row(case, "clarabel", "  (CPU)", res.clarabel_solve_cpu_ms, ""))
        print(_row(case, "dual", "slot", res.dual_slot_ms, cert))
        print(
            _row(
                case, "dual", "  (CPU)", res.dual_slot_cpu_ms,
                f"{res.certified_slots} of {len(res.dual_slot_ms)} slots certified (no fallback in the slot)",
            )
        )  # fmt: skip
        print(_row(case, "clarabel", "slot", res.clarabel_slot_ms, ""))
        extra: dict[str, Any] = {"target_p50_ms": p50, "target_p99_ms": p99}
        if res.clarabel_solve_ms and res.dual_solve_ms:
            speed = float(np.median(res.clarabel_solve_ms) / np.median(res.dual_solve_ms))
            cpu = float(np.median(res.clarabel_solve_cpu_ms) / np.median(res.dual_solve_cpu_ms))
            extra.update(speedup_wall=speed, speedup_cpu=cpu)
            if k == 16:
                print(
                    f"{'':>14} speed-up of the dual over Clarabel at K=16 (fixed-alpha p50): "
                    f"{speed:.1f}x wall, {cpu:.1f}x CPU"
                )
        summaries.append({**res.summary(), **extra})
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"cases": summaries}, fh, indent=2)
    return 0
