"""Fly the random scenario corpus in-process and report flown NFZ entries (issue 15, deliverable 3).

    python scripts/keepout_corpus.py [--seeds 60] [--first 0] [--controller mpc] [--loss 0.05]
                                     [--workers 1] [--json OUT] [--only N ...]

For every seed: plan the scenario's references (``plan_references``), then fly them with
the controller twice, over a lossless link (``lawn_swipt.loop.fly``: every command
delivered) and over a lossy one (each slot's command lost with probability ``--loss``,
independently, with the scenario's decode-failure policy, and the controller's memory
reset to what the vehicle flew, as ``gcs_bs.slot_decision.SlotDecider.absorb`` does). The
default link's block error target is 1e-3 a slot; 5 % is a deliberately harsher stand-in.
Per flight: the deepest entry into any NFZ (clearance from the physical radius < 0),
arrival, the minimum clearance and the RMSE. Seeds the generator or planner refuse are
listed as such (8 and 38 by design).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gcs_bs.control import make_controller
from gcs_bs.errors import GcsUserError
from gcs_bs.planner import Reference, plan_references
from lawn_swipt.loop import GRACE_S, ControllerSpec, fly
from protocol.errors import ProtocolUserError
from protocol.scenario import Scenario
from protocol.scenario_random import RandomScenarioOptions, generate_scenario
from protocol.seeding import wind_rng
from uas_sim.dynamics import truth_model_for


def fly_lossy(
    scenario: Scenario, refs: dict[int, Reference], kind: str, loss: float, seed: int
) -> list[dict[str, float | bool | int]]:
    """Fly every UAS with iid command losses of probability ``loss`` (hold or zero on a loss)."""
    dt = scenario.control.dt_s
    hold = scenario.link.decode_failure_policy == "hold"
    out = []
    for k in sorted(refs):
        ref = refs[k]
        ctrl = make_controller(kind, scenario)
        veh = truth_model_for(scenario, ref.state[0], wind_rng(scenario.seed, k, 0))
        drops = np.random.default_rng([seed, k, 99])
        uas = scenario.uas_by_id(k)
        applied = np.zeros(2)
        xs, arrived, lost = [], False, 0
        for n in range(len(ref) + int(math.ceil(GRACE_S / dt))):
            state = veh.state
            xs.append(state)
            if bool(scenario.has_arrived(uas, state[:2])) and n >= len(ref) - 1:
                arrived = True
                break
            cmd = ctrl.step(veh.observed_state(), n, ref)
            if drops.random() < loss:
                lost += 1
                applied = applied if hold else np.zeros(2)
                ctrl.reset(applied)
            else:
                applied = np.asarray(cmd.u, float)
            veh.step(applied, dt)
        x = np.array(xs)
        t = np.arange(x.shape[0]) * dt
        clear = scenario.nfz_set.min_clearance_m(x[:, :2], t)
        ref_xy = np.array([ref.state_at(n)[:2] for n in range(x.shape[0])])
        out.append(
            {
                "id": k,
                "min_clearance_m": min(clear.values(), default=math.inf),
                "arrived": arrived,
                "rmse_m": float(np.sqrt(np.mean(np.sum((x[:, :2] - ref_xy) ** 2, axis=1)))),
                "lost": lost,
            }
        )
    return out


def _one(seed: int, kind: str, loss: float) -> dict:
    row: dict = {"seed": seed}
    t0 = time.perf_counter()
    try:
        gen = generate_scenario(RandomScenarioOptions(seed=seed))
        s = gen.scenario
        refs = plan_references(s)
    except (ProtocolUserError, GcsUserError) as exc:
        row["refused"] = str(exc)
        return row
    row["classes"] = list(gen.classes)
    res = fly(s, refs, ControllerSpec(kind))
    row["lossless"] = [
        {"id": t.uas_id, "min_clearance_m": t.min_clearance_m, "arrived": t.arrived, "rmse_m": t.rmse_m}
        for t in res.tracks
    ]
    row["lossy"] = fly_lossy(s, refs, kind, loss, seed)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _summarise(rows: list[dict], link: str) -> str:
    flights = [(r["seed"], u) for r in rows if link in r for u in r[link]]
    entries = [(seed, u) for seed, u in flights if u["min_clearance_m"] < 0.0]
    missed = [(seed, u["id"]) for seed, u in flights if not u["arrived"]]
    clear = np.array([u["min_clearance_m"] for _, u in flights if math.isfinite(u["min_clearance_m"])])
    deepest = min((u["min_clearance_m"] for _, u in entries), default=0.0)
    worst = ", ".join(
        f"s{seed}/u{u['id']} {u['min_clearance_m']:.2f}"
        for seed, u in sorted(entries, key=lambda e: e[1]["min_clearance_m"])
    )
    rmse = np.array([u["rmse_m"] for _, u in flights])
    lines = [
        f"{link}: {len(flights)} flights, entries {len(entries)} (deepest {deepest:.2f} m), "
        f"arrived {len(flights) - len(missed)}/{len(flights)}, "
        f"min clearance min/p5/median {clear.min():.2f}/{np.percentile(clear, 5):.2f}/{np.median(clear):.2f} m, "
        f"RMSE median/max {np.median(rmse):.2f}/{rmse.max():.2f} m",
    ]
    if entries:
        lines.append(f"  entries: {worst}")
    if missed:
        lines.append(f"  not arrived: {', '.join(f's{a}/u{b}' for a, b in missed)}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=60)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--controller", default="mpc", choices=("mpc", "lqr", "pid"))
    parser.add_argument("--loss", type=float, default=0.05, help="command loss probability a slot (lossy link)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--only", type=int, nargs="+", default=None, help="just these seeds")
    args = parser.parse_args()
    seeds = list(args.only if args.only is not None else range(args.first, args.first + args.seeds))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(_one, seeds, [args.controller] * len(seeds), [args.loss] * len(seeds)))
    refused = [r["seed"] for r in rows if "refused" in r]
    print(f"{args.controller}: seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}), refused {refused}")
    for r in rows:
        if "refused" in r:
            continue
        bad = [
            f"{link}:u{u['id']} {u['min_clearance_m']:.2f}{'' if u['arrived'] else ' (no arrival)'}"
            for link in ("lossless", "lossy")
            for u in r[link]
            if u["min_clearance_m"] < 0 or not u["arrived"]
        ]
        if bad:
            print(f"  seed {r['seed']} {'+'.join(r['classes'])}: {'; '.join(bad)}")
    print(_summarise(rows, "lossless"))
    print(_summarise(rows, "lossy"))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
