"""Launch a SITL run on this machine: one GCS process and one process per UAS, real UDP.

Used by ``lawn-swipt run`` (and by tests): writes the resolved scenario into the run
directory, starts ``python -m gcs_bs`` on an ephemeral port, starts ``python -m uas_sim``
for every UAS pointed at it (a few at a time, :func:`starting_at_once`), follows the GCS's
progress and, when the GCS ends (it has told the vehicles, which land and end by
themselves), stops what is left cleanly (SIGTERM, so every MCAP file is finished). It never
leaves a process behind, also on Ctrl-C or an exception: :meth:`SitlRun.stop` stops the GCS
first (so it lands the vehicles), then the vehicles; and every child is started with
``--exit-with-parent``, so one whose launcher was killed outright (SIGKILL) ends by itself. The callers (``lawn-swipt run``, ``fleet``, the
kit) turn SIGTERM and SIGHUP into the same clean stop as Ctrl-C (:mod:`lawn_swipt.signals`).

Every address is configurable (:class:`RunOptions`): where the GCS binds, the host the
vehicles send to, where the vehicles bind, a per-vehicle GCS address (a router such as
MAVProxy in between), and a command prefix per role (``ip netns exec NS``, ``ssh HOST``...)
so the GCS and the vehicles can run in other network namespaces or on other machines.
Each process writes a ready file with the address it bound; the run directory must be
visible to every process (one machine, or a shared file system).

Telemetry outputs (``RunOptions.mavlink_out``, repeatable): a ``udpout:`` (or ``udp:``) endpoint
is handed to every vehicle, which sends there itself; ``udpin:`` and ``tcpin:`` endpoints are
served by one :class:`~lawn_swipt.mavlink_router.MavlinkRouter` in this process that every
vehicle streams to (so one port carries the whole fleet, as MAVProxy's ``--out`` does).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from lawn_swipt.errors import LaunchError
from lawn_swipt.mavlink_router import MavlinkRouter, parse_out_endpoint
from protocol.process import child_env
from protocol.scenario import Scenario
from protocol.scenario_load import dump_scenario

__all__ = ["LaunchError", "RunOptions", "SitlRun", "starting_at_once"]


@dataclass(frozen=True)
class RunOptions:
    """Options of a launched run (see ``lawn-swipt run --help``)."""

    seed: int | None = None
    lockstep: bool = True
    #: lockstep no faster than this many times real time (None: as fast as possible)
    speedup: float | None = None
    duration_s: float | None = None
    scheme: str = "exact"
    controller: str = "mpc"
    mavlink_out: tuple[str, ...] = ()
    #: what the ``mavlink_out`` endpoints get: ``common`` (the common dialect's messages only, so
    #: every tool decodes every frame) or ``lawn`` (the LAWN_* messages too)
    mavlink_out_dialect: str = "common"
    #: further telemetry outputs that always get the LAWN_* messages (the kit's own tap)
    mavlink_tap: tuple[str, ...] = ()
    gcs_bind: str = "127.0.0.1:0"
    vehicle_bind_host: str = "127.0.0.1"
    start_timeout_s: float = 60.0
    #: host the vehicles send to (default: the GCS's bound host; a wildcard bind means loopback)
    gcs_advertise_host: str | None = None
    #: per-UAS ``(id, "HOST:PORT")`` the vehicle sends its GCS traffic to instead (a router)
    vehicle_gcs: tuple[tuple[int, str], ...] = ()
    #: argv prefixes: run the GCS / the vehicles through e.g. ``("ip", "netns", "exec", "ns1")``
    gcs_command_prefix: tuple[str, ...] = ()
    vehicle_command_prefix: tuple[str, ...] = ()
    #: a vehicle exits after this long without its GCS (None: the vehicle's default, 60 s)
    vehicle_idle_exit_s: float | None = None
    #: MAVLink 2 signing of the GCS-vehicle links; with no ``key_file`` (and no LAWN_SWIPT_KEY /
    #: LAWN_SWIPT_KEY_FILE in the environment) a per-run key is made in ``<run>/signing.key`` (0600)
    signing: str = "required"
    key_file: str | None = None
    #: the vehicles' geofence (``nfz``, ``all``, ``off``) and GCS-failsafe action (``hold``, ``land``, ``rtl``)
    fence: str = "nfz"
    failsafe_action: str = "hold"
    #: the first vehicle's operator port (UDP, on the vehicles' bind host): the scenario's i-th UAS
    #: listens on ``operator_port + i`` for tools that cannot sign (None: no operator link)
    operator_port: int | None = None
    #: tests only: the GCS's ``--inject-solver-failure EVERY_N`` (0: none)
    inject_solver_failure_every: int = 0
    #: tests only: the GCS's ``--inject-slot-stall SLOT:SECONDS`` (None: none)
    inject_slot_stall: tuple[int, float] | None = None


#: how long :meth:`SitlRun.stop` lets the vehicles end by themselves after their GCS ended the run
VEHICLE_END_GRACE_S = 3.0
_WILDCARD_TO_LOOPBACK = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}


def starting_at_once() -> int:
    """How many vehicle processes the launcher lets start at once: two per core (one imports while
    the other waits on the disk), at least 4."""
    return max(4, 2 * (os.cpu_count() or 1))


def _join_host_port(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _wait_file(path: Path, proc: subprocess.Popen, timeout_s: float, what: str) -> dict:
    """The ready file ``<run>/<name>.ready`` of ``proc``, once written; the process's stderr
    (``<run>/<name>.stderr``, see ``SitlRun._spawn``) is quoted if it ends first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return json.loads(path.read_text())
        if proc.poll() is not None:
            err = path.with_suffix(".stderr")
            raise LaunchError(f"{what} exited with status {proc.returncode} before listening: {_tail(err)} (see {err})")
        time.sleep(0.02)
    raise LaunchError(f"{what} did not start listening within {timeout_s:g} s")


