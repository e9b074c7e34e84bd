"""In-process failsafe hold of a real :class:`uas_sim.vehicle.VehicleSim` (real UDP socket, a wall
clock the test advances): the vehicle loop's own hold law, loiter centre and geofence."""

from __future__ import annotations

import numpy as np

from protocol.mavlink import UdpTransport
from protocol.scenario import Scenario
from uas_sim.vehicle import VehicleConfig, VehicleSim

__all__ = ["fly_hold"]


def fly_hold(
    scenario: Scenario, uas_id: int, state: np.ndarray, t0_s: float, seed: int, hold_s: float
) -> tuple[float, VehicleSim]:
    """Spawn at ``state`` at simulation time ``t0_s``, lose the GCS, hold ``hold_s``; the smallest
    NFZ clearance of the truth (m, physical radius) at every slot start, and the vehicle."""
    clock = [0.0]
    transport = UdpTransport(bind=("127.0.0.1", 0))
    try:
        gcs = transport.local_address  # frames to ourselves: nobody commands this vehicle
        cfg = VehicleConfig(scenario, uas_id, seed, gcs, spawn=tuple(float(v) for v in state), idle_exit_s=1e9)
        sim = VehicleSim(cfg, transport, wall_s=lambda: clock[0])
        sim.started = True
        sim.next_slot = int(round(t0_s / scenario.control.dt_s))
        clock[0] = cfg.failsafe_s + 1e-3
        worst = np.inf
        n_slots = int(round(hold_s / scenario.control.dt_s))
        while sim.counters.hold_slots < n_slots:
            st = sim.truth.state
            worst = min(worst, float(np.min(scenario.nfz_set.clearance_m(st[:2], sim.t_s))))
            sim.check_failsafe()
            transport.recv_all()
            clock[0] += scenario.control.dt_s
        return worst, sim
    finally:
        transport.close()
