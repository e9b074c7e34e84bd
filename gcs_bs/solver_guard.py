"""Guards around every call into a numerical solver, and the explicit fault injection of tests.

A solver is third-party code that may fail on data it finds hard: Clarabel raises
``pyo3_runtime.PanicException`` (a ``BaseException``, so a plain ``except Exception`` misses
it) on an ``Eigval error`` of an ill-conditioned 20-UAS SDP, a bare ``Exception`` on data it
refuses ("Bad input data: ..."), cvxpy raises ``SolverError``, and any of them may raise
``ValueError`` or ``ArithmeticError`` inside. :func:`solver_call` wraps exactly the solver's
own call (nothing of ours) and turns each of these into :class:`SolverFailure` (but the real-time
slot's deadline, ``gcs_bs.beamforming.budget.SlotDeadline``, even when a compiled call surfaced
it as a ``SystemError``),
which the slot decider answers with a safe decision (:mod:`gcs_bs.beamforming.fallback`),
logs with the solver's input and counts. ``KeyboardInterrupt``, ``SystemExit`` and every
other ``BaseException`` pass through untouched; so do our own errors outside the wrapped call.

:class:`FaultInjector` is the test-only way to make a solver fail on purpose (the GCS's
``--inject-solver-failure EVERY_N``): the first solver call of every N-th slot raises an
injected :class:`SolverFailure` before reaching the solver.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from gcs_bs.errors import GcsError

__all__ = ["FaultInjector", "SlotDeadline", "SolverFailure", "is_deadline", "is_solver_panic", "solver_call"]


class SlotDeadline(BaseException):
    """A real-time slot's hard limit passed (``gcs_bs.beamforming.budget``): the optimiser
    returns its safe decision. A ``BaseException``, so that no guard takes it for a solver's
    failure; defined here, beside the guard it passes through."""


def is_deadline(exc: BaseException) -> bool:
    """Whether ``exc`` is :class:`SlotDeadline` or was raised while handling one: the timer's
    signal handled inside a compiled call (a numba kernel's dispatcher) surfaces as the
    ``SystemError`` "returned a result with an exception set", its context the deadline."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, SlotDeadline):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


class SolverFailure(GcsError):
    """A solver raised or panicked (or a failure was injected); the slot needs a fallback."""

    def __init__(self, solver: str, detail: str, injected: bool = False) -> None:
        super().__init__(f"{solver}: {detail}")
        self.solver = solver
        self.detail = detail
        self.injected = injected


def is_solver_panic(exc: BaseException) -> bool:
    """Whether ``exc`` is a Rust panic surfaced by pyo3 (Clarabel's ``PanicException``).

    Matched by type name and module: pyo3 creates the class at run time in ``pyo3_runtime``,
    which cannot be imported to name it."""
    kind = type(exc)
    return kind.__name__ == "PanicException" and kind.__module__ == "pyo3_runtime"


class FaultInjector:
    """Fails the first solver call of every ``every_n``-th slot (slots ``n`` with
    ``(n + 1) % every_n == 0``); ``every_n = 0`` injects nothing. For tests only."""

    def __init__(self, every_n: int = 0) -> None:
        if every_n < 0:
            raise GcsError(f"every_n must be >= 0, got {every_n}")
        self.every_n = int(every_n)
        self._armed_slot: int | None = None
        self.injected = 0

    def arm(self, slot: int) -> None:
        """Start slot ``slot``: its first solver call fails if the slot is one of every N."""
        self._armed_slot = slot if self.every_n and (slot + 1) % self.every_n == 0 else None

    def check(self, solver: str) -> None:
        """Raise the injected failure at the armed slot's first solver call."""
        if self._armed_slot is not None:
            slot, self._armed_slot = self._armed_slot, None
            self.injected += 1
            raise SolverFailure(solver, f"injected failure at slot {slot} (every {self.every_n})", injected=True)


@contextmanager
def solver_call(solver: str, faults: FaultInjector | None = None) -> Iterator[None]:
    """Run the body (one solver call and nothing of ours) with its failures as :class:`SolverFailure`."""
    if faults is not None:
        faults.check(solver)
    try:
        yield
    except SolverFailure:
        raise
    except Exception as exc:  # the body is the solver's call alone: whatever it raises is its failure
        if is_deadline(exc):  # the slot's deadline signal, handled inside the solver's compiled call
            raise SlotDeadline from exc
        raise SolverFailure(solver, f"{type(exc).__name__}: {exc}") from exc
    except BaseException as exc:
        if not is_solver_panic(exc):
            raise  # KeyboardInterrupt, SystemExit and the like
        raise SolverFailure(solver, f"panic: {exc}") from exc
