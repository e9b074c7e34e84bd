"""Plan the random scenario corpus and say, per seed, how each reference fares (issue 15 input).

    python scripts/corpus_plan.py --seeds 200 [--first 0] [--json OUT]

For every seed: the generated classes, whether ``plan_references`` raised (and its line), and
per UAS whether it arrived, its minimum clearance to the zones (physical radius; the margin is
5 m) and its duration against the straight-line time at cruise speed.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter

import numpy as np

from gcs_bs.errors import GcsUserError
from gcs_bs.planner import min_clearance, plan_references
from protocol.scenario_random import RandomScenarioOptions, generate_scenario


def _one(seed: int) -> dict:
    gen = generate_scenario(RandomScenarioOptions(seed=seed))
    s = gen.scenario
    row: dict = {"seed": seed, "classes": list(gen.classes), "n_uas": len(s.uas), "n_nfz": len(s.nfz)}
    try:
        refs = plan_references(s)
    except GcsUserError as exc:
        row["error"] = str(exc)
        return row
    margin = min((z.margin_m for z in s.nfz), default=0.0)
    uas = []
    for k, ref in enumerate(refs.values()):
        per_zone = min_clearance(ref, s)
        clear = min(per_zone.values(), default=math.inf)
        vehicle = s.uas_by_id(ref.uas_id)
        straight = math.dist(vehicle.start_m, vehicle.destination_m) / s.stream.cruise_speed_mps
        row_u = {
            "id": ref.uas_id,
            "note": gen.uas_notes[k],
            "arrived": bool(ref.arrived),
            "min_clearance_m": clear,
            "duration_s": ref.duration_s,
            "straight_s": straight,
            "end_distance_m": math.dist(tuple(ref.state[-1, :2]), vehicle.destination_m),
            # time spent below half the cruise speed outside the arrival radius: stagnation
            "slow_s": float(
                np.sum((ref.state[:, 3] < 0.5 * s.stream.cruise_speed_mps) & ~s.has_arrived(vehicle, ref.state[:, :2]))
                * s.control.dt_s
            ),
        }
        if per_zone:
            name = min(per_zone, key=per_zone.__getitem__)
            m = s.nfz_set.names.index(name)
            c = s.nfz_set.clearance_m(ref.state[:, :2], ref.t_s)[:, m]
            row_u["worst_zone"] = name
            row_u["worst_zone_note"] = gen.nfz_notes[m]
            row_u["worst_t_s"] = float(ref.t_s[int(np.argmin(c))])
        uas.append(row_u)
    row["uas"] = uas
    row["min_clearance_m"] = min(u["min_clearance_m"] for u in uas)
    row["margin_m"] = margin
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--json", default=None)
    parser.add_argument("--only", type=int, nargs="+", default=None, help="just these seeds")
    args = parser.parse_args()
    seeds = args.only if args.only is not None else range(args.first, args.first + args.seeds)
    rows = [_one(seed) for seed in seeds]
    kinds: dict[str, list[int]] = {}
    for row in rows:
        found = []
        if "error" in row:
            found.append("planner error")
        else:
            if any(not u["arrived"] for u in row["uas"]):
                found.append("not arrived")
            if row["min_clearance_m"] < 0.0:
                found.append("enters a zone")
            elif row["min_clearance_m"] < row["margin_m"]:
                found.append("enters a margin")
            if any(u["duration_s"] > 2.0 * u["straight_s"] + 10.0 for u in row["uas"] if u["arrived"]):
                found.append("slow (> 2 x straight + 10 s)")
        row["kinds"] = found
        for kind in found:
            kinds.setdefault(kind, []).append(row["seed"])
    ok = [r for r in rows if not r["kinds"]]
    classes = Counter(c for r in rows for c in r["classes"])
    print(f"{len(rows)} seeds; clean (planned, all arrived, clearance >= margin, none slow): {len(ok)}")
    print("classes: " + ", ".join(f"{c} {n}" for c, n in sorted(classes.items())))
    planned = [r for r in rows if "error" not in r]
    if planned:
        worst = min(planned, key=lambda r: r["min_clearance_m"])
        print(f"min clearance over planned seeds: {worst['min_clearance_m']:.2f} m (seed {worst['seed']})")
    for kind, seeds in kinds.items():
        print(f"{kind}: {len(seeds)} seeds: {' '.join(map(str, seeds))}")
    for row in rows:
        if "error" in row:
            print(f"seed {row['seed']}: {row['error']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