def _tail(stderr_path: Path) -> str:
    if stderr_path.exists():
        return " | ".join(stderr_path.read_text().strip().splitlines()[-3:])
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
    #: where each vehicle process is bound (from its ready file)
    vehicle_addresses: dict[int, tuple[str, int]] = field(default_factory=dict)
    #: where each vehicle's operator port is bound (``RunOptions.operator_port``; from its ready file)
    operator_addresses: dict[int, tuple[str, int]] = field(default_factory=dict)
    #: how many times each vehicle was restarted (earlier logs are kept under ``restarts/``)
    restarts: dict[int, int] = field(default_factory=dict)
    gcs_restarts: int = 0
    _gcs_argv: list[str] = field(default_factory=list, repr=False)
    _gcs_bound: str = ""
    #: the ``udpin:`` / ``tcpin:`` outputs' listener (None when there are none)
    router: MavlinkRouter | None = None

    def _start_router(self) -> None:
        """Listen on the ``udpin:`` / ``tcpin:`` outputs (before any vehicle starts streaming)."""
        listening = [ep for ep in map(parse_out_endpoint, self.options.mavlink_out) if ep.mode != "udpout"]
        if listening and self.router is None:
            self.router = MavlinkRouter(listening, self.options.vehicle_bind_host)
            self.router.start()

    def _vehicle_outputs(self) -> list[str]:
        """The vehicles' own ``udpout:`` outputs: the ``udpout:`` endpoints and the router's tap."""
        outs = [str(ep) for ep in map(parse_out_endpoint, self.options.mavlink_out) if ep.mode == "udpout"]
        return outs + ([self.router.tap_endpoint] if self.router is not None else [])

    def _signing_args(self) -> list[str]:
        """``--signing`` / ``--key-file`` for a child (making the per-run key once), and in lockstep
        a signing counter from now (deterministic frames; later than every earlier process's)."""
        from protocol.keys import KEY_ENV, KEY_FILE_ENV, generate_key, write_key_file

        o = self.options
        args = ["--signing", o.signing]
        if o.signing == "off":
            return args
        key_file = o.key_file
        if key_file is None and not (os.environ.get(KEY_ENV) or os.environ.get(KEY_FILE_ENV)):
            path = self.run_dir / "signing.key"
            if not path.exists():
                write_key_file(path, generate_key())
            key_file = str(path)
        if key_file is not None:
            args += ["--key-file", str(key_file)]
        if o.lockstep:
            from protocol.mavlink.signing import wall_clock_ticks

            args += ["--signing-base-ticks", str(wall_clock_ticks())]
        return args

    def _spawn(self, args: Sequence[str], name: str) -> subprocess.Popen:
        err_path = self.run_dir / f"{name}.stderr"
        prefix = self.options.gcs_command_prefix if name == "gcs" else self.options.vehicle_command_prefix
        with (
            open(self.run_dir / f"{name}.stdout", "w") as out,
            open(err_path, "w") as err,
        ):  # the child keeps its copies
            proc = subprocess.Popen(
                [*prefix, sys.executable, *args, "--exit-with-parent"],
                stdout=out if name != "gcs" else subprocess.PIPE,
                stderr=err,
                stdin=subprocess.DEVNULL,
                text=True,
                env=child_env(),
            )
        return proc

    def start(self) -> None:
        """Write the scenario and start every process; returns once all are listening."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._start_router()  # a port already taken: refused before any process starts
        scenario_path = self.run_dir / "scenario.yaml"
        scenario_path.write_text(dump_scenario(self.scenario), "utf-8")
        o = self.options
        common = ["--scenario", str(scenario_path), "--run-dir", str(self.run_dir)]
        if o.seed is not None:
            common += ["--seed", str(o.seed)]
        gcs_args = [
            "-m",
            "gcs_bs",
            *common,
            "--bind",
            o.gcs_bind,
            "--ready-file",
            str(self.run_dir / "gcs.ready"),
            "--scheme",
            o.scheme,
            "--controller",
            o.controller,
            "--progress",
            "--lockstep" if o.lockstep else "--realtime",
        ]
        if o.duration_s is not None:
            gcs_args += ["--duration", str(o.duration_s)]
        if o.speedup is not None:
            gcs_args += ["--speedup", repr(float(o.speedup))]
        if o.inject_solver_failure_every:
            gcs_args += ["--inject-solver-failure", str(o.inject_solver_failure_every)]
        if o.inject_slot_stall is not None:
            gcs_args += ["--inject-slot-stall", f"{o.inject_slot_stall[0]}:{o.inject_slot_stall[1]!r}"]
        if o.start_timeout_s != 60.0:  # the vehicles' start timeout is the GCS's wait for them too
            gcs_args += ["--start-timeout", str(o.start_timeout_s)]
        self._gcs_argv = gcs_args
        _compile_beam_solver()  # here, not inside the GCS's start timeout (first run: ~20 s of CPU)
        self.gcs = self._spawn(gcs_args + self._signing_args(), "gcs")
        if not self.spawns:  # every vehicle enters on its reference's first state, as in ``track``
            from gcs_bs.planner import plan_references

            self.spawns = {
                k: tuple(float(v) for v in ref.state[0]) for k, ref in plan_references(self.scenario).items()
            }
        ready = _wait_file(self.run_dir / "gcs.ready", self.gcs, o.start_timeout_s, "the GCS")
        host = o.gcs_advertise_host or _WILDCARD_TO_LOOPBACK.get(ready["host"], ready["host"])
        self.gcs_address = (host, int(ready["port"]))
        self._gcs_bound = _join_host_port(ready["host"], int(ready["port"]))
        self._start_vehicles()

    def start_fleet(self, gcs_address: tuple[str, int]) -> None:
        """Start only the vehicles, pointed at a GCS that runs elsewhere (another host); returns
        once all are listening. ``stop`` and ``wait_fleet`` end them."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._start_router()  # a port already taken: refused before any process starts
        (self.run_dir / "scenario.yaml").write_text(dump_scenario(self.scenario), "utf-8")
        if not self.spawns:
            from gcs_bs.planner import plan_references

            self.spawns = {
                k: tuple(float(v) for v in ref.state[0]) for k, ref in plan_references(self.scenario).items()
            }
        self.gcs_address = gcs_address
        self._start_vehicles()

    def _start_vehicles(self) -> None:
        """Start every vehicle, at most :func:`starting_at_once` of them starting (importing) at a
        time: 50 interpreters started together on 2 cores each take the whole fleet's start-up time
        to listen (and the start timeout applies to each one); a few at a time listen in turn."""
        limit, starting = starting_at_once(), list[int]()
        for uas in self.scenario.uas:
            if len(starting) >= limit:
                self._await_vehicle(starting.pop(0))
            self.start_vehicle(uas.id, wait=False)
            starting.append(uas.id)
        for uas_id in starting:
            self._await_vehicle(uas_id)

    def wait_fleet(self) -> dict[int, int]:
        """Wait until every vehicle process has ended (its GCS silent for the idle time, or a
        signal); returns each one's exit status."""
        return {k: proc.wait() for k, proc in self.vehicles.items()}

    def _await_vehicle(self, uas_id: int) -> tuple[str, int]:
        ready = _wait_file(
            self.run_dir / f"uas{uas_id}.ready",
            self.vehicles[uas_id],
            self.options.start_timeout_s,
            f"the vehicle of UAS {uas_id}",
        )
        self.vehicle_addresses[uas_id] = (ready["host"], int(ready["port"]))
        if "operator_port" in ready:
            self.operator_addresses[uas_id] = (ready["host"], int(ready["operator_port"]))
        return self.vehicle_addresses[uas_id]

    def start_vehicle(self, uas_id: int, wait: bool = True) -> subprocess.Popen:
        """Start (or restart) the process of one UAS; with ``wait``, return once it listens."""
        assert self.gcs_address is not None
        o = self.options
        gcs = dict(o.vehicle_gcs).get(uas_id, _join_host_port(*self.gcs_address))
        ready = self.run_dir / f"uas{uas_id}.ready"
        ready.unlink(missing_ok=True)
        args = [
            "-m",
            "uas_sim",
            "--scenario",
            str(self.run_dir / "scenario.yaml"),
            "--id",
            str(uas_id),
            "--gcs",
            gcs,
            "--bind",
            f"{_join_host_port(o.vehicle_bind_host, 0)}",
            "--run-dir",
            str(self.run_dir),
            "--ready-file",
            str(ready),
        ]
        if o.seed is not None:
            args += ["--seed", str(o.seed)]
        if uas_id in self.spawns:
            args += ["--spawn", ",".join(repr(v) for v in self.spawns[uas_id])]
        for endpoint in self._vehicle_outputs():
            args += ["--out-lawn" if o.mavlink_out_dialect == "lawn" else "--out", endpoint]
        for endpoint in o.mavlink_tap:
            args += ["--out-lawn", endpoint]
        if o.vehicle_idle_exit_s is not None:
            args += ["--idle-exit-s", str(o.vehicle_idle_exit_s)]
        args += ["--fence", o.fence, "--failsafe-action", o.failsafe_action]
        if o.operator_port is not None:
            index = [u.id for u in self.scenario.uas].index(uas_id)
            args += ["--operator-port", str(o.operator_port + index if o.operator_port else 0)]
        proc = self._spawn(args + self._signing_args(), f"uas{uas_id}")
        self.vehicles[uas_id] = proc
        if wait:
            self._await_vehicle(uas_id)
        return proc

    def kill_vehicle(self, uas_id: int, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one vehicle process and wait for it."""
        proc = self.vehicles[uas_id]
        proc.send_signal(sig)
        proc.wait(timeout=10)

    def restart_vehicle(self, uas_id: int, sig: int = signal.SIGTERM) -> subprocess.Popen:
        """Stop one vehicle (``sig``; SIGTERM finishes its log), keep its log under
        ``restarts/uas<id>-<n>.*`` and start a fresh process for it (it re-enters at its spawn)."""
        proc = self.vehicles[uas_id]
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        n = self.restarts.get(uas_id, 0) + 1
        self.restarts[uas_id] = n
        keep = self.run_dir / "restarts"
        keep.mkdir(exist_ok=True)
        for old in self.run_dir.glob(f"uas{uas_id}.*"):
            if old.name.endswith((".mcap", ".mcap.partial", ".stderr", ".stdout")):
                old.rename(keep / f"uas{uas_id}-{n}{old.name[len(f'uas{uas_id}') :]}")
        return self.start_vehicle(uas_id)

    def restart_gcs(self, sig: int = signal.SIGKILL, pause_s: float = 0.0) -> subprocess.Popen:
        """Stop the GCS (``sig``), keep its log under ``restarts/gcs-<n>.*``, wait ``pause_s`` and
        start a new GCS on the same address; it resumes the vehicles (which hold meanwhile).
        Only a GCS that crashes (SIGKILL) leaves its vehicles flying: a SIGTERMed GCS ends the
        run, and its vehicles land and end."""
        assert self.gcs is not None and self._gcs_argv
        if self.gcs.poll() is None:
            self.gcs.send_signal(sig)
            self.gcs.wait(timeout=10)
        if self.gcs.stdout is not None:
            self.gcs.stdout.close()
        self.gcs_restarts += 1
        keep = self.run_dir / "restarts"
        keep.mkdir(exist_ok=True)
        for old in self.run_dir.glob("gcs.*"):
            if old.name.endswith((".mcap", ".mcap.partial", ".stderr", ".stdout")):
                old.rename(keep / f"gcs-{self.gcs_restarts}{old.name[len('gcs') :]}")
        (self.run_dir / "gcs.ready").unlink(missing_ok=True)
        time.sleep(pause_s)
        argv = list(self._gcs_argv)
        argv[argv.index("--bind") + 1] = self._gcs_bound
        self.gcs = self._spawn(argv + self._signing_args(), "gcs")
        _wait_file(self.run_dir / "gcs.ready", self.gcs, self.options.start_timeout_s, "the restarted GCS")
        return self.gcs

    def wait(self, progress: Callable[[int, int], None] | None = None, timeout_s: float | None = None) -> int:
        """Follow the GCS until it exits; returns its exit status.

        With ``timeout_s``, a GCS still running then is killed (a silent, wedged GCS too: the
        deadline does not depend on its output) and :class:`LaunchError` is raised.
        """
        assert self.gcs is not None and self.gcs.stdout is not None
        gcs, lines = self.gcs, self.gcs.stdout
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
            for line in lines:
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
        """Stop every process: SIGTERM (each finishes its log), SIGKILL what is still there after ``timeout_s``.

        The GCS first, for up to half of ``timeout_s``: it ends the run at the vehicles, which
        land and end by themselves (after a GCS that ended cleanly they get
        :data:`VEHICLE_END_GRACE_S` for that: a SIGTERM that reaches a vehicle in its interpreter's
        last moments, when Python has put the default handlers back, would kill it with -15);
        then the vehicles still running."""
        procs = [p for p in [self.gcs, *self.vehicles.values()] if p is not None]
        deadline = time.monotonic() + timeout_s
        if self.gcs is not None and self.gcs.poll() is None:
            self.gcs.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.gcs.wait(timeout=timeout_s / 2)
        if self.gcs is not None and self.gcs.poll() == 0:
            grace_end = min(deadline, time.monotonic() + VEHICLE_END_GRACE_S)
            for proc in self.vehicles.values():
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=max(0.0, grace_end - time.monotonic()))
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for proc in procs:
            if proc.stdout is not None:
                proc.stdout.close()
        if self.router is not None:
            self.router.close()
            self.router = None

    def __enter__(self) -> SitlRun:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _compile_beam_solver() -> None:
    """Compile the dual beam solver's numba kernels (or load them from numba's cache) in the
    launcher, before the GCS starts: a fresh installation compiles them once (~20 s of CPU, more
    on a loaded host), which inside the GCS would count against its start timeout; with the cache
    written the GCS loads them in well under a second."""
    from gcs_bs.beamforming.dual import warm_up

    warm_up()
