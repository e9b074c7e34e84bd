"""Launch a SITL run from Python: ``with launch_sitl(...) as sitl:`` for integration tests.

    from lawn_swipt.kit import launch_sitl

    with launch_sitl(seed=3, duration_s=20, mavlink_out=["udpout:127.0.0.1:14550"]) as sitl:
        sitl.wait_for_slot(50)          # every vehicle has flown slot 50
        sitl.restart_vehicle(2)
        sitl.wait_for_arrival(1)
    summary = sitl.summary()            # the logs are finished once the block is left

The handle taps the vehicles' telemetry itself (one extra ``--mavlink-out`` to a socket of
this process, parsed with the project's dialect) to know each vehicle's last slot and
position; with ``monitor=False`` (vehicles that cannot reach this process) it falls back
to the GCS's progress lines. Leaving the block stops every process (SIGTERM, so every MCAP
file is finished; SIGKILL after ``stop_timeout_s``), also when the body raised. Within the
block (entered in the main thread) SIGTERM and SIGHUP raise
:class:`lawn_swipt.signals.Terminated` (a KeyboardInterrupt) as Ctrl-C does, so a test
process that is killed still stops its SITL; the processes end by themselves too when this
one dies outright (``--exit-with-parent``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lawn_swipt.launch import LaunchError, RunOptions, SitlRun
from lawn_swipt.signals import stop_on_signals
from protocol.mavlink.messages import GCS_SYSTEM_ID
from protocol.mavlink.transport import Address
from protocol.scenario import Scenario
from uas_sim.failsafe import FAILSAFE_ACTIONS
from uas_sim.geofence import FENCE_TYPES

if TYPE_CHECKING:
    from logs.summary import RunSummary

__all__ = [
    "GCS_SYSTEM_ID",
    "SitlEndpoints",
    "SitlHandle",
    "SitlTimeout",
    "VehicleView",
    "launch_sitl",
    "resolve_scenario",
]


class SitlTimeout(LaunchError):
    """A wait of the handle did not see what it waited for in time."""


@dataclass(frozen=True)
class SitlEndpoints:
    """Where the run's processes are: the GCS, each vehicle (by system id), the extra outputs."""

    gcs: Address
    vehicles: Mapping[int, Address]
    mavlink_out: tuple[str, ...]


@dataclass(frozen=True)
class VehicleView:
    """The last telemetry the handle saw from one vehicle (paper plane: x east, y north)."""

    uas_id: int
    slot: int
    x_m: float
    y_m: float
    wall_s: float


