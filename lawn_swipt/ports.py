"""Free UDP ports for tests and external tools, safe across parallel test workers.

A program that binds port 0 gets a port nobody else holds, and the processes of a run do
exactly that. A tool started *later* (MAVProxy, a GCS under test) needs a port number
chosen in advance; "bind 0, read it, close" is racy, because the kernel may hand the same
ephemeral port to the next ``bind(0)`` of any process (our own vehicles included). So the
ports handed out here come from *below* the kernel's ephemeral range, where ``bind(0)``
never lands, and each is claimed by an ``O_EXCL`` lock file in a directory shared by every
process of the machine (pytest-xdist workers included). A lock whose owner is dead is
reclaimed; :meth:`PortReservation.release` (or leaving the ``with`` block) frees the port.
"""

from __future__ import annotations

import os
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

from lawn_swipt.errors import LawnSwiptUserError

__all__ = ["PortError", "PortReservation", "ephemeral_port_range", "reserve_udp_port"]

_LOCK_DIR_NAME = "lawn-swipt-ports"
_DEFAULT_EPHEMERAL = (32768, 60999)
_LOWEST_PORT = 20000


class PortError(LawnSwiptUserError):
    """No free UDP port could be reserved (the machine's ports, not a bug: one line)."""


def ephemeral_port_range() -> tuple[int, int]:
    """The kernel's ephemeral port range (``/proc/sys/net/ipv4/ip_local_port_range``)."""
    try:
        lo, hi = (int(v) for v in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return _DEFAULT_EPHEMERAL


def _lock_dir() -> Path:
    folder = Path(tempfile.gettempdir()) / _LOCK_DIR_NAME
    folder.mkdir(mode=0o777, exist_ok=True)
    return folder


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _bindable(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


@dataclass(frozen=True)
class PortReservation:
    """A UDP port claimed for this process until released."""

    host: str
    port: int
    lock_path: Path

    def endpoint(self, mode: str = "udpin") -> str:
        """The port as a MAVLink endpoint string, e.g. ``udpin:127.0.0.1:23456``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{mode}:{host}:{self.port}"

    def release(self) -> None:
        """Give the port back (idempotent)."""
        self.lock_path.unlink(missing_ok=True)

    def __enter__(self) -> PortReservation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _create_lock(lock: Path) -> bool:
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(str(os.getpid()))
    return True


def _try_claim(lock: Path) -> bool:
    """Create the lock file; a lock left by a dead process is removed and retried once."""
    if _create_lock(lock):
        return True
    try:
        owner = int(lock.read_text().strip() or "0")
    except (OSError, ValueError):
        return False
    if owner and not _pid_alive(owner):
        lock.unlink(missing_ok=True)
        return _create_lock(lock)
    return False


def reserve_udp_port(host: str = "127.0.0.1", start: int | None = None) -> PortReservation:
    """Claim a UDP port on ``host`` that no other reservation holds and that binds now.

    Ports are scanned downward from just below the ephemeral range, starting at an offset
    derived from the PID so parallel workers rarely contend for the same lock.
    """
    lo, _ = ephemeral_port_range()
    top = (lo if start is None else start) - 1
    span = top - _LOWEST_PORT
    if span <= 0:
        raise PortError(f"no port range below the ephemeral range {lo} (lowest used: {_LOWEST_PORT})")
    folder = _lock_dir()
    offset = (os.getpid() * 7919) % span if start is None else 0
    for i in range(span):
        port = top - (offset + i) % span
        lock = folder / f"{port}.lock"
        if not _try_claim(lock):
            continue
        if _bindable(host, port):
            return PortReservation(host, port, lock)
        lock.unlink(missing_ok=True)
    raise PortError(f"no free UDP port on {host} between {_LOWEST_PORT} and {top}")
