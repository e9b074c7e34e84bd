"""``lawn-swipt bench mpc``: the MPC solve per UAS per slot, OSQP direct vs the same QP in cvxpy.

Flies UAS 1 of the scenario (its planned reference, scenario wind) with the MPC, then, in the
same run, solves every slot's recorded QP again through a parametrised cvxpy problem
(Clarabel by default). OSQP's time is the wall time of the per-slot ``update`` + ``warm_start`` +
``solve`` calls from Python (the refactorisation after the Hessian update included), and
beside it OSQP's own ``run_time``; cvxpy's is the wall time of ``problem.solve``. Building
the slot's matrices (linearisation, S, T) is common to both and not counted. Also reports the largest difference between the solutions.
"""

from __future__ import annotations

import argparse
import json
import sys

from lawn_swipt.cli.common import add_scenario_argument

__all__ = ["HELP", "NAME", "add_arguments", "run"]

NAME = "mpc"
HELP = "median MPC solve per UAS per slot: OSQP called directly vs the same QP in cvxpy"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser)
    parser.add_argument("--horizon", type=int, default=10, metavar="N", help="MPC horizon Nc (default 10)")
    parser.add_argument("--slots", type=int, default=300, metavar="N", help="slots to fly (default 300)")
    parser.add_argument(
        "--cvxpy-solver",
        default="CLARABEL",
        choices=("CLARABEL", "OSQP"),
        help="solver behind cvxpy (default CLARABEL)",
    )
    parser.add_argument("--no-keep-out", action="store_true", help="drop the keep-out rows")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the numbers as JSON")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from gcs_bs.control import MpcController, MpcOptions
    from gcs_bs.control.cvx_qp import CvxpySlotQp
    from gcs_bs.planner import plan_reference
    from lawn_swipt.cli.common import scenario_from_args, write_json
    from lawn_swipt.errors import UsageError
    from protocol.seeding import wind_rng
    from uas_sim.dynamics import truth_model_for

    scenario = scenario_from_args(args)
    if args.horizon < 1 or args.slots < 1:
        raise UsageError("--horizon and --slots must be >= 1")
    vehicle = scenario.uas[0]
    ref = plan_reference(scenario, vehicle)
    ctrl = MpcController(scenario, MpcOptions(horizon=args.horizon, keep_out=not args.no_keep_out))
    truth = truth_model_for(scenario, ref.state[0], wind_rng(scenario.seed, vehicle.id))
    n_slots = min(args.slots, len(ref))
    osqp_t, osqp_run, osqp_it, qps, sols = [], [], [], [], []
    for n in tqdm(range(n_slots), desc="OSQP", unit="slot", file=sys.stderr):
        cmd = ctrl.step(truth.observed_state(), n, ref)
        osqp_t.append(cmd.solve_time_s)
        osqp_it.append(ctrl.last_iterations)
        osqp_run.append(ctrl.last_osqp_run_time_s)
        assert ctrl.last_qp is not None  # step() always leaves its QP
        qps.append(ctrl.last_qp)
        sols.append(ctrl.last_solution)
        truth.step(cmd.u, scenario.control.dt_s)
    cvx = CvxpySlotQp(qps[0], args.cvxpy_solver)
    cvx_t, diff = [], []
    for qp, sol in tqdm(list(zip(qps, sols, strict=True)), desc="cvxpy", unit="slot", file=sys.stderr):
        z, elapsed, _status = cvx.solve(qp)
        cvx_t.append(elapsed)
        diff.append(float(np.max(np.abs(z[: 2 * args.horizon] - sol[: 2 * args.horizon]))))
    out = {
        "horizon": args.horizon,
        "slots": n_slots,
        "keep_out": not args.no_keep_out,
        "osqp_median_s": float(np.median(osqp_t)),
        "osqp_p90_s": float(np.quantile(osqp_t, 0.9)),
        "osqp_internal_median_s": float(np.median(osqp_run)),
        "osqp_median_iterations": float(np.median(osqp_it)),
        "cvxpy_solver": args.cvxpy_solver,
        "cvxpy_median_s": float(np.median(cvx_t)),
        "cvxpy_p90_s": float(np.quantile(cvx_t, 0.9)),
        "max_solution_difference": float(np.max(diff)),
    }
    print(f"MPC Nc={args.horizon}, UAS {vehicle.id}, {n_slots} slots, keep-out {'on' if out['keep_out'] else 'off'}")
    print(
        f"  OSQP direct     : median {out['osqp_median_s'] * 1e3:.3f} ms  p90 {out['osqp_p90_s'] * 1e3:.3f} ms  "
        f"(median {out['osqp_median_iterations']:.0f} ADMM iterations; target < 0.1 ms)"
    )
    print(f"    of which OSQP's own update + solve time: median {out['osqp_internal_median_s'] * 1e3:.3f} ms")
    print(
        f"  cvxpy+{args.cvxpy_solver:<9}: median {out['cvxpy_median_s'] * 1e3:.3f} ms  "
        f"p90 {out['cvxpy_p90_s'] * 1e3:.3f} ms"
    )
    print(f"  max |dU_osqp - dU_cvxpy| = {out['max_solution_difference']:.2e}")
    if args.json:
        write_json(args.json, out)
    else:
        print(json.dumps(out))
    return 0
