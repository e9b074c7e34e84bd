"""``lawn-swipt run``: launch the GCS and one vehicle process per UAS, fly, summarise."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path

from lawn_swipt.cli.common import (
    add_mavlink_out_arguments,
    add_operator_port_argument,
    add_scenario_argument,
    add_vehicle_safety_arguments,
    bind_addresses,
    check_mavlink_out,
    check_scheme,
    check_speedup,
    fleet_from_args,
    positive_seconds,
    scenario_from_args,
)

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "run",
        help="fly a SITL run: GCS + one process per UAS over real UDP, logged to MCAP",
        description="Launch the base station and one simulated vehicle per UAS on localhost "
        "(real processes, MAVLink 2 over UDP), wait until every UAS arrives or the "
        "duration ends, stop them cleanly and print the run directory and summary.",
    )
    add_scenario_argument(p)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="RUNDIR",
        help="run directory (default: runs/<UTC time>-<scenario name>)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds at most")
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the scenario's)")
    p.add_argument(
        "-n",
        "--uas",
        dest="n_uas",
        type=int,
        default=None,
        metavar="K",
        help="fly K UAS: the scenario's first K, and beyond its fleet UAS with seeded starts and goals "
        "(copies of its last UAS; the same seed gives the same fleet)",
    )
    p.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="X,Y",
        help="start position (m) of the first UAS, repeated for the next ones in order",
    )
    p.add_argument(
        "--goal",
        action="append",
        default=[],
        metavar="X,Y",
        help="destination (m) of the first UAS, repeated for the next ones in order",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="lockstep",
        action="store_true",
        default=True,
        help="slot by slot as fast as possible, deterministic (default)",
    )
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="pace slots at dt of wall clock")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        metavar="X",
        help="lockstep (the same deterministic run), but no faster than X times real time (X >= 1)",
    )
    p.add_argument("--scheme", default="exact", help="beamforming scheme: exact, paper, fairness, mrt, random-ps")
    p.add_argument("--controller", default="mpc", choices=("mpc", "lqr", "pid"))
    add_mavlink_out_arguments(p)
    p.add_argument(
        "--signing",
        choices=("required", "optional", "off"),
        default="required",
        help="MAVLink 2 signing of the GCS-vehicle links (default required; --mavlink-out stays unsigned)",
    )
    p.add_argument(
        "--key-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="signing key (`lawn-swipt keygen`); default LAWN_SWIPT_KEY_FILE / LAWN_SWIPT_KEY, "
        "else a fresh per-run key in RUNDIR/signing.key (0600)",
    )
    p.add_argument(
        "--bind",
        default="127.0.0.1",
        metavar="HOST[:PORT]",
        help="address the GCS binds (PORT default 0: ephemeral) and the host the vehicles bind "
        "(default 127.0.0.1; 0.0.0.0 for tools on other hosts)",
    )
    add_vehicle_safety_arguments(p)
    add_operator_port_argument(p)
    p.add_argument(
        "--inject-solver-failure",
        type=int,
        default=0,
        metavar="EVERY_N",
        help="FOR TESTS: the GCS fails the first beamforming solver call of every N-th slot (fallback "
        "decision, logged and counted in the summary); default 0, none",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lawn_swipt.launch import LaunchError, RunOptions, SitlRun
    from lawn_swipt.signals import stop_on_signals
    from logs.summary import format_summary, summarise_run

    if args.inject_solver_failure < 0:
        raise LaunchError(f"--inject-solver-failure must be >= 0, got {args.inject_solver_failure}")
    scenario = fleet_from_args(scenario_from_args(args), args)
    check_mavlink_out(args)
    positive_seconds("--duration", args.duration)
    check_scheme(args.scheme)
    check_speedup(args.speedup, args.lockstep)
    gcs_bind, vehicle_host = bind_addresses(args.bind)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    run_dir = args.out if args.out is not None else Path("runs") / f"{stamp}-{scenario.name}"
    if run_dir.exists() and not run_dir.is_dir():
        raise LaunchError(f"--out {run_dir} is a file, not a run directory: choose another --out")
    if run_dir.exists() and any(run_dir.glob("*.mcap*")):
        raise LaunchError(f"{run_dir} already holds a run: choose another --out")
    options = RunOptions(
        seed=args.seed,
        lockstep=args.lockstep,
        speedup=args.speedup,
        duration_s=args.duration,
        scheme=args.scheme,
        controller=args.controller,
        mavlink_out=tuple(args.mavlink_out),
        mavlink_out_dialect=args.mavlink_out_dialect,
        gcs_bind=gcs_bind,
        vehicle_bind_host=vehicle_host,
        signing=args.signing,
        key_file=str(args.key_file) if args.key_file is not None else None,
        fence=args.fence,
        failsafe_action=args.failsafe_action,
        operator_port=args.operator_port,
        inject_solver_failure_every=args.inject_solver_failure,
    )
    with (
        stop_on_signals(),  # SIGTERM / SIGHUP: the clean stop of Ctrl-C (every process ends, logs finished)
        SitlRun(scenario, run_dir, options) as run,
        tqdm(total=0, unit="slot", desc="flying", leave=False, disable=None) as bar,
    ):

        def progress(n: int, total: int) -> None:
            bar.total = total
            bar.update(n - bar.n)

        status = run.wait(progress)
    if status == 1 and (run_dir / "gcs.stderr").is_file():  # a bug in the GCS: show its traceback, exit 1
        sys.stderr.write((run_dir / "gcs.stderr").read_text())
        print(
            f"lawn-swipt run: the GCS failed (a bug; its stderr above is also in {run_dir / 'gcs.stderr'})",
            file=sys.stderr,
        )
        return 1
    if status != 0:
        raise LaunchError(f"the GCS exited with status {status}; see {run_dir / 'gcs.stderr'}")
    summary = summarise_run(run_dir)
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2, default=str))
    else:
        print(f"run directory: {run_dir}")
        print(format_summary(summary))
    return 0
