"""The ``exact`` scheme's certified gap over a whole recorded flight (issue 17, 3).

    python scripts/oracle_gap.py RUN_DIR [--stride N] [--k3-stride N] [--max-nodes M] [--tolerance T] [--json OUT]

Replays every slot's request of ``RUN_DIR/gcs.mcap`` (estimates and rates of
``/gcs/decision``) through the optimiser warm (each slot from the previous decision, as the
station runs) and cold, bounds each slot's optimum with the independent oracle of
``tests/swipt_oracle.py`` (its own physics and cvxpy SDPs, branch and bound) and prints the
certified gap ``(upper - harvest) / upper`` by K: median, 99th percentile, worst, and the
share of slots within 1e-4 and 1e-3, and the worst slot; also the oracle's own bracket
(its resolution). About 0.2 s a slot at K = 3 (a few SDPs); the suite samples slots instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from swipt_oracle import slot_bound, slot_physics

from gcs_bs.beamforming import SlotOptimiser
from gcs_bs.beamforming.decision import SlotRequest
from logs import open_run
from logs.records import DecisionRecord


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--stride", type=int, default=1, help="bound every N-th slot (all are replayed)")
    ap.add_argument("--k3-stride", type=int, default=1, help="of the slots with K >= 3, bound every N-th")
    ap.add_argument("--max-nodes", type=int, default=200)
    ap.add_argument("--tolerance", type=float, default=1e-6, help="the oracle's own bracket (relative)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    run = open_run(args.run_dir)
    scenario = run.scenario_value
    decisions = run.records(DecisionRecord, "gcs")
    warm_opt = SlotOptimiser(scenario.base_station, scenario.link)
    cold_opt = SlotOptimiser(scenario.base_station, scenario.link)
    rows, previous, cache, t0 = [], None, {}, time.time()
    for i, d in enumerate(decisions):
        ids = [u.id for u in d.uas]
        req = SlotRequest.for_scenario(
            scenario,
            [(u.estimate.x_m, u.estimate.y_m) for u in d.uas],
            [u.rate_req_bits_per_use for u in d.uas],
            1.0,
            ids,
        )
        if previous is not None and previous.alpha.shape != (len(ids),):
            previous = None
        previous = warm_opt.solve(req, "exact", previous)
        if i % args.stride or (len(ids) >= 3 and i % (args.stride * args.k3_stride)):
            continue
        cold = cold_opt.solve(req, "exact")
        b = slot_bound(
            slot_physics(scenario, req.position_m, ids, req.rate_req),
            tolerance=args.tolerance,
            max_nodes=args.max_nodes,
            cache=cache,
        )
        rows.append(
            {
                "slot": d.slot,
                "k": len(ids),
                "logged_w": sum(u.harvested_power_w or 0.0 for u in d.uas),
                "warm_w": previous.sum_harvested_w,
                "cold_w": cold.sum_harvested_w,
                "lower_w": b.lower_w,
                "upper_w": b.upper_w,
                "nodes": b.nodes,
                "inaccurate": b.inaccurate,
            }
        )
        if len(rows) % 50 == 0:
            print(f"{len(rows)} slots bounded, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    print(f"{len(rows)} slots bounded in {time.time() - t0:.0f} s", file=sys.stderr)
    _report(rows)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


def _report(rows: list[dict]) -> None:
    print(
        f"{'K':>2} {'slots':>5} {'which':>7} {'median':>9} {'p99':>9} {'worst':>9} {'slot':>5} {'<=1e-4':>7} {'<=1e-3':>7}"
    )
    for k in sorted({r["k"] for r in rows}) + [0]:
        sel = [r for r in rows if k == 0 or r["k"] == k]
        up = np.array([r["upper_w"] for r in sel])
        for which in ("warm", "cold", "logged", "oracle"):
            got = np.array([r["lower_w"] if which == "oracle" else r[f"{which}_w"] for r in sel])
            gap = (up - got) / up
            print(
                f"{'all' if k == 0 else k:>2} {len(sel):>5} {which:>7} {np.median(gap):9.2e} {np.quantile(gap, 0.99):9.2e} "
                f"{gap.max():9.2e} {sel[int(np.argmax(gap))]['slot']:>5} {np.mean(gap <= 1e-4):7.1%} "
                f"{np.mean(gap <= 1e-3):7.1%}"
            )
    print(
        f"oracle nodes: median {np.median([r['nodes'] for r in rows]):.0f}, max {max(r['nodes'] for r in rows)}; "
        f"SDPs not solved (parent's multipliers used): {sum(r['inaccurate'] for r in rows)}"
    )


if __name__ == "__main__":
    raise SystemExit(main())
