"""Launch a SITL run on this machine: one GCS process and one process per UAS, real UDP.

Used by ``lawn-swipt run`` (and by tests): writes the resolved scenario into the run
directory, starts ``python -m gcs_bs`` on an ephemeral port, starts ``python -m uas_sim``
for every UAS pointed at it, follows the GCS's progress, stops the vehicles cleanly
(SIGTERM, so every MCAP file is finished) when the GCS ends, and never leaves a process
behind, also on Ctrl-C or an exception.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from gcs_bs.errors import GcsError
from protocol.scenario import Scenario
from protocol.scenario_load import dump_scenario

__all__ = ["LaunchError", "RunOptions", "SitlRun"]


class LaunchError(GcsError):
    """A process of the run could not be started or failed."""


@dataclass(frozen=True)
class RunOptions:
    """Options of a launched run (see ``lawn-swipt run --help``)."""

    seed: int | None = None
    lockstep: bool = True
    duration_s: float | None = None
    scheme: str = "exact"
    controller: str = "mpc"
    mavlink_out: tuple[str, ...] = ()
    gcs_bind: str = "127.0.0.1:0"
    vehicle_bind_host: str = "127.0.0.1"
    start_timeout_s: float = 60.0


def _wait_file(path: Path, proc: subprocess.Popen, timeout_s: float, what: str) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        if proc.poll() is not None:
            raise LaunchError(f"{what} exited with status {proc.returncode} before listening: {_tail(proc)}")
        time.sleep(0.02)
    raise LaunchError(f"{what} did not start listening within {timeout_s:g} s")


def _tail(proc: subprocess.Popen) -> str:
    err = getattr(proc, "_stderr_path", None)
    if err and Path(err).exists():
        return " | ".join(Path(err).read_text().strip().splitlines()[-3:])
    return ""


@dataclass
class SitlRun:
    """A running (or finished) SITL: the GCS process, vehicle processes and the run directory."""

    scenario: Scenario
    run_dir: Path
    options: RunOptions = field(default_factory=RunOptions)
    gcs: subprocess.Popen | None = None
    vehicles: dict[int, subprocess.Popen] = field(default_factory=dict)
    gcs_address: tuple[str, int] | None = None
    spawns: dict[int, tuple[float, ...]] = field(default_factory=dict)

    def _spawn(self, args: Sequence[str], name: str) -> subprocess.Popen:
        err_path = self.run_dir / f"{name}.stderr"
        with open(self.run_dir / f"{name}.stdout", "w") as out, open(err_path, "w") as err:  # the child keeps its copies
            proc = subprocess.Popen([sys.executable, *args], stdout=out if name != "gcs" else subprocess.PIPE,
                                    stderr=err, stdin=subprocess.DEVNULL, text=True)
        proc._stderr_path = str(err_path)  # type: ignore[attr-defined]
        return proc

    def start(self) -> None:
        """Write the scenario and start every process; returns once all are listening."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        scenario_path = self.run_dir / "scenario.yaml"
        scenario_path.write_text(dump_scenario(self.scenario), "utf-8")
        o = self.options
        common = ["--scenario", str(scenario_path), "--run-dir", str(self.run_dir)]
        if o.seed is not None:
            common += ["--seed", str(o.seed)]
        gcs_args = ["-m", "gcs_bs", *common, "--bind", o.gcs_bind, "--ready-file", str(self.run_dir / "gcs.ready"),
                    "--scheme", o.scheme, "--controller", o.controller, "--progress",
                    "--lockstep" if o.lockstep else "--realtime"]
        if o.duration_s is not None:
            gcs_args += ["--duration", str(o.duration_s)]
        self.gcs = self._spawn(gcs_args, "gcs")
        if not self.spawns:  # every vehicle enters on its reference's first state, as in ``track``
            from gcs_bs.planner import plan_references

            self.spawns = {k: tuple(float(v) for v in ref.state[0]) for k, ref in plan_references(self.scenario).items()}
        ready = _wait_file(self.run_dir / "gcs.ready", self.gcs, o.start_timeout_s, "the GCS")
        self.gcs_address = (ready["host"], int(ready["port"]))
        for uas in self.scenario.uas:
            self.start_vehicle(uas.id)

    def start_vehicle(self, uas_id: int) -> subprocess.Popen:
        """Start (or restart) the process of one UAS."""
        assert self.gcs_address is not None
        o = self.options
        args = ["-m", "uas_sim", "--scenario", str(self.run_dir / "scenario.yaml"), "--id", str(uas_id),
                "--gcs", f"{self.gcs_address[0]}:{self.gcs_address[1]}", "--bind", f"{o.vehicle_bind_host}:0",
                "--run-dir", str(self.run_dir)]
        if o.seed is not None:
            args += ["--seed", str(o.seed)]
        if uas_id in self.spawns:
            args += ["--spawn", ",".join(repr(v) for v in self.spawns[uas_id])]
        for endpoint in o.mavlink_out:
            args += ["--out", endpoint]
        proc = self._spawn(args, f"uas{uas_id}")
        self.vehicles[uas_id] = proc
        return proc

    def kill_vehicle(self, uas_id: int, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one vehicle process and wait for it."""
        proc = self.vehicles[uas_id]
        proc.send_signal(sig)
        proc.wait(timeout=10)

    def wait(self, progress: Callable[[int, int], None] | None = None, timeout_s: float | None = None) -> int:
        """Follow the GCS until it exits; returns its exit status.

        With ``timeout_s``, a GCS still running then is killed (a silent, wedged GCS too: the
        deadline does not depend on its output) and :class:`LaunchError` is raised.
        """
        assert self.gcs is not None and self.gcs.stdout is not None
        gcs = self.gcs
        expired = threading.Event()

        def _expire() -> None:
            expired.set()
            if gcs.poll() is None:
                gcs.kill()

        timer = threading.Timer(timeout_s, _expire) if timeout_s is not None else None
        if timer is not None:
            timer.daemon = True
            timer.start()
        try:
            for line in gcs.stdout:
                if expired.is_set():
                    break
                parts = line.split()
                if progress is not None and len(parts) == 3 and parts[0] == "progress":
                    progress(int(parts[1]), int(parts[2]))
            status = gcs.wait()
        finally:
            if timer is not None:
                timer.cancel()
        if expired.is_set():
            raise LaunchError(f"the run did not finish within {timeout_s:g} s")
        return status

    def stop(self, timeout_s: float = 15.0) -> None:
        """Stop every process: SIGTERM (each finishes its log), SIGKILL what is still there after ``timeout_s``."""
        procs = [p for p in [self.gcs, *self.vehicles.values()] if p is not None]
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for proc in procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for proc in procs:
            if proc.stdout is not None:
                proc.stdout.close()

    def __enter__(self) -> "SitlRun":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
