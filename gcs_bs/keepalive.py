"""The station's keepalive while it decides a lockstep slot: a HEARTBEAT every interval from a thread.

In lockstep no simulated time passes while the station decides a slot, however long that takes
in wall time (an ``exact`` slot at K = 50 takes seconds; a loaded host stretches it further).
The vehicles' GCS failsafe is on the wall clock (1 s without a valid command or an authentic GCS
HEARTBEAT), so a station that sends nothing while it computes would put every vehicle into hold
and let them fly slots on their own clocks past the station's (a resynchronisation, and on a
2-core host 50 vehicles flying hold slots at 10 Hz starve the station further). While the main
thread is inside :meth:`Keepalive.busy`, the keepalive thread calls ``beat`` (encode and send the
HEARTBEAT) every ``interval_s`` of wall clock; only a station that is stopped or dead (SIGSTOP,
SIGKILL, a crash) goes silent, which is what the vehicles' failsafe is for.

``beat`` runs on the keepalive thread under :attr:`Keepalive.lock`; the main thread holds the
same lock for whatever it does with the codec inside the busy region (the side channel's encoding),
and leaving the region waits for a beat in progress, so outside it only the main thread sends.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["Keepalive"]


class Keepalive:
    """Calls ``beat()`` every ``interval_s`` while the main thread is inside :meth:`busy`.

    ``last_beat_s()`` is when the station last sent a HEARTBEAT itself (wall clock, the same clock
    as ``wall_s``), so the first beat of a busy region comes ``interval_s`` after that one. The
    thread (started at the first region) wakes every ``interval_s / 4`` and beats only inside a
    region, so a beat is at most that late, and entering or leaving a region wakes nobody."""

    def __init__(
        self,
        interval_s: float,
        beat: Callable[[], None],
        last_beat_s: Callable[[], float],
        wall_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.interval_s = float(interval_s)
        self._beat = beat
        self._last_beat_s = last_beat_s
        self._wall_s = wall_s
        #: held by ``beat`` on the keepalive thread; the main thread holds it for its codec use in a busy region
        self.lock = threading.Lock()
        self._wake = threading.Condition(self.lock)
        self._busy = False
        self._closed = False
        self._thread: threading.Thread | None = None
        #: beats sent (the HEARTBEATs the main thread could not send itself)
        self.beats = 0

    @contextmanager
    def busy(self) -> Iterator[None]:
        """The main thread computes (sends nothing) inside this region: the thread beats for it."""
        with self._wake:
            if self._thread is None and not self._closed:
                self._thread = threading.Thread(target=self._run, name="gcs-keepalive", daemon=True)
                self._thread.start()
            self._busy = True
        try:
            yield
        finally:
            with self._wake:  # waits for a beat in progress: after this only the main thread sends
                self._busy = False

    def _run(self) -> None:
        with self._wake:
            while not self._closed:
                if self._busy and self._wall_s() - self._last_beat_s() >= self.interval_s:
                    self._beat()
                    self.beats += 1
                self._wake.wait(self.interval_s / 4.0)  # not woken per region: no cost per slot

    def close(self) -> None:
        """End the thread (it holds nothing; a daemon, so an interpreter exit never waits for it)."""
        with self._wake:
            self._closed = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