class _Monitor:
    """A UDP socket the vehicles also stream to; records each one's last slot and position."""

    def __init__(self, host: str, ids: Sequence[int]) -> None:
        from protocol.mavlink import MavCodec

        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, 0))
        self.sock.settimeout(0.05)
        bound_host, bound_port = self.sock.getsockname()[:2]
        #: the ``--mavlink-out`` endpoint the vehicles stream to
        self.endpoint = (
            f"udpout:[{bound_host}]:{bound_port}" if ":" in bound_host else f"udpout:{bound_host}:{bound_port}"
        )
        self.codec = MavCodec(GCS_SYSTEM_ID, 191)
        self.cond = threading.Condition()
        self.views: dict[int, VehicleView] = {k: VehicleView(k, -1, math.nan, math.nan, -math.inf) for k in ids}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="sitl-monitor", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        from protocol.frames import ned_to_plane

        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            now = time.monotonic()
            with self.cond:
                for rx in self.codec.parse_datagram(data).received:
                    msg, k, kind = rx.message, rx.system_id, rx.name
                    view = self.views.get(k)
                    if view is None:
                        continue
                    if kind == "LAWN_LINK_REPORT":
                        view = dataclasses.replace(view, slot=max(view.slot, int(msg.slot)), wall_s=now)
                    elif kind == "LOCAL_POSITION_NED":
                        x, y, _ = ned_to_plane(float(msg.x), float(msg.y), float(msg.z))
                        view = dataclasses.replace(view, x_m=x, y_m=y, wall_s=now)
                    self.views[k] = view
                self.cond.notify_all()

    def forget_slots(self, uas_id: int) -> None:
        """A restarted vehicle counts its slots from 0 again."""
        with self.cond:
            self.views[uas_id] = dataclasses.replace(self.views[uas_id], slot=-1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


class SitlHandle:
    """A running SITL: endpoints, system ids, run directory, waits, vehicle kill/restart, stop."""

    def __init__(self, run: SitlRun, monitor: _Monitor | None, stop_timeout_s: float) -> None:
        self._run = run
        self._monitor = monitor
        self._stop_timeout_s = stop_timeout_s
        self._progress = (0, 0)
        self._progress_cond = threading.Condition()
        self._status: int | None = None
        self._error: BaseException | None = None
        self._stopped = False
        self._generation = 0  # which GCS process the follower thread follows (restart_gcs)
        self.pids: set[int] = set()  # every process this run started, for leak checks
        self._note_pids()
        self._waiter = self._start_follower()

    # ---------------------------------------------------------------- what is running
    @property
    def scenario(self) -> Scenario:
        return self._run.scenario

    @property
    def run_dir(self) -> Path:
        return self._run.run_dir

    @property
    def seed(self) -> int:
        """The seed in force (the option, else the scenario's)."""
        seed = self._run.options.seed
        return self._run.scenario.seed if seed is None else seed

    @property
    def system_ids(self) -> tuple[int, ...]:
        """MAVLink system id of each vehicle (= the scenario's UAS id), in scenario order."""
        return tuple(u.id for u in self._run.scenario.uas)

    @property
    def spawns(self) -> dict[int, tuple[float, ...]]:
        """Each vehicle's entry state (x, y, theta, v): its reference's first state."""
        return dict(self._run.spawns)

    @property
    def key_file(self) -> Path | None:
        """The signing key file of the run (None with signing off or a key from the environment)."""
        o = self._run.options
        if o.signing == "off":
            return None
        path = Path(o.key_file) if o.key_file is not None else self.run_dir / "signing.key"
        return path if path.exists() else None

    @property
    def gcs_system_id(self) -> int:
        return GCS_SYSTEM_ID

    @property
    def operator_addresses(self) -> dict[int, Address]:
        """Each vehicle's operator port (``launch_sitl(operator_port=...)``; empty without one)."""
        return dict(self._run.operator_addresses)

    @property
    def endpoints(self) -> SitlEndpoints:
        assert self._run.gcs_address is not None
        return SitlEndpoints(self._run.gcs_address, dict(self._run.vehicle_addresses), self.mavlink_out)

    @property
    def mavlink_out(self) -> tuple[str, ...]:
        """The user's extra telemetry outputs (the handle's own tap is apart, in ``mavlink_tap``)."""
        return self._run.options.mavlink_out

    @property
    def processes(self) -> dict[str, subprocess.Popen]:
        """The live process objects: ``gcs`` and ``uas<id>``."""
        out = {"gcs": self._run.gcs} if self._run.gcs is not None else {}
        out.update({f"uas{k}": p for k, p in self._run.vehicles.items()})
        return out

    def vehicle(self, uas_id: int) -> VehicleView:
        """The last slot and position seen from one vehicle (needs the monitor)."""
        if self._monitor is None:
            raise LaunchError("this run has no telemetry monitor (monitor=False)")
        with self._monitor.cond:
            return self._monitor.views[uas_id]

    @property
    def progress(self) -> tuple[int, int]:
        """The GCS's last ``(slots done, slots at most)`` (reported every 10 slots)."""
        with self._progress_cond:
            return self._progress

    @property
    def gcs_status(self) -> int | None:
        """The GCS's exit status once it has ended, else None."""
        return self._status

    # ---------------------------------------------------------------- waits
    def _start_follower(self) -> threading.Thread:
        thread = threading.Thread(
            target=self._follow_gcs, args=(self._generation, self._run.gcs), name="sitl-gcs", daemon=True
        )
        thread.start()
        return thread

    def _follow_gcs(self, generation: int, gcs: subprocess.Popen | None) -> None:
        def progress(n: int, total: int) -> None:
            with self._progress_cond:
                if generation == self._generation:
                    self._progress = (n, total)
                    self._progress_cond.notify_all()

        try:
            status = self._run.wait(progress)
        except (ValueError, OSError) as exc:  # stdout closed (stop, restart_gcs) while reading
            status = gcs.wait() if gcs is not None else -1
            self._error = exc
        with self._progress_cond:
            if generation != self._generation:
                return  # that GCS was replaced: its end is not the run's end
            self._status = status
            self._progress_cond.notify_all()
        if self._monitor is not None:
            with self._monitor.cond:
                self._monitor.cond.notify_all()

    def _wait(self, cond: threading.Condition, ready: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        with cond:
            while not ready():
                if self._status is not None:
                    cond.wait(0.2)  # the vehicles' last datagrams may still be on their way to the tap
                    if ready():
                        return
                    raise LaunchError(f"the GCS ended (status {self._status}) before {what}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SitlTimeout(f"{what}: not within {timeout_s:g} s")
                cond.wait(min(left, 0.1))

    def wait_for_slot(self, slot: int, uas_id: int | None = None, timeout_s: float = 60.0) -> None:
        """Block until ``uas_id`` (default: every live vehicle) has reported slot ``slot``.

        Without the monitor the GCS's progress is used (every 10 slots, so up to 9 late).
        """
        what = f"slot {slot} of {'every vehicle' if uas_id is None else f'UAS {uas_id}'}"
        if self._monitor is None:
            self._wait(self._progress_cond, lambda: self._progress[0] > slot, timeout_s, what)
            return
        ids = [uas_id] if uas_id is not None else None

        def ready() -> bool:
            keys = ids if ids is not None else [k for k, p in self._run.vehicles.items() if p.poll() is None]
            return bool(keys) and all(self._monitor.views[k].slot >= slot for k in keys)  # type: ignore[union-attr]

        self._wait(self._monitor.cond, ready, timeout_s, what)

    def wait_for_arrival(self, uas_id: int | None = None, timeout_s: float = 120.0) -> None:
        """Block until ``uas_id`` is within the arrival radius of its destination (by its
        telemetry); with None, until the GCS ends because every UAS arrived."""
        if uas_id is None:
            status = self.wait_for_end(timeout_s)
            summary = self._gcs_end_reason()
            if status != 0 or summary != "all arrived":
                raise LaunchError(f"the run ended without every UAS arriving: status {status}, {summary!r}")
            return
        if self._monitor is None:
            raise LaunchError("waiting for one UAS's arrival needs the telemetry monitor (monitor=False)")
        scenario = self._run.scenario
        uas = scenario.uas_by_id(uas_id)

        def ready() -> bool:
            v = self._monitor.views[uas_id]  # type: ignore[union-attr]
            return bool(scenario.has_arrived(uas, (v.x_m, v.y_m)))

        self._wait(self._monitor.cond, ready, timeout_s, f"arrival of UAS {uas_id}")

    def wait_for_end(self, timeout_s: float = 300.0) -> int:
        """Block until the GCS ends (arrival or duration); returns its exit status."""
        self._waiter.join(timeout_s)
        if self._waiter.is_alive():
            raise SitlTimeout(f"the run did not end within {timeout_s:g} s")
        assert self._status is not None
        return self._status

    def _gcs_end_reason(self) -> str:
        from logs.errors import LogError
        from logs.reader import open_run

        try:  # a cut log reads up to its last chunk; only a missing one raises
            run = open_run(self.run_dir)
        except LogError:
            return "unknown"
        records = [r.value for r in run.messages(["/gcs/summary"])]
        return str(records[-1].get("end_reason", "unknown")) if records else "unknown"

    # ---------------------------------------------------------------- vehicles
    def kill_vehicle(self, uas_id: int, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` (default SIGKILL: a crash) to one vehicle and wait for it to end."""
        self._run.kill_vehicle(uas_id, sig)

    def restart_vehicle(self, uas_id: int) -> Address:
        """Stop one vehicle (if alive) and start a fresh process for it; returns its new address.

        The earlier process's log moves to ``restarts/``; the new one re-enters at its spawn
        state and catches up with the GCS's slot on its decode-failure policy.
        """
        if self._monitor is not None:
            self._monitor.forget_slots(uas_id)
        self._run.restart_vehicle(uas_id)
        self._note_pids()
        return self._run.vehicle_addresses[uas_id]

    def restart_gcs(self, sig: int = signal.SIGKILL, pause_s: float = 0.0) -> Address:
        """Kill the GCS (``sig``; default a crash), keep its log under ``restarts/``, wait
        ``pause_s`` and start a new GCS on the same address; the vehicles hold meanwhile and the
        new GCS resumes them. Returns the GCS address."""
        with self._progress_cond:
            self._generation += 1
        old = self._waiter
        self._run.restart_gcs(sig, pause_s)
        old.join(timeout=self._stop_timeout_s)
        self._waiter = self._start_follower()
        self._note_pids()
        assert self._run.gcs_address is not None
        return self._run.gcs_address

    def _note_pids(self) -> None:
        self.pids.update(p.pid for p in self.processes.values())

    # ---------------------------------------------------------------- stop
    def stop(self) -> int | None:
        """Stop every process and finish the logs (idempotent); returns the GCS's exit status."""
        if self._stopped:
            return self._status
        self._stopped = True
        try:
            self._run.stop(self._stop_timeout_s)
        finally:
            self._waiter.join(timeout=self._stop_timeout_s)
            if self._monitor is not None:
                self._monitor.close()
        return self._status

    def summary(self) -> RunSummary:
        """The run's :class:`logs.summary.RunSummary` (after :meth:`stop` for finished logs)."""
        from logs.summary import summarise_run

        return summarise_run(self.run_dir)


def resolve_scenario(scenario: Scenario | str | Path | None, vehicles: int | None = None) -> Scenario:
    """The scenario a run flies: a Scenario, a YAML path or None (the paper's), cut to its first
    ``vehicles`` UAS when given."""
    from protocol.scenario_load import load_scenario

    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if vehicles is not None:
        if not 1 <= vehicles <= len(s.uas):
            raise LaunchError(f"vehicles={vehicles}: the scenario {s.name!r} has {len(s.uas)} UAS")
        s = dataclasses.replace(s, uas=s.uas[:vehicles])
    return s


@contextlib.contextmanager
def launch_sitl(
    scenario: Scenario | str | Path | None = None,
    *,
    run_dir: str | Path | None = None,
    seed: int | None = None,
    vehicles: int | None = None,
    lockstep: bool = True,
    duration_s: float | None = None,
    mavlink_out: Sequence[str] = (),
    mavlink_out_dialect: str = "common",
    signing: str = "required",
    signing_key: bytes | None = None,
    key_file: str | Path | None = None,
    scheme: str = "exact",
    controller: str = "mpc",
    gcs_bind: str = "127.0.0.1:0",
    gcs_advertise_host: str | None = None,
    vehicle_bind_host: str = "127.0.0.1",
    vehicle_gcs: Mapping[int, str] | None = None,
    gcs_command_prefix: Sequence[str] = (),
    vehicle_command_prefix: Sequence[str] = (),
    monitor: bool = True,
    monitor_host: str = "127.0.0.1",
    spawns: Mapping[int, Sequence[float]] | None = None,
    start_timeout_s: float = 60.0,
    stop_timeout_s: float = 15.0,
    fence: str = "nfz",
    failsafe_action: str = "hold",
    operator_port: int | None = None,
) -> Iterator[SitlHandle]:
    """Start a SITL run (GCS + one vehicle per UAS) and yield its :class:`SitlHandle`.

    ``scenario`` is a Scenario, a YAML path or None (the paper's); ``vehicles`` keeps the
    first N UAS; ``run_dir`` defaults to a new temporary directory (kept, for the logs). ``mavlink_out`` endpoints (``udpout:HOST:PORT``) get every vehicle's
    telemetry (common-dialect messages only, or also the LAWN_* ones with ``mavlink_out_dialect="lawn"``). ``signing`` is the GCS-vehicle MAVLink 2 signing policy (``required``,
    ``optional``, ``off``); its key is ``signing_key`` (32 bytes), else ``key_file``, else the
    environment's, else a fresh per-run key; :attr:`SitlHandle.key_file` says where it is, for
    tools that must send signed commands or setpoints. The address
    options and command prefixes place the processes elsewhere (see
    :class:`lawn_swipt.launch.RunOptions`). ``spawns`` (UAS id -> x, y, theta, v) skips planning
    the entry states again (:attr:`SitlHandle.spawns` of an earlier run of the same scenario).
    ``fence`` (``nfz``, ``all``, ``off``) and ``failsafe_action`` (``hold``, ``land``, ``rtl``) are
    the vehicles' ``--fence`` and ``--failsafe-action``. ``operator_port`` P opens an operator link
    (unsigned commands, for tools that cannot sign) on P+i for the i-th UAS, as ``run --operator-port``
    (0: each on an ephemeral port); :attr:`SitlHandle.operator_addresses` says where. Every process is stopped when the block is left.
    """
    from protocol.mavlink import parse_endpoint

    s = resolve_scenario(scenario, vehicles)
    for endpoint in mavlink_out:
        parse_endpoint(endpoint)
    if mavlink_out_dialect not in ("common", "lawn"):
        raise LaunchError(f"mavlink_out_dialect={mavlink_out_dialect!r}: expected common or lawn")
    if run_dir is None:
        import tempfile

        run_dir = Path(tempfile.mkdtemp(prefix=f"lawn-sitl-{s.name}-"))
    run_dir = Path(run_dir)
    if run_dir.exists() and any(run_dir.glob("*.mcap*")):
        raise LaunchError(f"{run_dir} already holds a run: choose another run_dir")
    if signing not in ("required", "optional", "off"):
        raise LaunchError(f"signing={signing!r}: expected required, optional or off")
    if fence not in FENCE_TYPES:
        raise LaunchError(f"fence={fence!r}: expected one of {', '.join(FENCE_TYPES)}")
    if failsafe_action not in FAILSAFE_ACTIONS:
        raise LaunchError(f"failsafe_action={failsafe_action!r}: expected one of {', '.join(FAILSAFE_ACTIONS)}")
    if operator_port is not None and not (operator_port == 0 or 1 <= operator_port <= 65535 - len(s.uas)):
        raise LaunchError(
            f"operator_port={operator_port!r}: expected 0 or a UDP port P with P+{len(s.uas) - 1} <= 65535"
        )
    if signing_key is not None:
        from protocol.keys import write_key_file

        run_dir.mkdir(parents=True, exist_ok=True)
        key_file = write_key_file(run_dir / "signing.key", bytes(signing_key), overwrite=True)
    tap = _Monitor(monitor_host, [u.id for u in s.uas]) if monitor else None
    kwargs: dict[str, Any] = dict(
        seed=seed,
        lockstep=lockstep,
        duration_s=duration_s,
        scheme=scheme,
        controller=controller,
        mavlink_out=tuple(mavlink_out),
        mavlink_out_dialect=mavlink_out_dialect,
        mavlink_tap=(tap.endpoint,) if tap is not None else (),
        gcs_bind=gcs_bind,
        vehicle_bind_host=vehicle_bind_host,
        start_timeout_s=start_timeout_s,
        gcs_advertise_host=gcs_advertise_host,
        vehicle_gcs=tuple(sorted((vehicle_gcs or {}).items())),
        gcs_command_prefix=tuple(gcs_command_prefix),
        vehicle_command_prefix=tuple(vehicle_command_prefix),
        fence=fence,
        failsafe_action=failsafe_action,
        operator_port=operator_port,
    )
    kwargs.update(signing=signing, key_file=None if key_file is None else str(key_file))
    run = SitlRun(
        s,
        run_dir,
        RunOptions(**kwargs),
        spawns={int(k): tuple(float(v) for v in st) for k, st in (spawns or {}).items()},
    )
    with stop_on_signals():
        try:
            run.start()
        except BaseException:
            run.stop(stop_timeout_s)
            if tap is not None:
                tap.close()
            raise
        handle = SitlHandle(run, tap, stop_timeout_s)
        try:
            yield handle
        finally:
            handle.stop()
