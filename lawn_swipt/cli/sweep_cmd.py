"""``lawn-swipt sweep KIND``: the paper's Figs. 5-9 as CSV and PNG over the default flight."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from lawn_swipt.cli.common import add_scenario_argument, scenario_from_args
from lawn_swipt.cli.engine_args import add_engine_arguments, engine_options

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
    add_engine_arguments(parser, "the (setting, scheme) jobs")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from gcs_bs.beamforming.sweep import flight_slots, plot_sweep, write_sweep_csv
    from gcs_bs.beamforming.sweep_plot import fixed_settings_text
    from lawn_swipt.errors import UsageError
    from protocol.mavlink import command_frame_bits

    scenario = scenario_from_args(args)
    schemes = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    bad = [s for s in schemes if s not in _SCHEMES]
    if bad or not schemes:
        raise UsageError(f"--schemes: unknown {', '.join(bad) or '(none given)'} (choose from {', '.join(_SCHEMES)})")
    if args.stride < 1 or (args.paper_stride is not None and args.paper_stride < 1):
        raise UsageError("--stride and --paper-stride must be >= 1")
    frame_bits = command_frame_bits(False)
    t0 = time.perf_counter()
    rows = _sweep_rows(args, schemes)
    slots = flight_slots(scenario, args.stride)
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


def _sweep_rows(args: argparse.Namespace, schemes: tuple[str, ...]) -> list[dict[str, Any]]:
    """Run the sweep as a slot-sweep campaign (one job per setting x scheme) and return its rows as
    the sweep rows hold: per (x, scheme), the per-slot arrays of ``run_flight``."""
    from gcs_bs.beamforming.sweep import sweep_settings
    from lawn_swipt.campaign.engine import run_records

    points = sweep_settings(args.kind)
    options: dict[str, Any] = {"stride": args.stride, "warm_start": args.kind != "convergence"}
    if args.paper_stride:
        options["stride_by_scheme"] = {"paper": args.paper_stride}
    data: dict[str, Any] = {
        "kind": "slot-sweep",
        "scenarios": [args.scenario or "default"],
        "schemes": list(schemes),
        "options": options,
    }
    keys = {key for _, ov in points for key in ov}
    if keys:
        (key,) = keys
        data["grid"] = {key: [ov[key] for _, ov in points]}
    records = run_records(data, engine_options(args), Path(args.campaign) if args.campaign else None)
    # job order: scheme-major, the grid inside; the sweep rows: x-major, schemes inside
    by_job = {(r["job"]["scheme"], tuple(r["job"]["grid"].values())): r for r in records}
    rows = []
    for x, ov in points:
        for scheme in schemes:
            rows.append({"x": x, "scheme": scheme, **_flight_arrays(by_job[(scheme, tuple(ov.values()))])})
    return rows


def _flight_arrays(record: dict[str, Any]) -> dict[str, Any]:
    """A slot-sweep job's record as ``run_flight``'s per-slot arrays."""
    import json

    import numpy as np

    slots = record["rows"]
    n_uas = int(record["summary"]["n_uas"])
    ids = str(record["summary"]["uas_ids"]).split(",")

    def col(name: str, dtype: Any = float) -> np.ndarray:
        return np.array([row[name] for row in slots], dtype=dtype)

    harvest_uas = np.array([json.loads(row["harvest_uas_w"]) for row in slots], dtype=float).reshape(-1, n_uas)
    return {
        "harvest_w": col("sum_harvest_w"),
        "objective": col("objective_per_w"),
        "iterations": col("iterations", int),
        "served": col("served", int),
        "served_mask": np.array([[k in row["served_set"].split(",") for k in ids] for row in slots], dtype=bool),
        "harvest_uas_w": harvest_uas,
        "feasible": col("feasible", int),
        "wall_s": col("solve_wall_s"),
        "index": col("slot", int),
        "t_s": col("t_s"),
        "histories": [tuple(json.loads(row["history_w"])) for row in slots],
        "rate_req": float(record["summary"]["rate_req_bit_per_use"]),
        "n_uas": n_uas,
        "task_s": float(record["wall_s"] or 0.0),
    }
