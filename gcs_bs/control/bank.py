"""The controllers of every UAS, stepped here or in a worker process beside the beamforming.

For every scheme but ``fairness`` the per-slot optimiser needs only the estimates and the
stabilizability rates, which come from the reference (:class:`gcs_bs.control.linearise.ReferenceRates`), not from
the controllers' solutions. So the base station can solve the beamforming while the MPC of
every UAS runs on another core: :class:`WorkerControllers` holds the controllers in a child
process (``python -m gcs_bs.control.bank`` on one end of a socket pair, pickled requests
through ``multiprocessing.connection``; started like any command, so it never re-imports the
caller's ``__main__``), :class:`LocalControllers` in this one.
Both run the same controller objects in the same call order, so they give identical
commands; ``submit`` starts a slot, ``collect`` returns its commands.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import traceback
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from gcs_bs.control.base import Command, ControlError
from gcs_bs.control.factory import make_controller
from gcs_bs.planner.reference import Reference
from protocol.process import child_env
from protocol.scenario import Scenario

__all__ = ["ControllerWorkerError", "LocalControllers", "WorkerControllers", "make_controller_bank"]


class ControllerWorkerError(ControlError):
    """A controller raised in the worker process; the message carries the worker's traceback,
    so the station's traceback (on its stderr, and in its log's ``/gcs/error`` record) shows
    where in the worker it failed."""

    def __init__(self, summary: str, worker_traceback: str) -> None:
        self.summary = summary
        self.worker_traceback = worker_traceback
        super().__init__(f"controller worker: {summary}\n--- the worker's traceback ---\n{worker_traceback.rstrip()}")


class LocalControllers:
    """One controller per UAS in this process; ``collect`` does the work."""

    def __init__(self, scenario: Scenario, kind: str, references: Mapping[int, Reference]) -> None:
        self.refs = dict(references)
        self.controllers = {u.id: make_controller(kind, scenario) for u in scenario.uas}
        for k, ref in self.refs.items():  # what depends on the references alone, before slot 0
            if k in self.controllers:
                self.controllers[k].prime(ref)
        self._pending: tuple[int, dict[int, np.ndarray]] | None = None

    def reset(self, uas_id: int, u_prev: np.ndarray | None) -> None:
        """Forget UAS ``uas_id``'s warm start; its previous input becomes ``u_prev``."""
        self.controllers[uas_id].reset(u_prev=u_prev)

    def wait_ready(self) -> None:
        """Nothing to wait for here (the worker's variant waits for its process)."""

    def submit(self, slot: int, estimates: Mapping[int, np.ndarray]) -> None:
        """Start slot ``slot`` for the UAS of ``estimates``."""
        self._pending = (int(slot), {k: np.asarray(v, dtype=float) for k, v in estimates.items()})

    def collect(self) -> dict[int, Command]:
        """The commands of the submitted slot, in the order of its estimates."""
        if self._pending is None:
            raise ControlError("collect() without a submitted slot")
        n, estimates = self._pending
        self._pending = None
        return {k: self.controllers[k].step(x, n, self.refs[k]) for k, x in estimates.items()}

    def close(self) -> None:
        self._pending = None


def _command_to_wire(c: Command) -> tuple:
    """A Command as plain Python numbers (pickled several times faster than its numpy arrays)."""
    return (
        c.slot_index,
        float(c.u[0]),
        float(c.u[1]),
        float(c.delta_u[0]),
        float(c.delta_u[1]),
        c.r_st_bits,
        c.cost,
        c.solve_time_s,
        c.status,
    )


def _command_from_wire(t: tuple) -> Command:
    slot, u0, u1, du0, du1, r_st, cost, solve_s, status = t
    return Command(slot, np.array([u0, u1]), np.array([du0, du1]), r_st, cost, solve_s, status)


