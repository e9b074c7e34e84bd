"""Build a controller by name: what the GCS (networked or in-process) constructs per vehicle."""

from __future__ import annotations

from gcs_bs.control.base import ControlError, Controller
from gcs_bs.control.lqr import LqrController
from gcs_bs.control.mpc import MpcController, MpcOptions
from gcs_bs.control.pid import PidController
from protocol.scenario import Scenario

__all__ = ["CONTROLLER_KINDS", "make_controller"]

CONTROLLER_KINDS: tuple[str, ...] = ("mpc", "lqr", "pid")


def make_controller(
    kind: str, scenario: Scenario, *, horizon: int | None = None, keep_out: bool | None = None
) -> Controller:
    """A fresh controller of ``kind`` (mpc, lqr, pid); horizon and keep-out default to the scenario's."""
    if kind == "mpc":
        c = scenario.control
        options = MpcOptions(
            horizon=c.horizon if horizon is None else int(horizon),
            keep_out=c.keep_out if keep_out is None else bool(keep_out),
        )
        return MpcController(scenario, options)
    if kind == "lqr":
        return LqrController(scenario)
    if kind == "pid":
        return PidController(scenario)
    raise ControlError(f"unknown controller {kind!r} (choose from {', '.join(CONTROLLER_KINDS)})")
