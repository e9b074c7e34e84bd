"""Analytic references (straight lines, constant-turn arcs) for tests and benchmarks.

A constant-turn reference at speed ``v`` and rate ``omega`` has ``theta = theta0 + omega t``,
positions on a circle of radius ``v / omega``, and input ``u = v omega [-sin theta, cos theta]``
(centripetal), which is exactly consistent with eq. (nonlinear_model): ``v' = 0`` and
``(-u1 sin + u2 cos) / v = omega``.
"""

from __future__ import annotations

import numpy as np

from gcs_bs.planner.reference import Reference

__all__ = ["arc_reference", "concat_references"]


def arc_reference(
    start_m: tuple[float, float],
    heading_rad: float,
    speed_mps: float,
    turn_rate_rad_s: float,
    n_slots: int,
    dt_s: float,
    uas_id: int = 1,
) -> Reference:
    """A constant-speed, constant-turn reference of ``n_slots`` samples (a line when the rate is 0)."""
    t = np.arange(n_slots) * dt_s
    theta = heading_rad + turn_rate_rad_s * t
    if turn_rate_rad_s == 0.0:
        x = start_m[0] + speed_mps * t * np.cos(heading_rad)
        y = start_m[1] + speed_mps * t * np.sin(heading_rad)
    else:
        rho = speed_mps / turn_rate_rad_s
        x = start_m[0] + rho * (np.sin(theta) - np.sin(heading_rad))
        y = start_m[1] - rho * (np.cos(theta) - np.cos(heading_rad))
    state = np.column_stack([x, y, theta, np.full(n_slots, speed_mps)])
    acc = speed_mps * turn_rate_rad_s
    u = np.column_stack([-acc * np.sin(theta), acc * np.cos(theta)])
    return Reference(uas_id=uas_id, dt_s=dt_s, t_s=t, state=state, u=u, arrived=False)


def concat_references(first: Reference, second_turn_rate_rad_s: float, n_slots: int) -> Reference:
    """``first`` followed by an arc that starts where it ends (same speed, new turn rate)."""
    end = first.state[-1]
    dt = first.dt_s
    nxt = arc_reference((end[0], end[1]), end[2], end[3], second_turn_rate_rad_s, n_slots + 1, dt, first.uas_id)
    state = np.vstack([first.state, nxt.state[1:]])
    u = np.vstack([first.u[:-1], nxt.u])
    t = np.arange(state.shape[0]) * dt
    return Reference(uas_id=first.uas_id, dt_s=dt, t_s=t, state=state, u=u, arrived=False)
