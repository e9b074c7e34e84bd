"""``lawn-swipt plan [FILE] [--json OUT] [--plot OUT.png]``: stream-function references (Section IV)."""

from __future__ import annotations

import argparse
import time

from lawn_swipt.cli.common import add_scenario_argument, check_output_file, scenario_from_args, write_json, writing

__all__ = ["plan_payload", "reference_figures", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plan",
        help="plan the stream-function reference of every UAS",
        description="Integrate each UAS's guidance field (NFZs moving) into a sampled reference; print a "
        "summary per UAS, optionally write the references and NFZ tracks as JSON and a figure.",
    )
    add_scenario_argument(parser)
    parser.add_argument("--json", metavar="OUT", default=None, help="write references and NFZ tracks as JSON")
    parser.add_argument("--plot", metavar="OUT.png", default=None, help="write the streamline/reference figure")
    parser.set_defaults(func=_plan)


def reference_figures(scenario, ref) -> dict:
    """A reference's clearance (to the zone edge and to the margin, where and when smallest) and its
    duration against the straight-line time (start-destination distance / cruise speed)."""
    import math

    from gcs_bs.planner import reference_clearance

    c = reference_clearance(ref.t_s, ref.state[:, :2], scenario.nfz_set)
    u = scenario.uas_by_id(ref.uas_id)
    dest = u.destination_m
    straight = math.hypot(ref.state[0, 0] - dest[0], ref.state[0, 1] - dest[1]) / scenario.stream.cruise_speed_mps
    finite = math.isfinite(c.min_edge_m)  # no NFZ: no clearance (JSON null)
    return {
        "min_clearance_edge_m": c.min_edge_m if finite else None,
        "min_clearance_margin_m": c.min_margin_m if finite else None,
        "nearest_nfz": c.zone,
        "nearest_t_s": c.t_s,
        "nearest_position_m": list(c.position_m) if finite else None,
        "straight_line_s": straight,
        "duration_ratio": ref.duration_s / straight if straight > 0 else math.inf,
    }


def plan_payload(scenario, refs) -> dict:
    """JSON-ready content: per UAS the sampled reference, per NFZ its track."""
    import numpy as np

    from gcs_bs.planner import min_clearance, nfz_tracks

    t_end = max(r.duration_s for r in refs.values())
    times = np.arange(0.0, t_end + 1e-9, scenario.control.dt_s)
    return {
        "scenario": scenario.name,
        "superposition": scenario.stream.superposition,
        "dt_s": scenario.control.dt_s,
        "uas": [
            {
                "id": ref.uas_id,
                "arrived": ref.arrived,
                "duration_s": ref.duration_s,
                "path_length_m": ref.path_length_m(),
                "min_clearance_m": min_clearance(ref, scenario),
                **reference_figures(scenario, ref),
                "reference": {
                    "t_s": ref.t_s.tolist(),
                    "x_m": ref.state[:, 0].tolist(),
                    "y_m": ref.state[:, 1].tolist(),
                    "theta_rad": ref.state[:, 2].tolist(),
                    "v_mps": ref.state[:, 3].tolist(),
                    "u1_mps2": ref.u[:, 0].tolist(),
                    "u2_mps2": ref.u[:, 1].tolist(),
                },
            }
            for ref in refs.values()
        ],
        "nfz": [
            {
                "name": tr.name,
                "radius_m": tr.radius_m,
                "margin_m": tr.margin_m,
                "track": {
                    "t_s": tr.t_s.tolist(),
                    "x_m": tr.x_m.tolist(),
                    "y_m": tr.y_m.tolist(),
                    "radius_m": [tr.radius_m] * len(tr.t_s),
                },
            }
            for tr in nfz_tracks(scenario, times)
        ],
    }


def _plan(args: argparse.Namespace) -> int:
    from gcs_bs.planner import min_clearance, plan_references

    scenario = scenario_from_args(args)
    check_output_file("--json", args.json)
    check_output_file("--plot", args.plot)
    start = time.perf_counter()
    refs = plan_references(scenario)
    elapsed = time.perf_counter() - start
    print(
        f"scenario {scenario.name}: {len(refs)} UAS, {len(scenario.nfz)} NFZs, superposition "
        f"{scenario.stream.superposition}, planned in {elapsed * 1e3:.0f} ms"
    )
    for ref in refs.values():
        clear = " ".join(f"{name}={value:.1f}" for name, value in min_clearance(ref, scenario).items())
        fig = reference_figures(scenario, ref)
        print(
            f"UAS {ref.uas_id}: duration {ref.duration_s:.1f} s (straight line {fig['straight_line_s']:.1f} s, "
            f"x{fig['duration_ratio']:.2f}), path {ref.path_length_m():.1f} m, arrived {'yes' if ref.arrived else 'NO'}, "
            + (
                f"clearance to edge {fig['min_clearance_edge_m']:.2f} m, to margin {fig['min_clearance_margin_m']:.2f} m "
                f"({fig['nearest_nfz']} at t = {fig['nearest_t_s']:.1f} s), min clearance [m] {clear}"
                if fig["nearest_nfz"]
                else "no NFZ"
            )
        )
    if args.json:
        with writing("--json", args.json):
            write_json(args.json, plan_payload(scenario, refs))
        print(f"wrote {args.json}")
    if args.plot:
        from gcs_bs.planner.plot import plot_plan

        with writing("--plot", args.plot):
            plot_plan(scenario, refs, args.plot)
        print(f"wrote {args.plot}")
    return 0
