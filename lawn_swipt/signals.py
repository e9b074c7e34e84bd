"""SIGTERM and SIGHUP stop a launcher the way Ctrl-C does, so its processes are torn down cleanly.

Python turns SIGINT into :class:`KeyboardInterrupt`, which unwinds through every ``with`` and
``finally`` (the SITL launcher stops its processes there, each finishing its log). SIGTERM
(``kill``, a service manager, a CI timeout) and SIGHUP (a closed terminal) kill the process
outright by default: no clean-up, the children orphaned. Within :func:`stop_on_signals` they
raise :class:`Terminated`, a KeyboardInterrupt, instead: the same clean stop.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["Terminated", "exit_status", "stop_on_signals"]


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: stop as on Ctrl-C (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_status(exc: KeyboardInterrupt) -> int:
    """The shell's status for a process ended by this interrupt: 128 + the signal number."""
    return 128 + (exc.signum if isinstance(exc, Terminated) else int(signal.SIGINT))


@contextlib.contextmanager
def stop_on_signals(signals: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGHUP)) -> Iterator[None]:
    """Within the block, each of ``signals`` raises :class:`Terminated` in the main thread (once:
    a repeat during the clean-up is ignored, so the clean-up is not itself cut short).

    Only a signal whose handler is the default (terminate) is taken over: an ignored one
    (``nohup`` ignores SIGHUP) or one the program handles itself is left alone; so is every
    signal when the block is entered outside the main thread (Python delivers signals there
    only). The previous handlers are restored on leaving the block.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def _handler(signum: int, frame: FrameType | None) -> None:
        nonlocal raised
        if not raised:
            raised = True
            raise Terminated(signum)

    previous: dict[signal.Signals, object] = {}
    for sig in signals:
        if signal.getsignal(sig) is signal.SIG_DFL:
            previous[sig] = signal.signal(sig, _handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]
