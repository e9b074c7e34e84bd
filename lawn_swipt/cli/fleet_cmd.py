"""``lawn-swipt fleet``: start only the vehicles, for a GCS that runs on another host.

On the GCS host::

    python -m gcs_bs --bind 0.0.0.0:14600 --run-dir runs/gcs-side --key-file run.key

On the vehicle host::

    lawn-swipt fleet --gcs GCS_HOST:14600 --bind VEHICLE_HOST --out runs/fleet-side --key-file run.key

Every vehicle of the scenario binds ``--bind``:0, sends to ``--gcs``, enters on its
reference's first state (as under ``lawn-swipt run``) and logs to ``--out``. The command
prints each vehicle's address and returns when every vehicle has ended: once the GCS ends
the run (each vehicle lands and ends, exit 0), after ``--idle-exit`` seconds without the
GCS, or on SIGTERM (exit 0), Ctrl-C (exit 130) or SIGHUP (exit 129); every log is finished
and no vehicle is left running either way.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from lawn_swipt.cli.common import (
    add_mavlink_out_arguments,
    add_operator_port_argument,
    add_scenario_argument,
    add_vehicle_safety_arguments,
    check_mavlink_out,
    scenario_from_args,
)

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fleet",
        help="start only the vehicles, for a GCS on another host",
        description="Start one vehicle process per UAS pointed at a GCS elsewhere "
        "(python -m gcs_bs --bind HOST:PORT on that host); wait until they end.",
    )
    add_scenario_argument(p)
    p.add_argument("--gcs", required=True, metavar="HOST:PORT", help="the GCS's UDP address")
    p.add_argument("--bind", default="127.0.0.1", metavar="HOST", help="address the vehicles bind (default 127.0.0.1)")
    p.add_argument("--out", type=Path, required=True, metavar="RUNDIR", help="where the vehicles' logs go")
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the scenario's); as the GCS's")
    add_mavlink_out_arguments(p)
    p.add_argument(
        "--idle-exit",
        type=float,
        default=60.0,
        metavar="S",
        help="a vehicle ends after this long without its GCS (default 60 s)",
    )
    p.add_argument("--key-file", default=None, metavar="FILE", help="the GCS's signing key (32 bytes)")
    p.add_argument(
        "--signing",
        choices=("required", "optional", "off"),
        default="required",
        help="MAVLink 2 signing policy, as the GCS's (default required)",
    )
    add_vehicle_safety_arguments(p)
    add_operator_port_argument(p)
    p.set_defaults(func=_fleet)


def _fleet(args: argparse.Namespace) -> int:
    from lawn_swipt.launch import LaunchError, RunOptions, SitlRun
    from lawn_swipt.signals import Terminated, stop_on_signals
    from protocol.process import host_port

    scenario = scenario_from_args(args)
    check_mavlink_out(args)
    try:
        gcs = host_port(args.gcs)
    except argparse.ArgumentTypeError as exc:
        raise LaunchError(f"--gcs: {exc}") from None
    if not args.idle_exit > 0:
        raise LaunchError(f"--idle-exit must be > 0, got {args.idle_exit}")
    if args.signing != "off" and args.key_file is None:
        from protocol.keys import load_signing_key

        if load_signing_key(None) is None:  # a per-run key made here would not be the GCS's
            raise LaunchError(
                "signing needs the GCS's key: --key-file FILE, LAWN_SWIPT_KEY_FILE or LAWN_SWIPT_KEY, "
                "or --signing off (as the GCS)"
            )
    if args.out.exists() and any(args.out.glob("uas*.mcap*")):
        raise LaunchError(f"{args.out} already holds vehicle logs: choose another --out")
    options = RunOptions(
        seed=args.seed,
        mavlink_out=tuple(args.mavlink_out),
        mavlink_out_dialect=args.mavlink_out_dialect,
        vehicle_bind_host=args.bind,
        vehicle_idle_exit_s=args.idle_exit,
        signing=args.signing,
        key_file=args.key_file,
        fence=args.fence,
        failsafe_action=args.failsafe_action,
        operator_port=args.operator_port,
    )
    run = SitlRun(scenario, args.out, options)
    # SIGTERM, the fleet's normal end: stop it below (every log finished), exit 0; Ctrl-C and
    # SIGHUP (KeyboardInterrupt, Terminated) stop the fleet below as well, then propagate
    try:
        with stop_on_signals():
            try:
                run.start_fleet(gcs)
                for k, (host, port) in sorted(run.vehicle_addresses.items()):
                    op = run.operator_addresses.get(k)
                    operator = f", operator port {op[1]}" if op is not None else ""
                    print(f"uas {k} listening on {host}:{port}, sending to {args.gcs}{operator}", flush=True)
                run.wait_fleet()
            finally:
                run.stop()
    except Terminated as exc:
        if exc.signum != signal.SIGTERM:
            raise
    failed = {k: p.returncode for k, p in run.vehicles.items() if p.returncode != 0}
    if failed:
        raise LaunchError(f"vehicles exited with errors {failed}; see {args.out}/uas<ID>.stderr")
    return 0