def _serve(conn: Connection) -> None:
    """The worker's loop: the set-up request, then resets and one slot per request, until
    ``close`` or the station's end of the socket closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is the station's to handle
    try:
        _, scenario, kind, references = conn.recv()
    except (EOFError, OSError):
        return
    local = LocalControllers(scenario, kind, references)
    conn.send(("ready", None))  # imported and set up: the station may start its clock now
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request[0] == "close":
            return
        _, slot, estimates, resets = request
        try:
            for uas_id, u_prev in resets:  # the controllers and LocalControllers take lists as arrays
                local.reset(uas_id, u_prev)
            local.submit(slot, estimates)
            conn.send(("ok", [(k, _command_to_wire(c)) for k, c in local.collect().items()]))
        except Exception as exc:  # noqa: BLE001 - every controller failure goes to the station, which raises it there
            conn.send(("error", (f"{type(exc).__name__}: {exc}", traceback.format_exc())))


class WorkerControllers:
    """The same controllers in a child process: ``submit`` returns at once, ``collect`` waits.

    Resets are queued and travel with the next ``submit``, so the worker sees them in the
    order :class:`LocalControllers` would apply them."""

    def __init__(
        self, scenario: Scenario, kind: str, references: Mapping[int, Reference], start_timeout_s: float = 60.0
    ) -> None:
        ours, theirs = socket.socketpair()
        root = str(Path(__file__).resolve().parents[2])  # where gcs_bs is importable from
        env = child_env({"PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)})
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "gcs_bs.control.bank", str(theirs.fileno())],
            pass_fds=(theirs.fileno(),),
            stdin=subprocess.DEVNULL,
            env=env,
        )
        theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send(("setup", scenario, kind, dict(references)))
        self._resets: list[tuple[int, list[float] | None]] = []  # plain floats, sent with the next submit
        self._waiting = False
        self._ready = False
        self._timeout_s = float(start_timeout_s)

    def wait_ready(self) -> None:
        """Block until the worker has imported and set up its controllers (seconds on a loaded
        machine), so that time is not spent inside the first slot (a restarted station reads
        its vehicles' clocks after this, and its first commands must not be stale)."""
        if self._ready:
            return
        if not self._conn.poll(self._timeout_s):
            raise ControlError(f"the controller worker did not start within {self._timeout_s:.0f} s")
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            raise ControlError(f"the controller worker ended (exit code {self._proc.poll()})") from None
        if status != "ready":
            raise ControlError(f"controller worker: {value}")
        self._ready = True

    def reset(self, uas_id: int, u_prev: np.ndarray | None) -> None:
        self._resets.append((int(uas_id), None if u_prev is None else [float(v) for v in np.asarray(u_prev, float)]))

    def submit(self, slot: int, estimates: Mapping[int, np.ndarray]) -> None:
        if self._waiting:
            raise ControlError("submit() before the previous slot was collected")
        # plain floats on the wire: they round-trip exactly and pickle faster than arrays
        self._conn.send(
            (
                "step",
                int(slot),
                {k: [float(v) for v in np.asarray(x, dtype=float)] for k, x in estimates.items()},
                self._resets,
            )
        )
        self._resets = []
        self._waiting = True

    def collect(self) -> dict[int, Command]:
        if not self._waiting:
            raise ControlError("collect() without a submitted slot")
        self._waiting = False
        self.wait_ready()
        if not self._conn.poll(self._timeout_s):
            raise ControlError(f"the controller worker did not answer within {self._timeout_s:.0f} s")
        try:
            status, value = self._conn.recv()
        except (EOFError, OSError):
            raise ControlError(f"the controller worker ended (exit code {self._proc.poll()})") from None
        if status != "ok":
            raise ControllerWorkerError(*value)
        return {k: _command_from_wire(c) for k, c in value}

    def close(self) -> None:
        """Stop the worker (it also ends by itself when this process's end of the pipe closes)."""
        with contextlib.suppress(OSError, ValueError):  # the worker is gone already
            self._conn.send(("close",))
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._conn.close()


def make_controller_bank(
    scenario: Scenario, kind: str, references: Mapping[int, Reference], worker: bool
) -> LocalControllers | WorkerControllers:
    """Controllers for every UAS: in a worker process if ``worker``, else here."""
    return WorkerControllers(scenario, kind, references) if worker else LocalControllers(scenario, kind, references)


if __name__ == "__main__":  # the worker: ``python -m gcs_bs.control.bank FD``
    _serve(Connection(int(sys.argv[1])))
