"""``lawn-swipt slot``: solve one slot's beamforming and power splitting and print the decision.

``--replay RUNDIR --slot N`` solves again a slot whose solver failed in a recorded run, from
the input the GCS logged with the failure (``/gcs/solver_failure``: the slot request and the
warm start), with the run's scenario and scheme; exit status 1 when the solver fails again.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from lawn_swipt.cli.common import add_scenario_argument, scenario_from_args

__all__ = ["parse_positions", "register"]

_SCHEMES = ("exact", "paper", "fairness", "mrt", "random-ps")


def _solve_counts(statuses: tuple[str, ...]) -> str:
    """Every conic solve of the slot by status (probed splits may be infeasible; the kept one is not)."""
    if not statuses:
        return "-"
    counts = {status: statuses.count(status) for status in dict.fromkeys(statuses)}
    return f"{len(statuses)} (" + ", ".join(f"{status} {n}" for status, n in counts.items()) + ")"


def parse_positions(text: str) -> list[tuple[float, float]]:
    """``"x1,y1;x2,y2"`` -> ``[(x1, y1), (x2, y2)]`` (metres, paper plane)."""
    from lawn_swipt.errors import UsageError

    out = []
    for item in text.split(";"):
        parts = item.strip().split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            out.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise UsageError(f"--positions: expected 'x,y;x,y;...', got {item.strip()!r}") from None
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "slot",
        help="solve one slot's SWIPT beamforming / power splitting",
        description="Solve one slot (paper Section V-B) for UAS at the given positions. R_req = "
        "max(0, D/l, SE threshold) with D the encoded MAVLink command frame.",
    )
    add_scenario_argument(parser, positional=False)
    parser.add_argument(
        "--positions",
        metavar="X,Y;...",
        help="UAS positions in metres, one per scenario UAS (e.g. '500,230;100,500;400,500'); required unless --replay",
    )
    parser.add_argument(
        "--replay",
        metavar="RUNDIR",
        default=None,
        help="solve again the slot --slot N of this run whose solver failed, from its logged input",
    )
    parser.add_argument("--slot", type=int, default=None, metavar="N", help="the slot to --replay")
    parser.add_argument(
        "--scheme", default=None, choices=_SCHEMES, help="optimisation scheme (default exact; the run's with --replay)"
    )
    parser.add_argument("--signed", action="store_true", help="size D for MAVLink 2 signed frames")
    parser.add_argument("--json", action="store_true", help="print JSON (complex numbers as [re, im])")
    parser.set_defaults(func=_run)


def _replay_input(args: argparse.Namespace) -> tuple[Any, Any, Any, list[int], str, str]:
    """(scenario, request, warm start, UAS ids, scheme, what failed) of ``--replay RUN --slot N``."""
    import numpy as np

    from gcs_bs.beamforming import SlotRequest
    from gcs_bs.beamforming.fallback import warm_stub
    from lawn_swipt.errors import UsageError
    from logs.reader import open_run
    from logs.records import SolverFailureRecord
    from protocol.scenario_load import parse_scenario

    if args.slot is None:
        raise UsageError("--replay needs --slot N (a slot with a logged solver failure)")
    if args.positions is not None:
        raise UsageError("--replay takes the positions from the run: drop --positions")
    run = open_run(args.replay)
    if run.scenario is None:
        raise UsageError(f"--replay {args.replay}: no scenario metadata: not a lawn-swipt run")
    failures = run.records(SolverFailureRecord, "gcs")
    rec = next((f for f in failures if f.slot == args.slot), None)
    if rec is None:
        slots = ", ".join(str(f.slot) for f in failures[:20]) or "none"
        raise UsageError(f"--slot {args.slot}: no solver failure logged at that slot in {args.replay} (slots: {slots})")
    scenario = parse_scenario(run.scenario)
    request = SlotRequest.build(
        rec.position_m, rec.altitude_m, rec.rate_req_bits_per_use, rec.mpc_cost, rec.eh_efficiency
    )
    previous = None
    if rec.previous_alpha is not None and rec.previous_served is not None:
        previous = warm_stub(
            np.array(rec.previous_alpha),
            np.array(rec.previous_served),
            rec.previous_probe_age,
            rec.previous_probe_gained,
        )
    what = f"{rec.solver}: {rec.error}" + (" (injected)" if rec.injected else "")
    return scenario, request, previous, list(rec.uas_ids), args.scheme or rec.scheme, what


def _run(args: argparse.Namespace) -> int:
    import sys

    import numpy as np

    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from gcs_bs.solver_guard import SolverFailure
    from lawn_swipt.errors import UsageError
    from protocol.link import required_rate
    from protocol.mavlink import command_frame_bits
    from protocol.seeding import tool_rng

    previous = None
    if args.replay is not None:
        scenario, request, previous, ids, scheme, what = _replay_input(args)
        positions = [(float(p[0]), float(p[1])) for p in request.position_m]
        frame_bits = 0
        print(f"replay of {args.replay} slot {args.slot} (logged failure: {what})")
    else:
        if args.positions is None:
            raise UsageError("--positions is required (or --replay RUNDIR --slot N)")
        scenario = scenario_from_args(args)
        scheme = args.scheme or "exact"
        positions = parse_positions(args.positions)
        if len(positions) != len(scenario.uas):
            raise UsageError(f"--positions: the scenario has {len(scenario.uas)} UAS, got {len(positions)} positions")
        frame_bits = command_frame_bits(args.signed)
        rate = required_rate(0.0, frame_bits, scenario.link.blocklength, scenario.link.se_threshold_bps_hz)
        request = SlotRequest.for_scenario(scenario, positions, rate)
        ids = [u.id for u in scenario.uas]
    link = scenario.link
    rng = tool_rng(scenario.seed)
    try:
        decision = SlotOptimiser(scenario.base_station, link).solve(request, scheme, previous, rng=rng)
    except SolverFailure as exc:
        print(f"lawn-swipt slot: the solver failed: {exc}", file=sys.stderr)
        return 1
    if args.json:
        payload = decision.to_json()
        payload["frame_bits"] = frame_bits
        payload["uas_ids"] = ids
        print(json.dumps(payload, indent=2))
        return 0
    rate_text = f"D = {frame_bits} bit  " if frame_bits else ""
    print(
        f"scheme {decision.scheme}  FBL formula {decision.fbl_formula}  {rate_text}"
        f"l = {link.blocklength}  R_req = {float(np.max(request.rate_req)):.4f} bit/use  g_min = {decision.g_min[0]:.4f}"
    )
    print(
        f"iterations {decision.iterations}  solver {decision.solver_time_s * 1e3:.2f} ms  "
        f"wall {decision.wall_time_s * 1e3:.2f} ms  solves {_solve_counts(decision.solver_status)}"
    )
    print(
        f"total power {decision.total_power_w:.4f} W  sum P^e {decision.sum_harvested_w:.4e} W  "
        f"normalised objective {decision.normalised_objective:.4e} 1/W"
    )
    header = (
        f"{'id':>3} {'x_m':>7} {'y_m':>7} {'alpha':>10} {'SINR':>9} {'rate':>7} {'eps':>9} "
        f"{'P^r_dBm':>8} {'P^e_dBm':>8} {'rank':>4} {'ok':>3}  reason"
    )
    print(header)
    for k, uas_id in enumerate(ids):
        pr = 10 * np.log10(decision.received_w[k]) + 30
        pe = 10 * np.log10(max(decision.harvested_w[k], 1e-300)) + 30
        print(
            f"{uas_id:>3} {positions[k][0]:>7.1f} {positions[k][1]:>7.1f} {decision.alpha[k]:>10.3e} "
            f"{decision.sinr[k]:>9.4f} {decision.rate_bits[k]:>7.4f} {decision.block_error[k]:>9.2e} "
            f"{pr:>8.2f} {pe:>8.2f} {decision.sdp_rank[k]:>4d} {'yes' if decision.feasible[k] else 'NO':>3}  "
            f"{decision.reason[k]}"
        )
    return 0
