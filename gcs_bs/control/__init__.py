"""Controllers of the base station: the augmented-state MPC of Section V-A and its baselines."""

from gcs_bs.control.base import Command, ControlError, Controller, InputLimits, state_error, wrap_pi
from gcs_bs.control.factory import CONTROLLER_KINDS, make_controller
from gcs_bs.control.lqr import LqrController
from gcs_bs.control.mpc import MpcController, MpcOptions, SlotQp
from gcs_bs.control.pid import PidController, PidGains

__all__ = [
    "CONTROLLER_KINDS",
    "Command",
    "ControlError",
    "Controller",
    "InputLimits",
    "LqrController",
    "MpcController",
    "MpcOptions",
    "PidController",
    "PidGains",
    "SlotQp",
    "make_controller",
    "state_error",
    "wrap_pi",
]
