"""``lawn-swipt slot``: solve one slot's beamforming and power splitting and print the decision."""

from __future__ import annotations

import argparse
import json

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
        required=True,
        metavar="X,Y;...",
        help="UAS positions in metres, one per scenario UAS (e.g. '500,230;100,500;400,500')",
    )
    parser.add_argument("--scheme", default="exact", choices=_SCHEMES, help="optimisation scheme (default exact)")
    parser.add_argument("--signed", action="store_true", help="size D for MAVLink 2 signed frames")
    parser.add_argument("--json", action="store_true", help="print JSON (complex numbers as [re, im])")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from lawn_swipt.errors import UsageError
    from protocol.link import required_rate
    from protocol.mavlink import command_frame_bits
    from protocol.seeding import tool_rng

    scenario = scenario_from_args(args)
    positions = parse_positions(args.positions)
    if len(positions) != len(scenario.uas):
        raise UsageError(f"--positions: the scenario has {len(scenario.uas)} UAS, got {len(positions)} positions")
    link = scenario.link
    frame_bits = command_frame_bits(args.signed)
    rate = required_rate(0.0, frame_bits, link.blocklength, link.se_threshold_bps_hz)
    request = SlotRequest.for_scenario(scenario, positions, rate)
    rng = tool_rng(scenario.seed)
    decision = SlotOptimiser(scenario.base_station, link).solve(request, args.scheme, rng=rng)
    if args.json:
        payload = decision.to_json()
        payload["frame_bits"] = frame_bits
        payload["uas_ids"] = [u.id for u in scenario.uas]
        print(json.dumps(payload, indent=2))
        return 0
    print(
        f"scheme {decision.scheme}  FBL formula {decision.fbl_formula}  D = {frame_bits} bit  "
        f"l = {link.blocklength}  R_req = {rate:.4f} bit/use  g_min = {decision.g_min[0]:.4f}"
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
    for k, vehicle in enumerate(scenario.uas):
        pr = 10 * np.log10(decision.received_w[k]) + 30
        pe = 10 * np.log10(max(decision.harvested_w[k], 1e-300)) + 30
        print(
            f"{vehicle.id:>3} {positions[k][0]:>7.1f} {positions[k][1]:>7.1f} {decision.alpha[k]:>10.3e} "
            f"{decision.sinr[k]:>9.4f} {decision.rate_bits[k]:>7.4f} {decision.block_error[k]:>9.2e} "
            f"{pr:>8.2f} {pe:>8.2f} {decision.sdp_rank[k]:>4d} {'yes' if decision.feasible[k] else 'NO':>3}  "
            f"{decision.reason[k]}"
        )
    return 0
