"""``lawn-swipt sweep KIND``: the paper's Figs. 5-9 as CSV and PNG over the default flight."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from lawn_swipt.cli.common import add_scenario_argument, scenario_from_args

__all__ = ["register"]

_KINDS = ("pmax", "antennas", "threshold", "convergence", "objective")
_SCHEMES = ("exact", "paper", "fairness", "mrt", "random-ps")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="paper Figs. 5-9: convergence, objective over time, harvest vs Pmax / Nt / SE threshold",
        description="Run every scheme over the slots of the default flight (subsampled by --stride) "
        "and write KIND.csv and KIND.png.",
    )
    parser.add_argument("kind", choices=_KINDS, help="which figure")
    add_scenario_argument(parser, positional=False)
    parser.add_argument(
        "--schemes", default=",".join(_SCHEMES), help=f"comma-separated schemes (default {','.join(_SCHEMES)})"
    )
    parser.add_argument("--out", default="sweeps", metavar="DIR", help="output folder (default ./sweeps)")
    parser.add_argument("--stride", type=int, default=20, metavar="N", help="use every N-th slot (default 20)")
    parser.add_argument(
        "--paper-stride",
        type=int,
        default=None,
        metavar="N",
        help="a coarser stride for the slow paper scheme (default: --stride); "
        "its averages are then over other slots than the other schemes'",
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from gcs_bs.beamforming.sweep import plot_sweep, run_sweep, write_sweep_csv
    from gcs_bs.beamforming.sweep_plot import fixed_settings_text
    from lawn_swipt.errors import UsageError
    from protocol.mavlink import command_frame_bits

    scenario = scenario_from_args(args)
    schemes = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    bad = [s for s in schemes if s not in _SCHEMES]
    if bad or not schemes:
        raise UsageError(f"--schemes: unknown {', '.join(bad) or '(none given)'} (choose from {', '.join(_SCHEMES)})")
    if args.stride < 1 or args.workers < 1 or (args.paper_stride is not None and args.paper_stride < 1):
        raise UsageError("--stride, --paper-stride and --workers must be >= 1")
    frame_bits = command_frame_bits(False)
    t0 = time.perf_counter()
    rows, slots = run_sweep(
        args.kind,
        scenario,
        schemes,
        args.stride,
        frame_bits,
        workers=args.workers,
        progress=not args.no_progress,
        paper_stride=args.paper_stride,
    )
    elapsed = time.perf_counter() - t0
    out = Path(args.out)
    dt = scenario.control.dt_s
    write_sweep_csv(args.kind, rows, slots, out / f"{args.kind}.csv", dt)
    plot_sweep(
        args.kind,
        rows,
        slots,
        out / f"{args.kind}.png",
        dt,
        scenario.link.fbl_formula,
        fixed=fixed_settings_text(args.kind, scenario, frame_bits),
        rate_floor=frame_bits / scenario.link.blocklength,
    )
    print(
        f"wrote {out / (args.kind + '.csv')} and {out / (args.kind + '.png')} "
        f"({slots.index.shape[0]} slots, FBL formula {scenario.link.fbl_formula}, {elapsed:.1f} s)"
    )
    for r in rows:
        x = "" if r["x"] != r["x"] else f"{r['x']:g} "
        print(
            f"  {x}{r['scheme']}: mean sum P^e {np.mean(r['harvest_w']) * 1e6:.4g} uW, served "
            f"{np.mean(r['served']):.2f}/{r['n_uas']}, iterations mean {np.mean(r['iterations']):.1f} "
            f"max {int(np.max(r['iterations']))}, {r['task_s']:.1f} s"
        )
    return 0
