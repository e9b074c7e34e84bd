"""Unit conversions used on both ends of the link (power levels, decibels)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["db_to_linear", "dbm_to_w", "linear_to_db", "w_to_dbm"]


def db_to_linear(value_db: ArrayLike) -> np.ndarray | float:
    """Power ratio in dB to a linear ratio."""
    return np.power(10.0, np.asarray(value_db, dtype=float) / 10.0)


def linear_to_db(value: ArrayLike) -> np.ndarray | float:
    """Linear power ratio to dB."""
    return 10.0 * np.log10(np.asarray(value, dtype=float))


def dbm_to_w(power_dbm: ArrayLike) -> np.ndarray | float:
    """Power in dBm to watts."""
    return np.power(10.0, (np.asarray(power_dbm, dtype=float) - 30.0) / 10.0)


def w_to_dbm(power_w: ArrayLike) -> np.ndarray | float:
    """Power in watts to dBm."""
    return 10.0 * np.log10(np.asarray(power_w, dtype=float)) + 30.0
