"""What every lawn-swipt process does the same way at start: address arguments, the
scenario with a seed override, the ready file that tells a launcher where it listens, the
signals that stop it, and the check that its launcher is still there."""

from __future__ import annotations

import argparse
import json
import os
import signal
from collections.abc import Callable
from pathlib import Path
from types import FrameType

from protocol.scenario import Scenario
from protocol.scenario_load import load_scenario, with_overrides

__all__ = [
    "STOP_SIGNALS",
    "THREAD_ENV",
    "child_env",
    "host_port",
    "install_stop_handlers",
    "load_run_scenario",
    "parent_watch",
    "write_ready_file",
]

#: One BLAS/OpenMP thread per process. Every process here solves small dense problems (the
#: beamforming duals, the MPC, the vehicle's fence): OpenBLAS's worker threads only spin, doubling
#: a K=16 dual solve's CPU time (8-9 ms vs 4.2-4.7 ms), and the GCS, its controller worker and
#: every vehicle share the same cores. One thread also fixes BLAS's summation order.
THREAD_ENV: dict[str, str] = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a child process: :data:`THREAD_ENV` unless the user set those variables, then ``extra``."""
    return {**THREAD_ENV, **os.environ, **(extra or {})}


#: The signals that end a process cleanly (its log finished): Ctrl-C, kill, and a closed terminal.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def host_port(text: str) -> tuple[str, int]:
    """An argparse type for ``HOST:PORT`` (port 0 asks for an ephemeral one)."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def load_run_scenario(path: str | Path | None, seed: int | None) -> Scenario:
    """The scenario of a run, with ``seed`` replacing the file's seed when given."""
    scenario = load_scenario(path)
    return scenario if seed is None else with_overrides(scenario, {"seed": seed})


def write_ready_file(path: Path, address: tuple[str, int], **extra: int) -> None:
    """Atomically write ``{"host": ..., "port": ..., **extra}`` once the process listens."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"host": address[0], "port": address[1], **extra}))
    tmp.replace(path)


def install_stop_handlers(stop: Callable[[], None]) -> None:
    """Call ``stop`` on SIGINT, SIGTERM and SIGHUP (a process loop then ends at its next check)."""

    def _handler(signum: int, frame: FrameType | None) -> None:
        stop()

    for sig in STOP_SIGNALS:
        signal.signal(sig, _handler)


def parent_watch() -> Callable[[], bool]:
    """A check that is True once this process's parent (its launcher) has ended.

    The parent is the one at the time of the call; when it ends the process is re-parented
    (to init or a subreaper), so ``getppid`` changes. A launcher that is SIGKILLed then leaves
    no orphan: its children see this and stop cleanly. (Unlike ``PR_SET_PDEATHSIG`` this works
    on every POSIX system and does not fire when only the spawning *thread* ends.)
    """
    parent = os.getppid()
    return lambda: os.getppid() != parent
