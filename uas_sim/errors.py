"""The one exception base of the ``uas_sim`` package, and its user error.

:class:`UasSimUserError` says the user's input is at fault (an option, a UAS id not in the
scenario): ``python -m uas_sim`` shows one line and exits 2. Any other :class:`UasSimError`
is a broken invariant (a bug) and shows its traceback.
"""

from __future__ import annotations

__all__ = ["UasSimError", "UasSimUserError"]


class UasSimError(Exception):
    """Base of every error raised by ``uas_sim`` (truth dynamics, receiver, vehicle loop)."""


class UasSimUserError(UasSimError):
    """Bad input to a vehicle process (options, a UAS id the scenario does not have)."""
