#!/usr/bin/env python3
"""Route the base station to its vehicles through MAVProxy: one MAVProxy per vehicle.

    python examples/mavproxy_router.py --vehicles 2 --duration 5 --run-dir runs/mavproxy

Topology (every port reserved in advance, so MAVProxy can be started before the run)::

    vehicle k --udp--> MAVProxy k (--master udpin:127.0.0.1:Pk) --udp--> GCS (udpin:127.0.0.1:P0)
    vehicle k <------- MAVProxy k <------------------------------------- GCS replies to MAVProxy k

The vehicles' ``--gcs`` is their MAVProxy (``launch_sitl(vehicle_gcs=...)``), and the GCS is
bound to a fixed port that every MAVProxy forwards to (``--out``). MAVProxy speaks for one
vehicle per instance: its master link replies to the last address that sent to it, so one
instance cannot serve several vehicles on one UDP port. MAVProxy does not know the
project's LAWN_* messages; it forwards them as the unknown-id frames they are to it, signed
frames unchanged. It runs headless (``--daemon --non-interactive``, no modules).

Prints a JSON report (the run summary per vehicle and each MAVProxy's exit status) and
exits 0 when every command the GCS sent reached its vehicle through MAVProxy.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
from contextlib import ExitStack
from pathlib import Path
from typing import Any


def mavproxy_command() -> list[str]:
    """How to start MAVProxy here (its console script, or the module)."""
    script = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    return [script] if Path(script).exists() else [sys.executable, "-m", "MAVProxy.mavproxy"]


def start_mavproxy(master_port: int, gcs_port: int, state_dir: Path) -> subprocess.Popen:
    """One headless MAVProxy: master = where a vehicle sends, out = the GCS."""
    state_dir.mkdir(parents=True, exist_ok=True)
    argv = [
        *mavproxy_command(),
        f"--master=udpin:127.0.0.1:{master_port}",
        f"--out=udpout:127.0.0.1:{gcs_port}",
        "--daemon",
        "--non-interactive",
        "--default-modules=",
        f"--state-basedir={state_dir}",
        "--mav20",
    ]
    with open(state_dir / "mavproxy.log", "w") as log:
        return subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )


def stop_mavproxy(proc: subprocess.Popen) -> int:
    """SIGTERM, then SIGKILL after 10 s; returns the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def run(vehicles: int, duration_s: float, seed: int | None, run_dir: Path) -> dict[str, Any]:
    """Fly one lockstep run with a MAVProxy between the GCS and each vehicle."""
    from lawn_swipt.kit import launch_sitl
    from lawn_swipt.ports import reserve_udp_port

    with ExitStack() as stack:
        gcs_port = stack.enter_context(reserve_udp_port())
        ports = {k: stack.enter_context(reserve_udp_port()) for k in range(1, vehicles + 1)}
        proxies = {k: start_mavproxy(p.port, gcs_port.port, run_dir / f"mavproxy{k}") for k, p in ports.items()}
        try:
            with launch_sitl(
                vehicles=vehicles,
                seed=seed,
                duration_s=duration_s,
                run_dir=run_dir / "sitl",
                gcs_bind=f"127.0.0.1:{gcs_port.port}",
                vehicle_gcs={k: f"127.0.0.1:{p.port}" for k, p in ports.items()},
            ) as sitl:
                status = sitl.wait_for_end(timeout_s=120 + 10 * duration_s)
                alive = {k: p.poll() is None for k, p in proxies.items()}
        finally:
            codes = {k: stop_mavproxy(p) for k, p in proxies.items()}
    summary = sitl.summary()
    return {
        "gcs_status": status,
        "end_reason": summary.end_reason,
        "slots": summary.slots,
        "run_dir": str(sitl.run_dir),
        "mavproxy_alive_until_the_end": alive,
        "mavproxy_exit": codes,
        "uas": [
            {
                "id": u.uas_id,
                "commands_sent": u.commands_sent,
                "commands_received": u.commands_decoded + u.decode_failures,  # one FBL draw per command received
                "commands_decoded": u.commands_decoded,
                "rmse_m": u.rmse_m,
                "lost": u.lost,
            }
            for u in summary.uas
        ],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int, default=2, help="fly the scenario's first N UAS")
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--run-dir", type=Path, default=None, help="where the run and MAVProxy's state go")
    args = p.parse_args(argv)
    run_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="lawn-mavproxy-"))
    report = run(args.vehicles, args.duration, args.seed, run_dir)
    json.dump(report, sys.stdout, indent=2)
    print()
    ok = report["gcs_status"] == 0 and all(
        not u["lost"] and u["commands_sent"] > 0 and u["commands_received"] == u["commands_sent"] for u in report["uas"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
