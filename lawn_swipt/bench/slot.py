"""``lawn-swipt bench slot``: per-slot optimiser speed, warm-started along the default flight.

A target of ``lawn_swipt.cli.bench_cmd`` (``NAME``, ``HELP``, ``add_arguments``, ``run``); the
measurement itself is :func:`bench_slots`, callable on its own.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

__all__ = ["HELP", "NAME", "add_arguments", "bench_slots", "run"]

NAME = "slot"
HELP = "per-slot beamforming/PS solve: exact (warm, to convergence) beside the paper's Algorithm 2"


def bench_slots(n_uas: int, n_antennas: int, n_slots: int, scheme: str = "exact", seed: int = 7) -> np.ndarray:
    """Wall times (s) of ``n_slots`` consecutive warm-started slots along a straight flight."""
    from gcs_bs.beamforming import SlotOptimiser, SlotRequest
    from protocol.link import required_rate
    from protocol.mavlink import command_frame_bits
    from protocol.scenario_load import load_scenario, with_overrides
    from protocol.seeding import tool_rng

    sc = with_overrides(load_scenario(), {"base_station.n_antennas": n_antennas})
    rng = tool_rng(seed)
    start = rng.uniform(0, 500, size=(n_uas, 2))
    heading = rng.uniform(0, 2 * np.pi, size=n_uas)
    vel = 10.0 * np.column_stack([np.cos(heading), np.sin(heading)])
    # R_req = D/l over K streams sharing the array is only jointly feasible for few UAS;
    # the large cases use the SE floor alone so every UAS is served (what is timed is the SDP).
    frame = command_frame_bits(False) if n_uas <= 3 else 0
    rate = required_rate(0.0, frame, sc.link.blocklength, 0.2 if n_uas > 3 else sc.link.se_threshold_bps_hz)
    opt = SlotOptimiser(sc.base_station, sc.link)
    fleet = [sc.uas[i % len(sc.uas)].id for i in range(n_uas)]  # beyond the scenario's UAS: copies of them
    prev, times = None, []
    for n in range(n_slots):
        pos = np.clip(start + vel * n * sc.control.dt_s, 0, 500)
        req = SlotRequest.for_scenario(sc, pos, rate, uas_ids=fleet)
        t0 = time.perf_counter()
        prev = opt.solve(req, scheme, previous=prev, rng=rng)
        times.append(time.perf_counter() - t0)
    return np.array(times)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--slots", type=int, default=40, help="slots per case (default 40)")
    parser.add_argument("--paper-slots", type=int, default=5, help="slots of the paper scheme (default 5)")
    parser.add_argument("--no-large", action="store_true", help="skip K=8/Nt=16 and K=16/Nt=32")


def run(args: argparse.Namespace) -> int:
    import warnings

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    cases = [(3, 6)] + ([] if args.no_large else [(8, 16), (16, 32)])
    print(f"{'case':>14} {'scheme':>7} {'slots':>5} {'median_ms':>10} {'p90_ms':>8}  goal")
    for k, nt in cases:
        t = bench_slots(k, nt, args.slots)[1:]  # the first slot builds the solver
        goal = "5 ms" if k == 3 else "100 ms"
        print(
            f"{f'K={k} Nt={nt}':>14} {'exact':>7} {t.size:>5} {np.median(t) * 1e3:>10.2f} "
            f"{np.percentile(t, 90) * 1e3:>8.2f}  {goal}"
        )
        if k == 3:
            p = bench_slots(k, nt, args.paper_slots, scheme="paper")
            print(
                f"{f'K={k} Nt={nt}':>14} {'paper':>7} {p.size:>5} {np.median(p) * 1e3:>10.2f} "
                f"{np.percentile(p, 90) * 1e3:>8.2f}  (cvxpy rebuilt each iteration)"
            )
    return 0
