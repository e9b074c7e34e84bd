"""``lawn-swipt track``: fly every UAS in one process with perfect command delivery.

One run (default): the scenario's starts, one controller, per-UAS RMSE to the reference
(flown position at slot n vs reference at slot n), max error, minimum clearance to every
NFZ (at that NFZ's position at the time) and arrival. ``--seeds N``: N runs (run 0 from the
scenario's starts, runs 1.. from random boundary entries) for each of Fig. 4's controllers
(MPC Nc=10, MPC Nc=20, LQR, PID), one campaign job per (seed, controller) on the campaign engine
(:mod:`lawn_swipt.campaign`: a 2-worker Dask LocalCluster by default, ``--scheduler`` for a
cluster, ``--campaign DIR`` to keep the job files and resume), and the CDF of RMSE per controller
as CSV and PNG.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from lawn_swipt.cli.common import add_scenario_argument, scenario_from_args, write_json
from lawn_swipt.cli.engine_args import add_engine_arguments, engine_options

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "track",
        help="closed-loop tracking of the planned references (MPC, LQR or PID)",
        description="Fly every UAS with the chosen controller on the truth model with wind; report tracking "
        "error, NFZ clearance and arrival. With --seeds, compare MPC (Nc=10, 20), LQR and PID over "
        "random wind seeds and boundary entry points (the paper's Fig. 4).",
    )
    add_scenario_argument(parser)
    parser.add_argument("--controller", choices=("mpc", "lqr", "pid"), default="mpc", help="controller (default mpc)")
    parser.add_argument("--horizon", type=int, default=None, metavar="N", help="MPC horizon Nc (default: scenario)")
    parser.add_argument(
        "--seeds",
        type=int,
        default=0,
        metavar="N",
        help="compare all four controllers over N seeds and write the RMSE CDF",
    )
    parser.add_argument("--no-keep-out", action="store_true", help="drop the MPC's NFZ keep-out rows")
    add_engine_arguments(parser, "--seeds")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the metrics as JSON")
    parser.add_argument(
        "--plot",
        default=None,
        metavar="OUT.png",
        help="write a figure: the flown paths (one run) or the RMSE CDF (--seeds; default track_rmse_cdf.png)",
    )
    parser.add_argument(
        "--csv",
        default=None,
        metavar="OUT.csv",
        help="with --seeds: the RMSE CDF per controller (default: the plot's name with .csv)",
    )
    parser.set_defaults(func=_track)


def _track(args: argparse.Namespace) -> int:
    from lawn_swipt.errors import UsageError

    scenario = scenario_from_args(args)
    if args.horizon is not None and args.horizon < 1:
        raise UsageError(f"--horizon must be >= 1, got {args.horizon}")
    if args.seeds < 0:
        raise UsageError(f"--seeds must be >= 0, got {args.seeds}")
    if args.seeds:
        return _sweep(args, scenario)
    return _single(args, scenario)


def _single(args: argparse.Namespace, scenario) -> int:
    from lawn_swipt.loop import ControllerSpec, fly, plan_for_seed

    keep_out = False if args.no_keep_out else None
    spec = ControllerSpec(
        args.controller,
        args.horizon if args.controller == "mpc" else None,
        keep_out if args.controller == "mpc" else None,
    )
    _, refs = plan_for_seed(scenario, 0)
    result = fly(scenario, refs, spec, 0)
    print(f"controller {result.label}, scenario {scenario.name}, dt {scenario.control.dt_s:g} s")
    print(f"{'UAS':>4} {'RMSE m':>8} {'max m':>7} {'clear m':>8} {'nearest':>8} {'arrived':>8} {'t s':>6}")
    for t in result.tracks:
        nearest = min(t.clearance_m, key=lambda name: t.clearance_m[name]) if t.clearance_m else "-"
        print(
            f"{t.uas_id:>4} {t.rmse_m:8.3f} {t.max_error_m:7.2f} {t.min_clearance_m:8.2f} {nearest:>8} "
            f"{'yes' if t.arrived else 'no':>8} {t.t_s[-1]:6.1f}"
        )
    if args.json:
        write_json(args.json, result.summary())
    if args.plot:
        from lawn_swipt.loop_plot import plot_paths

        plot_paths(scenario, result, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _sweep(args: argparse.Namespace, scenario) -> int:
    import numpy as np

    from lawn_swipt.campaign.engine import run_records
    from lawn_swipt.loop import PAPER_SPECS, ControllerSpec

    specs = tuple(
        ControllerSpec(s.kind, s.horizon, False if (args.no_keep_out and s.kind == "mpc") else None)
        for s in PAPER_SPECS
    )
    data = {
        "kind": "track",
        "scenarios": [args.scenario or "default"],
        "seeds": {"start": 0, "count": args.seeds},
        "controllers": [s.label for s in specs],
    }
    records = run_records(data, engine_options(args), Path(args.campaign) if args.campaign else None)
    results = sorted((_track_result(r["detail"]) for r in records), key=lambda r: (r.seed_index, r.label))
    labels = [s.label for s in specs]
    rmse = {lab: np.sort([t.rmse_m for r in results if r.label == lab for t in r.tracks]) for lab in labels}
    print(f"{args.seeds} seeds x {len(scenario.uas)} UAS, scenario {scenario.name}")
    print(f"{'controller':<20} {'median RMSE m':>14} {'mean':>7} {'p90':>7} {'min clear m':>12} {'arrived':>8}")
    for lab in labels:
        tracks = [t for r in results if r.label == lab for t in r.tracks]
        clear = min(t.min_clearance_m for t in tracks)
        arrived = sum(t.arrived for t in tracks)
        print(
            f"{lab:<20} {np.median(rmse[lab]):14.3f} {np.mean(rmse[lab]):7.3f} {np.quantile(rmse[lab], 0.9):7.3f} "
            f"{clear:12.2f} {arrived:>4}/{len(tracks)}"
        )
    plot = Path(args.plot or "track_rmse_cdf.png")
    table = Path(args.csv) if args.csv else plot.with_suffix(".csv")
    table.parent.mkdir(parents=True, exist_ok=True)
    with table.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "rmse_m", "cdf"])
        for lab in labels:
            vals = rmse[lab]
            for i, v in enumerate(vals):
                w.writerow([lab, f"{v:.6f}", f"{(i + 1) / len(vals):.6f}"])
    from lawn_swipt.loop_plot import plot_cdf

    plot_cdf(
        rmse,
        plot,
        f"{args.seeds} seeds x {len(scenario.uas)} UAS, wind {scenario.wind.mean_mps} m/s "
        f"+ OU gust {scenario.wind.gust_sigma_mps:g} m/s",
    )
    print(f"wrote {table} and {plot}")
    if args.json:
        write_json(args.json, {"seeds": args.seeds, "runs": [r.summary() for r in results]})
    return 0


def _track_result(detail: dict):
    """A TrackResult (metrics only, no trajectories) from a track job's record detail (its summary())."""
    import math

    import numpy as np

    from lawn_swipt.loop import TrackResult, UasTrack

    empty = np.zeros((0, 4))

    def track(u: dict) -> UasTrack:
        clearance = {k: (math.inf if v is None else float(v)) for k, v in u["clearance_m"].items()}
        return UasTrack(
            u["uas_id"],
            np.zeros(0),
            empty,
            empty,
            np.zeros((0, 2)),
            np.array([u["max_r_st_bits"]]),
            np.array([u["median_solve_time_s"]]),
            float(u["rmse_m"]),
            float(u["max_error_m"]),
            clearance,
            bool(u["arrived"]),
            math.inf if u["arrival_time_s"] is None else float(u["arrival_time_s"]),
            int(u["failed_solves"]),
            int(u["lost_commands"]),
        )

    starts = {int(k): (float(v[0]), float(v[1])) for k, v in detail["starts_m"].items()}
    return TrackResult(detail["controller"], int(detail["seed_index"]), starts, tuple(track(u) for u in detail["uas"]))
