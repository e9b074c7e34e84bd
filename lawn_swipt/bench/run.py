"""``lawn-swipt bench run``: how fast the networked SITL flies, against the same flight in one process.

Flies the scenario twice in the same invocation: first in one process (the station's slot
decision, ``SlotDecider``: controllers and the per-slot beamforming optimiser; the truth
model; no processes, sockets or logs) as the baseline, then a real ``lawn-swipt run`` (GCS +
one process per UAS over UDP, MCAP logs) in lockstep. Reports simulated seconds per wall
second for both (start-up excluded for the run: from the GCS's first slot to its last) and
the GCS's slot-time percentiles. With ``--realtime`` the run is paced at dt and the missed slot deadlines are
reported instead.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from lawn_swipt.cli.common import FENCE_TYPES, add_scenario_argument

__all__ = ["HELP", "NAME", "add_arguments", "run"]

NAME = "run"
HELP = "lockstep SITL speed (simulated s per wall s) vs the in-process loop; --realtime: missed deadlines"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds at most")
    parser.add_argument("--realtime", action="store_true", help="pace at dt and count missed deadlines")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the numbers as JSON")
    parser.add_argument(
        "--fence",
        choices=FENCE_TYPES,
        default="nfz",
        help="the vehicles' geofence (default nfz; off: none, to compare)",
    )


def _in_process(scenario, duration_s: float | None) -> tuple[float, int]:
    """Wall seconds and slots of the same flight with no networking: the station's slot decision
    (:class:`gcs_bs.slot_decision.SlotDecider`: controllers + optimiser) and the truth models,
    every command delivered."""

    from gcs_bs.planner import plan_references
    from gcs_bs.slot_decision import SlotDecider
    from protocol.mavlink import command_frame_bits
    from protocol.seeding import wind_rng
    from uas_sim.dynamics import truth_model_for

    refs = plan_references(scenario)
    ids = sorted(refs)
    veh = {k: truth_model_for(scenario, refs[k].state[0], wind_rng(scenario.seed, k)) for k in ids}
    dt = scenario.control.dt_s
    # signed frames and one process, as `run` with its default controller and scheme
    decider = SlotDecider(scenario, scenario.seed, "exact", "mpc", command_frame_bits(True), refs)
    n_max = max(len(r) for r in refs.values())
    if duration_s is not None:
        n_max = min(n_max, int(duration_s / dt))
    t0 = time.perf_counter()
    try:
        for n in range(n_max):
            out = decider.decide(n, {k: veh[k].observed_state() for k in ids})
            decider.absorb({k: True for k in ids})
            for k in ids:
                veh[k].step(out.commands[k].u, dt)
    finally:
        decider.close()
    return time.perf_counter() - t0, n_max


def run(args: argparse.Namespace) -> int:
    from lawn_swipt.cli.common import scenario_from_args, write_json
    from lawn_swipt.launch import RunOptions, SitlRun
    from logs.summary import summarise_run

    scenario = scenario_from_args(args)
    dt = scenario.control.dt_s
    base_wall, base_slots = _in_process(scenario, args.duration)
    with tempfile.TemporaryDirectory(prefix="lawn-swipt-bench-") as tmp:
        run_dir = Path(tmp) / "run"
        marks: list[tuple[float, int]] = []
        with SitlRun(
            scenario, run_dir, RunOptions(lockstep=not args.realtime, duration_s=args.duration, fence=args.fence)
        ) as sitl:
            status = sitl.wait(lambda n, total: marks.append((time.perf_counter(), n)))
        summary = summarise_run(run_dir)
    flown = marks[-1][1] - marks[0][1] if len(marks) > 1 else 0
    wall = marks[-1][0] - marks[0][0] if len(marks) > 1 else float("nan")
    out: dict[str, Any] = {
        "in_process": {"slots": base_slots, "wall_s": base_wall, "speedup": base_slots * dt / base_wall},
        "sitl": {
            "slots": summary.slots,
            "wall_s_measured": wall,
            "slots_measured": flown,
            "speedup": flown * dt / wall if flown else float("nan"),
            "gcs_exit": status,
            "slot_time_s": summary.slot_time_s,
            "end_reason": summary.end_reason,
            "missed_deadlines": summary.missed_deadlines,
        },
        "mode": "realtime" if args.realtime else "lockstep",
    }
    print(f"in-process loop: {base_slots} slots in {base_wall:.2f} s = {out['in_process']['speedup']:.1f}x real time")
    print(
        f"networked SITL ({out['mode']}): {flown} slots in {wall:.2f} s = {out['sitl']['speedup']:.1f}x real time; "
        f"GCS slot time p50 {summary.slot_time_s['p50'] * 1e3:.2f} ms, p99 {summary.slot_time_s['p99'] * 1e3:.2f} ms"
    )
    if args.realtime:
        print(f"missed slot deadlines: {summary.missed_deadlines} of {summary.slots}")
    if args.json:
        write_json(args.json, out)
    return 0
