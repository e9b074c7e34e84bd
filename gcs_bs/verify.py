"""``verify``: recompute a run's decisions from its log and list the slots that differ.

The decisions are recomputed by :class:`gcs_bs.slot_decision.SlotDecider`, the code the
station itself runs. :func:`verify_run` rebuilds the station's decider from the run's scenario, seed, scheme and
controller, then slot by slot feeds it the inputs the station had, all read from the log:

* the estimates and the set of UAS commanded (the decision record of that slot),
* the reference trajectories (``/gcs/reference``),
* the LAWN_LINK_REPORT outcomes the station absorbed after slot ``n`` (received on its rx
  channels with ``log_time <= n dt``, the last one per UAS winning, as in
  ``Station._absorb_reports``): a failed decode resets that controller's memory,
* the warm start: the previous slot's logged PS ratios and served flags (all the optimiser
  reads of the previous decision).

It then compares the recomputed record to the logged one with :data:`DEFAULT_TOLERANCES`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from gcs_bs.errors import GcsUserError
from gcs_bs.planner import Reference, plan_references
from gcs_bs.slot_decision import SlotDecider
from logs.errors import LogError
from logs.reader import RunLog, open_run
from logs.records import DecisionRecord, ReferenceRecord
from protocol.errors import ScenarioError
from protocol.mavlink import LINK_REPORT, LinkReport
from protocol.scenario import Scenario
from protocol.scenario_load import parse_scenario

__all__ = [
    "DEFAULT_TOLERANCES",
    "SlotMismatch",
    "Tolerances",
    "VerifyError",
    "VerifyResult",
    "format_verify",
    "verify_run",
]


class VerifyError(GcsUserError):
    """The run cannot be verified (no decisions, no scenario, unreadable log)."""


# ---------------------------------------------------------------------------------- verify
@dataclass(frozen=True)
class Tolerances:
    """How far a recomputed decision may differ from the logged one.

    The recomputation runs the same deterministic code on the same inputs, so on one machine
    it is bit-identical (measured: 0 difference). The tolerances only absorb a different BLAS
    or summation order elsewhere: OSQP and Clarabel stop at relative accuracies near 1e-8, so
    1e-6 is two orders above solver noise and still far below any meaningful change (a
    command is sent as float32, ~6e-8 relative). ``eps`` is exponentially sensitive to the
    SINR: d(ln eps)/d(ln g) ~ x^2 with x = Q^-1(eps) <= 8 at eps >= 1e-15, so a 1e-6 relative
    SINR change moves eps by < 1e-4 relative: its tolerance is 1e-4 relative (1e-300 absolute).
    """

    u_abs_mps2: float = 1e-6
    rel: float = 1e-6
    eps_rel: float = 1e-4
    power_abs_w: float = 1e-15  # below every power of the scenario (noise is 1e-11 W)


DEFAULT_TOLERANCES = Tolerances()


@dataclass(frozen=True)
class SlotMismatch:
    """One slot whose recomputed decision differs: what, and by how much."""

    slot: int
    t_s: float
    differences: tuple[str, ...]


@dataclass(frozen=True)
class VerifyResult:
    """The verdict on a run."""

    run_dir: str
    slots_checked: int
    mismatches: tuple[SlotMismatch, ...]
    max_abs_u_diff_mps2: float
    max_rel_diff: float
    tolerances: Tolerances
    scheme: str
    controller: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        return not self.mismatches and self.slots_checked > 0


def _rel(a: float | None, b: float | None, floor: float = 1e-300) -> float:
    if a is None or b is None:
        return 0.0 if a is b else math.inf
    return abs(a - b) / max(abs(a), abs(b), floor)


#: The per-UAS decision fields compared relatively (powers with an absolute floor).
_REL_FIELDS = (
    "alpha",
    "sinr",
    "g_min",
    "rate_bits_per_use",
    "rate_req_bits_per_use",
    "harvested_power_w",
    "received_power_w",
    "mpc_cost",
    "r_st_bits",
)


def _compare(logged: DecisionRecord, new: DecisionRecord, tol: Tolerances, worst: list[float]) -> list[str]:
    diffs: list[str] = []
    lu, nu = logged.uas, new.uas
    if [u.id for u in lu] != [u.id for u in nu]:
        return [f"UAS commanded: logged {[u.id for u in lu]}, recomputed {[u.id for u in nu]}"]
    for a, b in zip(lu, nu, strict=True):
        k = a.id
        du = max(abs(float(x) - float(y)) for x, y in zip(a.u_mps2, b.u_mps2, strict=True))
        worst[0] = max(worst[0], du)
        if not du <= tol.u_abs_mps2:
            diffs.append(
                f"uas {k} u_mps2 logged {list(a.u_mps2)} recomputed {list(b.u_mps2)} (|diff| {du:.3g} > "
                f"{tol.u_abs_mps2:g} m/s^2)"
            )
        for key in _REL_FIELDS:
            va, vb = getattr(a, key), getattr(b, key)
            floor = tol.power_abs_w if key.endswith("_w") else 1e-300
            r = _rel(va, vb, floor)
            worst[1] = max(worst[1], r)
            if not r <= tol.rel:
                diffs.append(f"uas {k} {key} logged {va!r} recomputed {vb!r} (rel {r:.3g} > {tol.rel:g})")
        if not _rel(a.eps, b.eps) <= tol.eps_rel:
            diffs.append(f"uas {k} eps logged {a.eps!r} recomputed {b.eps!r}")
        diffs.extend(
            f"uas {k} {key} logged {getattr(a, key)!r} recomputed {getattr(b, key)!r}"
            for key in ("served", "feasible", "mpc_status")
            if getattr(a, key) != getattr(b, key)
        )
    diffs.extend(
        f"{key} logged {getattr(logged, key)!r} recomputed {getattr(new, key)!r}"
        for key in ("scheme", "status", "fbl_formula")
        if getattr(logged, key) != getattr(new, key)
    )
    lb, nb = logged.beamforming, new.beamforming
    r = _rel(lb.total_power_w, nb.total_power_w)
    worst[1] = max(worst[1], r)
    if not r <= tol.rel:
        diffs.append(f"total_power_w logged {lb.total_power_w!r} recomputed {nb.total_power_w!r}")
    for name, (la_re, la_im, nb_re, nb_im) in (
        ("w", (lb.w_re, lb.w_im, nb.w_re, nb.w_im)),
        ("V", (lb.v_re, lb.v_im, nb.v_re, nb.v_im)),
    ):
        try:
            la = np.asarray(la_re, float) + 1j * np.asarray(la_im, float)
        except ValueError:
            diffs.append(f"beamforming {name} malformed in the log")
            continue
        nw = np.asarray(nb_re, float) + 1j * np.asarray(nb_im, float)
        if la.shape != nw.shape:
            diffs.append(f"beamforming {name} shape logged {la.shape} recomputed {nw.shape}")
            continue
        scale = max(float(np.linalg.norm(la)), float(np.linalg.norm(nw)), 1e-300)
        r = float(np.linalg.norm(la - nw)) / scale
        worst[1] = max(worst[1], r)
        if not r <= tol.rel:
            diffs.append(f"beamforming {name} differs (relative Frobenius {r:.3g} > {tol.rel:g})")
    return diffs


def _references(run: RunLog, scenario: Scenario) -> dict[int, Reference]:
    refs: dict[int, Reference] = {}
    for v in run.records(ReferenceRecord, "gcs"):
        state = np.column_stack([v.x_m, v.y_m, v.theta_rad, v.v_mps]).astype(float)
        u = np.column_stack([v.u1_mps2, v.u2_mps2]).astype(float)
        refs[v.uas_id] = Reference(v.uas_id, float(v.dt_s), np.asarray(v.t_s, float), state, u, bool(v.arrived))
    if set(refs) != {u.id for u in scenario.uas}:
        refs = plan_references(scenario)  # the planner is deterministic: the station planned the same
    return refs


def _reports(run: RunLog) -> dict[int, list[tuple[int, int, bool]]]:
    """Per UAS: (log_time_ns, slot, decoded) of every LAWN_LINK_REPORT the GCS received, in time order."""
    out: dict[int, list[tuple[int, int, bool]]] = {}
    topics = [t for t in run.topics() if t.startswith("/gcs/mavlink/rx/")]
    for rec in run.messages(topics):
        for msg in rec.value if isinstance(rec.value, list) else []:
            if msg.get_type() == LINK_REPORT:
                rep = LinkReport.from_message(msg)
                out.setdefault(int(msg.get_srcSystem()), []).append((rec.log_time_ns, int(rep.slot), bool(rep.decoded)))
    return out


def verify_run(
    run_dir: str | Path, tolerances: Tolerances = DEFAULT_TOLERANCES, progress: Callable[[int, int], None] | None = None
) -> VerifyResult:
    """Recompute every logged decision of ``run_dir`` and list the slots that differ."""
    run = open_run(run_dir)
    data = run.scenario
    if data is None:
        raise VerifyError(f"{run_dir}: no scenario metadata: not a lawn-swipt run")
    try:
        scenario = parse_scenario(data)
    except ScenarioError as exc:
        raise VerifyError(f"{run_dir}: recorded scenario does not load: {exc}") from None
    try:
        decisions = sorted(run.records(DecisionRecord, "gcs"), key=lambda d: d.slot)
    except LogError as exc:
        raise VerifyError(str(exc)) from None
    if not decisions:
        raise VerifyError(f"{run_dir}: no /gcs/decision records to verify")
    notes: list[str] = [
        f"{f.path.name}: read {f.messages_read} messages, stopped by {f.error}" for f in run.files if f.error
    ]
    first = decisions[0]
    scheme, controller, frame_bits = first.scheme, first.controller, first.frame_bits
    decider = SlotDecider(scenario, scenario.seed, scheme, controller, frame_bits, _references(run, scenario))
    reports = _reports(run)
    dt_ns: dict[int, int] = {}
    mismatches: list[SlotMismatch] = []
    worst = [0.0, 0.0]
    previous_logged: DecisionRecord | None = None
    for i, logged in enumerate(decisions):
        n = logged.slot
        estimates = {
            u.id: np.array([u.estimate.x_m, u.estimate.y_m, u.estimate.theta_rad, u.estimate.v_mps], dtype=float)
            for u in logged.uas
        }
        if (
            previous_logged is not None
            and decider.previous is not None
            and len(previous_logged.uas) == decider.previous.alpha.shape[0]
        ):
            bf = previous_logged.beamforming
            decider.previous = replace(
                decider.previous,
                alpha=np.array([u.alpha for u in previous_logged.uas], float),
                served=np.array([u.served for u in previous_logged.uas]),
                probe_age=bf.probe_age,
                probe_gained=bf.probe_gained,
            )
        out = decider.decide(n, estimates)
        diffs = _compare(logged, decider.record(out), tolerances, worst)
        if diffs:
            mismatches.append(SlotMismatch(n, logged.t_s, tuple(diffs)))
        previous_logged = logged
        # the reports the station had received when it absorbed slot n (logged at t <= n dt)
        bound = dt_ns.setdefault(n, int(round(n * scenario.control.dt_s * 1e9)))
        decoded: dict[int, bool] = {}
        for k in estimates:
            for t_ns, slot, ok in reports.get(k, ()):
                if t_ns > bound:
                    break
                if slot == n:
                    decoded[k] = ok
        decider.absorb(decoded)
        if progress is not None:
            progress(i + 1, len(decisions))
    return VerifyResult(
        str(run_dir),
        len(decisions),
        tuple(mismatches),
        worst[0],
        worst[1],
        tolerances,
        scheme,
        controller,
        tuple(notes),
    )


def format_verify(result: VerifyResult, limit: int = 20) -> str:
    """The verdict as text: one line per differing slot (first ``limit``), then the totals."""
    tol = result.tolerances
    lines = []
    for m in result.mismatches[:limit]:
        lines.append(
            f"slot {m.slot} (t = {m.t_s:.2f} s): "
            + "; ".join(m.differences[:4])
            + (f"; ... {len(m.differences) - 4} more" if len(m.differences) > 4 else "")
        )
    if len(result.mismatches) > limit:
        lines.append(f"... {len(result.mismatches) - limit} more slots differ")
    lines.extend(result.notes)
    verdict = "OK" if result.ok else f"{len(result.mismatches)} of {result.slots_checked} slots DIFFER"
    lines.append(
        f"verify {result.run_dir}: {result.slots_checked} slots recomputed ({result.scheme}, "
        f"{result.controller}): {verdict}; max |du| {result.max_abs_u_diff_mps2:.3g} m/s^2, max rel "
        f"{result.max_rel_diff:.3g} (tolerances: u {tol.u_abs_mps2:g} m/s^2 abs, alpha/SINR/powers/beams "
        f"{tol.rel:g} rel, eps {tol.eps_rel:g} rel)"
    )
    return "\n".join(lines)
