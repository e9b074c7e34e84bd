"""Fleet run: a generated 50-UAS scenario flown in lockstep with the ``exact`` scheme, every slot
counted by its beamforming certificate (issue 17, 6).

Not part of the test run (it takes minutes). It generates the scenario of
``lawn-swipt scenario random --seed S --uas K --static 2 --moving 0`` (the launcher writes it
as ``scenario.yaml`` in the run directory), flies it with ``lawn-swipt run``'s launcher in
lockstep (a start timeout of 60 s + 3 s per UAS: K vehicle processes import at once on a
shared machine), prints the summary and writes ``fleet.json`` (slots, the beamforming slots by
outcome, slot-time percentiles, wall time, load average at start and end). Exit 0 when the
run finished and every slot was certified (no Clarabel fallback, no solver failure).

    /work/venv/bin/python scripts/fleet_run.py --out runs/fleet50 [--uas 50] [--seed 1] [--duration S]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True, help="run directory (also gets fleet.json)")
    p.add_argument("--uas", type=int, default=50)
    p.add_argument("--seed", type=int, default=1, help="the scenario generator's seed")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds at most (default: to the end)")
    p.add_argument("--scheme", default="exact")
    args = p.parse_args(argv)

    from lawn_swipt.launch import RunOptions, SitlRun
    from logs.summary import format_summary, summarise_run
    from protocol.scenario_random import RandomScenarioOptions, generate_scenario

    generated = generate_scenario(RandomScenarioOptions(seed=args.seed, n_uas=args.uas, n_static=2, n_moving=0))
    options = RunOptions(
        lockstep=True, duration_s=args.duration, scheme=args.scheme, start_timeout_s=60.0 + 3.0 * args.uas
    )
    load_start = os.getloadavg()
    t0 = time.monotonic()
    with SitlRun(generated.scenario, args.out, options) as run:
        status = run.wait(timeout_s=None)
    wall_s = time.monotonic() - t0
    summary = summarise_run(args.out)
    print(format_summary(summary))
    b = summary.beamforming_slots
    result = {
        "uas": args.uas,
        "seed": args.seed,
        "scheme": args.scheme,
        "gcs_status": status,
        "end_reason": summary.end_reason,
        "slots": summary.slots,
        "beamforming_slots": b,
        "solver_failures": summary.solver_failures,
        "slot_time_s": summary.slot_time_s,
        "arrived": sum(u.arrived for u in summary.uas),
        "wall_s": wall_s,
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
    }
    (args.out / "fleet.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    certified = b.get("certified", 0) == summary.slots and not summary.solver_failures
    return 0 if status == 0 and certified else 1


if __name__ == "__main__":
    raise SystemExit(main())
