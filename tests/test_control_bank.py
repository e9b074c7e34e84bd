"""Controllers in a worker process give the very commands of controllers in this one."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bs.control import ControlError
from gcs_bs.control.bank import ControllerWorkerError, LocalControllers, WorkerControllers
from gcs_bs.control.linearise import ReferenceRates, discretise, jacobians, stabilizability_rate_bits
from gcs_bs.planner import plan_references
from protocol import load_scenario
from protocol.seeding import wind_rng
from uas_sim.dynamics import truth_model_for


def _rate_at(ref, n: int, dt_s: float, min_speed_mps: float) -> float:
    """Theorem 1's rate at the reference's point of slot n, one slot at a time."""
    return stabilizability_rate_bits(discretise(*jacobians(ref.state_at(n), ref.input_at(n), min_speed_mps), dt_s)[0])


def test_worker_commands_are_identical_to_local_ones() -> None:
    scenario = load_scenario()
    refs = plan_references(scenario)
    ids = sorted(refs)
    local = LocalControllers(scenario, "mpc", refs)
    worker = WorkerControllers(scenario, "mpc", refs)
    try:
        truth = {k: truth_model_for(scenario, refs[k].state[0], wind_rng(scenario.seed, k)) for k in ids}
        for n in range(40):
            if n == 17:  # a failed decode: the controller forgets its warm start, holds its input
                for bank in (local, worker):
                    bank.reset(ids[1], np.array([0.2, -0.1]))
            estimates = {k: truth[k].observed_state() for k in ids}
            local.submit(n, estimates)
            worker.submit(n, estimates)
            a, b = local.collect(), worker.collect()
            assert list(a) == list(b) == ids
            for k in ids:
                # bit for bit: the same code on the same inputs in the same order
                assert np.array_equal(a[k].u, b[k].u) and a[k].cost == b[k].cost and a[k].status == b[k].status
                # the rate the beamforming uses before the controllers finish is the command's own
                assert a[k].r_st_bits == _rate_at(refs[k], n, scenario.control.dt_s, scenario.control.min_speed_mps)
                truth[k].step(a[k].u, scenario.control.dt_s)
        worker.submit(40, {ids[0]: np.array([np.nan, 0.0, 0.0, 10.0])})
        with pytest.raises(ControlError, match=r"controller worker: .*") as failed:
            worker.collect()  # a bad estimate is reported from the worker, which keeps serving
        # the worker's traceback travels with the error: where in the worker it was raised
        assert isinstance(failed.value, ControllerWorkerError)
        assert failed.value.worker_traceback.startswith("Traceback (most recent call last):")
        assert "gcs_bs/control/" in failed.value.worker_traceback and "ControlError" in failed.value.worker_traceback
        assert failed.value.worker_traceback.rstrip() in str(failed.value)
        worker.submit(41, {ids[0]: truth[ids[0]].observed_state()})
        assert worker.collect()[ids[0]].status.startswith("solved")
    finally:
        worker.close()
    assert worker._proc.poll() == 0


def test_rate_table_is_the_per_slot_rate() -> None:
    """The batched table the controllers and the decider look rates up in equals the per-slot
    definition exactly (the station checks the controllers' rates against its own)."""
    scenario = load_scenario()
    c = scenario.control
    rates = ReferenceRates(c.dt_s, c.min_speed_mps)
    for ref in plan_references(scenario).values():
        for n in range(len(ref) + 3):  # and past the end, where the final state holds
            assert rates(ref, n) == _rate_at(ref, n, c.dt_s, c.min_speed_mps)


@pytest.mark.parametrize("kind", ["mpc", "pid", "lqr"])
def test_a_primed_controller_gives_the_same_commands(kind: str) -> None:
    """``prime`` (what the bank does before slot 0) only moves work out of the first slot."""
    from gcs_bs.control.factory import make_controller

    scenario = load_scenario()
    refs = plan_references(scenario)
    k = sorted(refs)[0]
    primed, fresh = make_controller(kind, scenario), make_controller(kind, scenario)
    primed.prime(refs[k])
    x = refs[k].state[0] + np.array([1.0, -0.5, 0.02, 0.3])
    for n in range(5):
        a, b = primed.step(x, n, refs[k]), fresh.step(x, n, refs[k])
        assert np.array_equal(a.u, b.u) and a.r_st_bits == b.r_st_bits and a.status == b.status
