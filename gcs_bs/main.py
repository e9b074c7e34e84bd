"""``python -m gcs_bs``: the base-station (GCS) process.

Exit statuses: 0 the run ended; 2 a user error (bad options, scenario, key or log directory),
one line on stderr; anything else is a bug and ends the process with its traceback (status 1).
SIGINT, SIGTERM and SIGHUP stop the run at the next slot with the log finished, as does a
closed stdout (the reader of ``--progress`` left: its launcher ended) and, with
``--exit-with-parent``, the end of the process that started this one. However the run ends
(also on an error), every vehicle is told with a signed LAWN_END_OF_RUN and lands
(:meth:`gcs_bs.station.Station.end_run`). An exception that ends the run is also written to
the log (``/gcs/error``: type, message, traceback; for a controller that failed in the worker
process, the worker's traceback too).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gcs_bs.beamforming import SCHEMES
from gcs_bs.errors import GcsUserError
from gcs_bs.station import Station, StationConfig
from logs.errors import LogUserError
from logs.recorder import McapLog
from logs.records import ReferenceRecord
from protocol.errors import ProtocolUserError
from protocol.keys import SigningKeyError, add_signing_arguments, load_signing_key, signing_config
from protocol.mavlink import UdpTransport, load_dialect
from protocol.process import host_port, install_stop_handlers, load_run_scenario, parent_watch, write_ready_file

__all__ = ["build_parser", "main"]


def _floats(a: np.ndarray) -> tuple[float, ...]:
    return tuple(np.asarray(a, dtype=float).tolist())


def _stall(text: str) -> tuple[int, float]:
    slot, _, seconds = text.partition(":")
    try:
        value = int(slot), float(seconds)
    except ValueError:
        value = (-1, math.nan)
    if value[0] < 0 or not (math.isfinite(value[1]) and value[1] >= 0.0):
        raise argparse.ArgumentTypeError(f"expected SLOT:SECONDS (slot >= 0, seconds >= 0), got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m gcs_bs", description="The lawn-swipt base station / GCS process.")
    p.add_argument("--scenario", default=None, metavar="FILE", help="scenario YAML (default: the paper scenario)")
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the scenario's)")
    p.add_argument(
        "--bind",
        type=host_port,
        default=("127.0.0.1", 0),
        metavar="HOST:PORT",
        help="address the vehicles send to (port 0: ephemeral; default 127.0.0.1:0)",
    )
    p.add_argument("--scheme", choices=SCHEMES, default="exact", help="beamforming scheme (default exact)")
    p.add_argument("--controller", choices=("mpc", "lqr", "pid"), default="mpc", help="controller (default mpc)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="lockstep",
        action="store_true",
        default=True,
        help="advance slot by slot as fast as the vehicles answer (default; deterministic)",
    )
    mode.add_argument("--realtime", dest="lockstep", action="store_false", help="pace slots at dt of wall clock")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        metavar="X",
        help="lockstep, but no faster than X times real time (X >= 1; default: as fast as the vehicles answer)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds at most")
    p.add_argument("--run-dir", type=Path, default=None, help="write gcs.mcap here")
    p.add_argument("--ready-file", type=Path, default=None, help="write the bound address here (JSON) once listening")
    p.add_argument("--progress", action="store_true", help="print 'progress N TOTAL' lines on stdout")
    p.add_argument(
        "--lost-after-s",
        type=float,
        default=3.0,
        metavar="S",
        help="mark a vehicle lost after this long without hearing it (default 3 s)",
    )
    p.add_argument(
        "--controller-worker",
        choices=("auto", "on", "off"),
        default="auto",
        help="run the UAS controllers in a worker process beside the beamforming (same commands; "
        "auto: on with 2 or more CPUs)",
    )
    p.add_argument(
        "--start-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="wait this long for every vehicle's first report before flying without it (default 60)",
    )
    p.add_argument(
        "--inject-solver-failure",
        type=int,
        default=0,
        metavar="EVERY_N",
        help="FOR TESTS: make the first beamforming solver call of every N-th slot fail (the slot flies "
        "the fallback decision, logged on /gcs/solver_failure and counted); 0 (default) injects nothing",
    )
    p.add_argument(
        "--inject-slot-stall",
        type=_stall,
        default=(0, 0.0),
        metavar="SLOT:SECONDS",
        help="FOR TESTS: at slot SLOT compute (hold the CPU) for SECONDS of wall clock inside the "
        "slot's decision, as a slow solve does; default: never",
    )
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="end the run (vehicles landed, log finished) when the process that started this one ends",
    )
    add_signing_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the station until every UAS arrives or the duration ends; exit 2 on user errors."""
    args = build_parser().parse_args(argv)
    parent_gone = parent_watch() if args.exit_with_parent else None
    try:
        scenario = load_run_scenario(args.scenario, args.seed)
        seed = scenario.seed
        signing = None
        if args.signing != "off":
            source = load_signing_key(args.key_file)
            if source is None:
                raise SigningKeyError(
                    f"signing {args.signing} needs a key: --key-file FILE, LAWN_SWIPT_KEY_FILE or "
                    "LAWN_SWIPT_KEY (make one with `lawn-swipt keygen`), or --signing off"
                )
            signing = signing_config(
                source.key,
                args.signing,
                link_id=0,
                dialect=load_dialect(),
                base_ticks=args.signing_base_ticks,
                peer_link_ids=frozenset({1}),  # vehicles sign on link 1 (uas_sim.main)
            )
        if args.speedup is not None and not (math.isfinite(args.speedup) and args.speedup >= 1.0):
            raise GcsUserError(f"--speedup must be >= 1 (1: real time), got {args.speedup:g}")
        if args.speedup is not None and not args.lockstep:
            raise GcsUserError("--speedup paces a lockstep run: not with --realtime")
        if args.inject_solver_failure < 0:
            raise GcsUserError(f"--inject-solver-failure must be >= 0, got {args.inject_solver_failure}")
        if not args.lost_after_s > 0:
            raise GcsUserError(f"--lost-after-s must be > 0, got {args.lost_after_s}")
        transport = UdpTransport(bind=args.bind)
        worker = args.controller_worker == "on" or (args.controller_worker == "auto" and (os.cpu_count() or 1) >= 2)
        config = StationConfig(
            scenario,
            seed,
            args.scheme,
            args.controller,
            args.lockstep,
            args.duration,
            lost_after_s=args.lost_after_s,
            signing=signing,
            controller_worker=worker,
            speedup=args.speedup,
            inject_solver_failure_every=args.inject_solver_failure,
            inject_stall=args.inject_slot_stall,
            start_timeout_s=args.start_timeout,
        )
        log = McapLog(args.run_dir, "gcs", scenario=scenario) if args.run_dir is not None else None
        station = Station(config, transport, log)
    except (ProtocolUserError, GcsUserError, LogUserError) as exc:
        print(f"gcs_bs: error: {exc}", file=sys.stderr)
        return 2

    def _stop() -> None:
        station.stop_requested = True

    install_stop_handlers(_stop)
    if log is not None:
        for k, ref in station.refs.items():
            st, u = ref.state, ref.u
            log.write_record(
                ReferenceRecord(
                    uas_id=k,
                    dt_s=float(ref.dt_s),
                    arrived=bool(ref.arrived),
                    t_s=_floats(ref.t_s),
                    x_m=_floats(st[:, 0]),
                    y_m=_floats(st[:, 1]),
                    theta_rad=_floats(st[:, 2]),
                    v_mps=_floats(st[:, 3]),
                    u1_mps2=_floats(u[:, 0]),
                    u2_mps2=_floats(u[:, 1]),
                ),
                0,
            )
    if args.ready_file is not None:
        write_ready_file(args.ready_file, transport.local_address)

    def _progress(n: int, total: int) -> None:
        if parent_gone is not None and parent_gone():
            station.stop_requested = True
        if args.progress and (n % 10 == 0 or n == total) and not station.stop_requested:
            try:
                print(f"progress {n} {total}", flush=True)
            except BrokenPipeError:  # whoever read our progress is gone (its launcher ended): stop
                _silence(sys.stdout)
                station.stop_requested = True

    status = "ok"
    try:
        station.run(_progress)
        return 0
    except BaseException as exc:
        status = "error"
        if log is not None and not isinstance(exc, KeyboardInterrupt):  # the bug's traceback in the log too
            log.write_json(
                "/gcs/error",
                {"type": type(exc).__name__, "message": str(exc), "traceback": traceback.format_exc()},
                int(round(station.result.slots * station.dt_s * 1e9)),
            )
        raise
    finally:
        try:
            station.end_run()  # the vehicles land, whatever ended the run
        except OSError as exc:  # the socket failed: the vehicles will go to failsafe (and idle-exit)
            print(f"gcs_bs: could not end the run at the vehicles: {exc}", file=sys.stderr)
        if log is not None:
            log.write_record(station.summary_record(), int(round(station.result.slots * station.dt_s * 1e9)))
            log.close(status)
        station.decider.close()
        if station.keepalive is not None:
            station.keepalive.close()
        transport.close()


def _silence(stream: object) -> None:
    """Point a closed pipe's descriptor at /dev/null so later writes and the interpreter's final
    flush do not fail on it again."""
    try:
        fd = stream.fileno()  # type: ignore[attr-defined]
    except (OSError, ValueError, AttributeError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)
