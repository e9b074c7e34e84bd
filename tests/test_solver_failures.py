"""No solver failure stops the station: guards, fallbacks, the failure log and its replay.

* ``solver_call`` turns a solver's exception into ``SolverFailure`` and lets Ctrl-C through;
* the MPC on an OSQP failure applies its previous plan shifted by one slot;
* a lockstep SITL run of the paper scenario with ``--inject-solver-failure 5`` (the first
  beamforming solve of every 5th slot fails) completes; every failed slot flies a safe
  fallback decision within Pmax, is logged on ``/gcs/solver_failure`` with the solver's input
  and counted in the summary, and ``lawn-swipt slot --replay`` solves such a slot again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs_bs.beamforming import SlotOptimiser, SlotRequest
from gcs_bs.beamforming.fallback import fallback_decision
from gcs_bs.control import MpcController, MpcOptions
from gcs_bs.control.synthetic import arc_reference
from gcs_bs.solver_guard import FaultInjector, SolverFailure, is_solver_panic, solver_call
from lawn_swipt.cli import main as cli_main
from logs.reader import open_run
from logs.records import DecisionRecord, SolverFailureRecord
from logs.summary import format_summary, summarise_run
from protocol.scenario_load import load_scenario

DURATION_S = 3.0
SLOTS = 30
EVERY = 5


def test_solver_call_converts_solver_errors_and_lets_interrupts_through() -> None:
    with pytest.raises(SolverFailure, match="clarabel: ValueError: bad data"), solver_call("clarabel"):
        raise ValueError("bad data")
    with pytest.raises(KeyboardInterrupt), solver_call("clarabel"):
        raise KeyboardInterrupt
    assert not is_solver_panic(RuntimeError("Eigval error"))  # only pyo3's PanicException is a panic
    faults = FaultInjector(3)
    for slot in range(6):
        faults.arm(slot)
        if slot in (2, 5):  # every 3rd slot: its first call fails, the next one runs
            with pytest.raises(SolverFailure, match="injected"), solver_call("x", faults):
                pass
        with solver_call("x", faults):
            pass
    assert faults.injected == 2


def test_a_real_clarabel_error_becomes_a_solver_failure() -> None:
    """Clarabel raises a bare ``Exception`` on data it refuses (no ValueError): still a failure."""
    import clarabel
    import scipy.sparse as sp

    settings = clarabel.DefaultSettings()
    settings.verbose = False
    with pytest.raises(SolverFailure, match="clarabel: Exception: Bad input data"), solver_call("clarabel"):
        clarabel.DefaultSolver(
            sp.csc_matrix((2, 2)),
            np.ones(2),
            sp.csc_matrix(np.eye(2)),
            np.ones(2),
            [clarabel.NonnegativeConeT(5)],
            settings,
        )


def test_fallback_decision_is_within_pmax_and_self_consistent() -> None:
    """MRT at the paper scenario's start positions: every UAS served within Pmax, the split
    the closed form of the rank-one beams."""
    sc = load_scenario()
    opt = SlotOptimiser(sc.base_station, sc.link)
    req = SlotRequest.for_scenario(sc, [u.start_m for u in sc.uas], 0.4765625)
    d, name = fallback_decision(opt, req, "exact", None)
    assert name == "mrt" and d.scheme == "exact" and d.solver_status[0] == "solver_failure"
    assert d.total_power_w <= sc.base_station.pmax_w * (1 + 1e-12)
    assert np.all(d.sinr[d.feasible] >= d.g_min[d.feasible] * (1 - 1e-7))
    exact = opt.solve(req, "exact")
    d2, name2 = fallback_decision(opt, req, "exact", exact)  # the optimum's own beams, same positions
    assert name2 == "previous" and d2.sum_harvested_w >= d.sum_harvested_w
    assert d2.sum_harvested_w == pytest.approx(exact.sum_harvested_w, rel=1e-6)  # the same beams, re-split


def test_mpc_osqp_failure_applies_the_shifted_previous_plan() -> None:
    sc = load_scenario()
    ref = arc_reference((60.0, 250.0), 0.0, 10.0, 0.2, 80, 0.1)
    ctrl = MpcController(sc, MpcOptions(horizon=10, keep_out=False, inject_failure_every=4))
    plans = []
    for n in range(12):
        plan = ctrl._shifted_warm_start()  # what a failure at slot n applies
        u_prev = None if ctrl._u_prev is None else ctrl._u_prev.copy()
        cmd = ctrl.step(ref.state[n] + [0.5, -0.5, 0.0, 0.0], n, ref)
        plans.append((cmd, plan, u_prev))
    for n, (cmd, plan, u_prev) in enumerate(plans):
        if (n + 1) % 4:
            assert cmd.status == "solved", n
            continue
        assert cmd.status.startswith("fallback (solver failure: osqp: injected"), cmd.status
        assert u_prev is not None
        lim = ctrl.limits
        expected = lim.saturate(u_prev + np.clip(plan[:2], lim.du_min_mps2, lim.du_max_mps2), u_prev)
        assert np.array_equal(cmd.u, expected)  # the previous plan's next increment, inside the boxes
        assert np.any(plan[:2] != 0.0)  # a real plan, not a zero hold


@pytest.mark.slow
def test_injected_solver_failures_are_survived_logged_counted_and_replayable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["run", "--out", str(out), "--duration", str(DURATION_S), "--inject-solver-failure", str(EVERY)]
    assert cli_main(argv) == 0
    summary = summarise_run(out)
    assert summary.finished and summary.slots == SLOTS
    failures_expected = SLOTS // EVERY
    assert summary.solver_failures == {"beamforming": failures_expected, "beamforming_injected": failures_expected}
    assert "GCS solver failures survived: beamforming 6, beamforming_injected 6" in format_summary(summary)
    assert all(u.commands_sent == SLOTS for u in summary.uas)  # no slot lost to a failure
    run = open_run(out)
    failures = run.records(SolverFailureRecord, "gcs")
    assert [f.slot for f in failures] == [n for n in range(SLOTS) if (n + 1) % EVERY == 0]
    pmax = run.scenario_value.base_station.pmax_w
    decisions = {d.slot: d for d in run.records(DecisionRecord, "gcs")}
    for f in failures:
        assert f.injected and f.solver == "dual" and f.fallback in ("previous", "mrt")  # exact: the dual solver first
        assert len(f.position_m) == 3 and f.previous_alpha is not None  # warm: the slot before flew
        d = decisions[f.slot]
        assert d.beamforming.status.startswith("solver_failure,fallback:")
        assert d.beamforming.total_power_w <= pmax * (1 + 1e-9)
    for n in range(SLOTS):  # the other slots solved normally
        if (n + 1) % EVERY:
            assert not decisions[n].beamforming.status.startswith("solver_failure"), n
    capsys.readouterr()
    assert cli_main(["slot", "--replay", str(out), "--slot", str(failures[0].slot)]) == 0
    text = capsys.readouterr().out
    assert f"replay of {out} slot {failures[0].slot} (logged failure: dual: injected" in text
    assert "scheme exact" in text
    assert cli_main(["slot", "--replay", str(out), "--slot", "0"]) == 2  # no failure there: one line
    assert "no solver failure logged at that slot" in capsys.readouterr().err
