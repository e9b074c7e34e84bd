"""The ``lawn-swipt`` command: where planner, controllers, vehicles and logs are composed.

Each subcommand lives in its own module under ``lawn_swipt.cli`` exposing
``register(subparsers)``; heavy imports happen inside the command, not at parser build.

Exit statuses of :func:`main`: 0 done; 2 a user error (:data:`USER_ERRORS`: bad options, a
scenario or log at fault), shown as one line on stderr; 1 anything else, which is a bug and
is shown with its traceback. Ctrl-C (KeyboardInterrupt) is not turned into a status by
:func:`main`: it propagates after the command's own clean-up (a SITL run stops its processes,
which finish their logs), so an in-process caller stops too; commands that launch processes
turn SIGTERM and SIGHUP into the same stop (:class:`lawn_swipt.signals.Terminated`).
:func:`console_main`, the ``lawn-swipt`` script, prints one line for it and exits 128 + the
signal's number (130 for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP), as a shell expects. (``replay``
is the one command that reports how far it got and returns 130 itself.)
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from typing import NoReturn

from gcs_bs.errors import GcsUserError
from lawn_swipt.errors import LawnSwiptUserError
from logs.errors import LogUserError
from protocol.errors import ProtocolUserError
from uas_sim.errors import UasSimUserError

__all__ = ["COMMAND_MODULES", "USER_ERRORS", "build_parser", "console_main", "main", "package_version"]

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "lawn_swipt.cli.scenario_cmd",
    "lawn_swipt.cli.plan_cmd",
    "lawn_swipt.cli.track_cmd",
    "lawn_swipt.cli.stress_cmd",
    "lawn_swipt.cli.slot_cmd",
    "lawn_swipt.cli.sweep_cmd",
    "lawn_swipt.cli.campaign_cmd",
    "lawn_swipt.cli.run_cmd",
    "lawn_swipt.cli.fleet_cmd",
    "lawn_swipt.cli.keygen_cmd",
    "lawn_swipt.cli.summary_cmd",
    "lawn_swipt.cli.log_cmd",
    "lawn_swipt.cli.replay_cmd",
    "lawn_swipt.cli.verify_cmd",
    "lawn_swipt.cli.report_cmd",
    "lawn_swipt.cli.export_tlog_cmd",
    "lawn_swipt.cli.mavlink_cmd",
    "lawn_swipt.cli.bench_cmd",
)

#: The user-error class of each package: one line and exit 2; every other exception is a bug.
USER_ERRORS: tuple[type[Exception], ...] = (
    ProtocolUserError,
    GcsUserError,
    UasSimUserError,
    LogUserError,
    LawnSwiptUserError,
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="lawn-swipt",
        description="MAVLink SITL bridge for 'LAWNs Meet SWIPT': plan, control, beamform, fly, log.",
    )
    parser.add_argument("--version", action="version", version=f"lawn-swipt {package_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def package_version() -> str:
    """This code's version (``--version``): ``lawn_swipt.__version__``, which pyproject reads too,
    so that a tree, its installed metadata and a campaign's recorded code version agree."""
    import lawn_swipt

    return lawn_swipt.__version__


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``lawn-swipt``; the exit status: 2 for a user error (one line on stderr), 1 for a bug
    (its traceback on stderr). KeyboardInterrupt propagates (see the module doc)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"lawn-swipt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our output left (``lawn-swipt log cat RUN | head``): quietly
        _silence_stdout()
        return 141  # as a process killed by SIGPIPE
    except Exception:  # noqa: BLE001 - not a user error: a bug, shown with its traceback
        print(
            f"lawn-swipt {args.command}: internal error (a bug; please report it with this traceback):", file=sys.stderr
        )
        traceback.print_exc()
        return 1


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again on the closed pipe."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no real stdout (in-process callers with a captured stream)
        pass
    finally:
        os.close(devnull)


def console_main() -> NoReturn:
    """The ``lawn-swipt`` script: :func:`main`, with Ctrl-C (130) and SIGTERM/SIGHUP (143/129) reported in one line."""
    from lawn_swipt.signals import Terminated, exit_status

    try:
        status = main()
    except KeyboardInterrupt as exc:
        what = f"terminated ({exc.args[0]})" if isinstance(exc, Terminated) else "interrupted"
        with contextlib.suppress(OSError):  # stderr may be a closed pipe too
            print(f"lawn-swipt: {what}", file=sys.stderr)
        sys.exit(exit_status(exc))
    sys.exit(status)
