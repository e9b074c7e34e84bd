"""``python -m uas_sim``: one simulated vehicle process.

Exit statuses: 0 stopped (the GCS ended the run and the vehicle landed, SIGINT/SIGTERM/SIGHUP,
the GCS went silent, or with ``--exit-with-parent`` its launcher ended); 2 a user error (bad options,
scenario, key, or a UAS id the scenario does not have), one line on stderr; anything else is a
bug and ends the process with its traceback (status 1).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from logs.errors import LogUserError
from logs.recorder import McapLog
from protocol.errors import ProtocolUserError
from protocol.keys import add_signing_arguments, generate_key, load_signing_key, signing_config
from protocol.mavlink import UdpTransport, load_dialect, parse_endpoint
from protocol.process import host_port, install_stop_handlers, load_run_scenario, parent_watch, write_ready_file
from uas_sim.errors import UasSimUserError
from uas_sim.failsafe import FAILSAFE_ACTIONS
from uas_sim.geofence import FENCE_TYPES
from uas_sim.operator import OperatorLink
from uas_sim.vehicle import VehicleConfig, VehicleSim

__all__ = ["build_parser", "main"]


def _spawn(text: str) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4 or not all(map(math.isfinite, values)):
        raise argparse.ArgumentTypeError(f"expected four finite numbers X,Y,THETA,V, got {text!r}")
    x, y, theta, v = values
    return x, y, theta, v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m uas_sim", description="One simulated lawn-swipt UAS (MAVLink over UDP)."
    )
    p.add_argument("--scenario", default=None, metavar="FILE", help="scenario YAML (default: the paper scenario)")
    p.add_argument("--id", type=int, required=True, help="UAS id in the scenario = MAVLink system id")
    p.add_argument("--gcs", type=host_port, required=True, metavar="HOST:PORT", help="the ground station's UDP address")
    p.add_argument(
        "--bind",
        type=host_port,
        default=("127.0.0.1", 0),
        metavar="HOST:PORT",
        help="local address to bind (port 0: ephemeral; default 127.0.0.1:0)",
    )
    p.add_argument(
        "--out",
        action="append",
        default=[],
        metavar="udpout:HOST:PORT",
        help="also stream this vehicle's telemetry to HOST:PORT, common-dialect messages only (repeatable)",
    )
    p.add_argument(
        "--out-lawn",
        action="append",
        default=[],
        metavar="udpout:HOST:PORT",
        help="as --out, with the project's LAWN_* messages too (repeatable)",
    )
    p.add_argument("--seed", type=int, default=None, help="run seed (default: the scenario's)")
    p.add_argument("--run-dir", type=Path, default=None, help="write uas<ID>.mcap here")
    p.add_argument("--idle-exit-s", type=float, default=60.0, help="exit after this long without the GCS")
    p.add_argument(
        "--spawn",
        type=_spawn,
        default=None,
        metavar="X,Y,THETA,V",
        help="entry state: position (m), heading (rad, CCW from east), speed (m/s); "
        "default: the start, heading at the destination, at cruise speed",
    )
    p.add_argument("--ready-file", type=Path, default=None, help="write the bound address here (JSON) once listening")
    p.add_argument(
        "--failsafe-s",
        type=float,
        default=1.0,
        metavar="S",
        help="enter hold after this long without a valid command (default 1 s)",
    )
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop (log finished) when the process that started this one ends (a launcher's children)",
    )
    p.add_argument(
        "--fence",
        choices=FENCE_TYPES,
        default="nfz",
        help="what the geofence keeps: the NFZs (nfz, default), the NFZs and the airspace edge (all), or nothing (off)",
    )
    p.add_argument(
        "--failsafe-action",
        choices=FAILSAFE_ACTIONS,
        default="hold",
        help="after --failsafe-s without the GCS: loiter clear of the zones (hold, default), land where clear "
        "(land), or return to the start and land there (rtl)",
    )
    p.add_argument(
        "--on-ground",
        action="store_true",
        help="start disarmed on the ground at the start (AUTO.LOITER, STANDBY) instead of armed in the air "
        "under the base station; arm and take off with MAVLink commands",
    )
    p.add_argument(
        "--operator-port",
        type=int,
        default=None,
        metavar="PORT",
        help="also listen on this UDP port (on the --bind host) for a tool that cannot sign: its unsigned "
        "commands, requests and setpoints are accepted there, never on the BS link (default: no operator link)",
    )
    add_signing_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one vehicle until SIGINT/SIGTERM or the GCS goes silent; exit 2 on user errors."""
    args = build_parser().parse_args(argv)
    parent_gone = parent_watch() if args.exit_with_parent else None
    try:
        scenario = load_run_scenario(args.scenario, args.seed)
        seed = scenario.seed
        if args.id not in {u.id for u in scenario.uas}:
            raise UasSimUserError(f"--id {args.id}: no such UAS in the scenario")
        outputs, lawn_outputs = [], set()
        for text in [*args.out, *args.out_lawn]:
            ep = parse_endpoint(text)
            if ep.mode != "udpout":  # a vehicle sends; the listening outputs are the launcher's
                raise UasSimUserError(
                    f"--out {text}: a vehicle sends to udpout:HOST:PORT (`lawn-swipt run --mavlink-out` "
                    "also serves udpin: and tcpin:)"
                )
            outputs.append((ep.host, ep.port))
        for text in args.out_lawn:
            ep = parse_endpoint(text)
            lawn_outputs.add((ep.host, ep.port))
        if not (math.isfinite(args.failsafe_s) and args.failsafe_s > 0):
            raise UasSimUserError(f"--failsafe-s must be > 0, got {args.failsafe_s}")
        signing, sign_gcs = None, False
        if args.signing != "off":
            source = load_signing_key(args.key_file)
            if source is None and args.signing == "required":
                # no key: nobody can command this vehicle (every frame that changes or asks for
                # anything needs a signature it would accept); it still streams, unsigned
                print(
                    "uas_sim: no signing key: commands, setpoints, requests and the side channel will be refused "
                    "(--signing off serves an unsigned GCS)",
                    file=sys.stderr,
                )
            key = source.key if source is not None else generate_key()
            signing = signing_config(
                key, args.signing, link_id=1, dialect=load_dialect(), base_ticks=args.signing_base_ticks
            )
            sign_gcs = source is not None
        config = VehicleConfig(
            scenario,
            args.id,
            seed,
            args.gcs,
            args.bind,
            tuple(outputs),
            args.run_dir,
            args.idle_exit_s,
            args.spawn,
            signing,
            sign_gcs,
            args.failsafe_s,
            args.fence,
            frozenset(lawn_outputs),
            args.failsafe_action,
            args.on_ground,
        )
        if args.operator_port is not None and not 0 <= args.operator_port <= 65535:
            raise UasSimUserError(f"--operator-port must be 0..65535, got {args.operator_port}")
        transport = UdpTransport(bind=args.bind)
        operator = (
            OperatorLink((args.bind[0], args.operator_port), args.id, scenario.control.dt_s)
            if args.operator_port is not None
            else None
        )
        log = McapLog(args.run_dir, f"uas{args.id}", scenario=scenario) if args.run_dir is not None else None
    except (ProtocolUserError, UasSimUserError, LogUserError) as exc:
        print(f"uas_sim: error: {exc}", file=sys.stderr)
        return 2
    sim = VehicleSim(config, transport, log, operator=operator)
    if parent_gone is not None:
        sim.parent_gone = parent_gone

    def _stop() -> None:
        sim.stop_requested = True

    install_stop_handlers(_stop)
    if args.ready_file is not None:
        write_ready_file(
            args.ready_file,
            transport.local_address,
            **({"operator_port": operator.local_address[1]} if operator is not None else {}),
        )
    status = "ok"
    try:
        return sim.run()
    except BaseException:
        status = "error"
        raise
    finally:
        if log is not None:
            sim.write_final_state()
            log.write_record(sim.counters_record(), int(round(sim.t_s * 1e9)))
            log.close(status)
        transport.close()
        if operator is not None:
            operator.close()
