"""``lawn-swipt stress``: plan and fly a random scenario corpus, print its safety figures (issue 15).

Scenarios ``--seed-start S`` .. ``S + N - 1`` of ``lawn-swipt scenario random``, each planned
once and flown for ``--seeds M`` flight seeds (wind and decode draws) over each ``--link`` in
process (``track``'s loop), the first ``--sitl K`` planned ones also as lockstep SITL runs
(``run``'s launcher). The logic is :mod:`lawn_swipt.stress`, the table :mod:`lawn_swipt.stress_table`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lawn_swipt.stress import ScenarioResult

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "stress",
        help="plan and fly a random scenario corpus; NFZ entries, arrival, clearance, duration",
        description="Generate scenarios with `scenario random`, plan each and fly it in process (and "
        "optionally as SITL runs); print references into an NFZ, flown and hold entries, the arrival rate, "
        "the clearance distribution and the reference duration against the straight-line time, naming "
        "every entry, miss and refused scenario.",
    )
    p.add_argument("--scenarios", type=int, default=20, metavar="N", help="corpus size (default 20)")
    p.add_argument("--seed-start", type=int, default=0, metavar="S", help="first scenario seed (default 0)")
    p.add_argument("--seeds", type=int, default=1, metavar="M", help="flight seeds per scenario (default 1)")
    p.add_argument(
        "--link",
        choices=("lossless", "lossy", "both"),
        default="both",
        help="lossless (perfect delivery; SITL: block error target 1e-9) or lossy (the scenario's "
        "link, target 1e-3) or both (default)",
    )
    p.add_argument(
        "--loss",
        type=float,
        default=None,
        metavar="P",
        help="in-process lossy link: lose each command with probability P instead of the scenario's "
        "block error target (e.g. 0.05, a harsher stand-in); SITL runs always draw from the FBL model",
    )
    p.add_argument("--controller", choices=("mpc", "lqr", "pid"), default="mpc", help="controller (default mpc)")
    p.add_argument("--sitl", type=int, default=0, metavar="K", help="also fly the first K planned scenarios as SITL")
    p.add_argument("--sitl-scheme", default="exact", help="beamforming scheme of the SITL runs (default exact)")
    p.add_argument(
        "--sitl-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="keep the SITL run directories here (default: a temporary directory, removed)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="processes for the in-process flights (default: the CPUs this process may use)",
    )
    p.add_argument("--json", default=None, metavar="FILE", help="write the per-scenario results as JSON")
    p.add_argument(
        "--table-from",
        nargs="+",
        default=None,
        metavar="FILE",
        help="fly nothing: print the table of results earlier --json runs wrote (several: one corpus)",
    )
    p.set_defaults(func=_stress)


def _stress(args: argparse.Namespace) -> int:
    import tempfile

    from tqdm import tqdm

    from lawn_swipt.errors import UsageError
    from lawn_swipt.signals import stop_on_signals
    from lawn_swipt.stress import LINKS, StressOptions, run_corpus
    from lawn_swipt.stress_table import format_table

    if args.table_from:
        return _table_from(args.table_from)
    for name, value, low in (("--scenarios", args.scenarios, 1), ("--seeds", args.seeds, 1)):
        if value < low:
            raise UsageError(f"{name} must be >= {low}, got {value}")
    for name, value in (("--seed-start", args.seed_start), ("--sitl", args.sitl)):
        if value < 0:
            raise UsageError(f"{name} must be >= 0, got {value}")
    if args.loss is not None and not 0.0 < args.loss < 1.0:
        raise UsageError(f"--loss must be in (0, 1), got {args.loss:g}")
    workers = len(os.sched_getaffinity(0)) if args.workers is None else args.workers
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if args.sitl_dir is not None and args.sitl_dir.exists() and not args.sitl_dir.is_dir():
        raise UsageError(f"--sitl-dir {args.sitl_dir} is a file, not a directory")
    options = StressOptions(
        scenarios=args.scenarios,
        seed_start=args.seed_start,
        flight_seeds=args.seeds,
        links=LINKS if args.link == "both" else (args.link,),
        controller=args.controller,
        sitl=args.sitl,
        sitl_scheme=args.sitl_scheme,
        workers=workers,
        loss=args.loss,
    )
    total = args.scenarios + min(args.sitl, args.scenarios)
    last = args.seed_start + args.scenarios - 1
    title = (
        f"corpus: scenario seeds {args.seed_start}..{last}, flight seeds 0..{args.seeds - 1}, controller "
        f"{args.controller}, links {', '.join(options.links)}"
        + (f" (lossy in process: {args.loss:g} of commands lost)" if args.loss is not None else "")
        + (f", SITL on the first {args.sitl} planned ({args.sitl_scheme})" if args.sitl else "")
    )
    with (
        stop_on_signals(),
        tempfile.TemporaryDirectory(prefix="lawn-stress-") as tmp,
        tqdm(total=total, desc="stress", unit="scenario", file=sys.stderr, disable=None) as bar,
    ):
        sitl_dir = args.sitl_dir if args.sitl_dir is not None else Path(tmp)
        so_far: dict[int, ScenarioResult] = {}

        def progress(result: ScenarioResult) -> None:
            """Count it, and keep the results so far in --json (an interrupted corpus keeps what it flew)."""
            bar.update(1)
            so_far[result.seed] = result
            if args.json:
                _write(args.json, title, [so_far[k] for k in sorted(so_far)], complete=False)

        results = run_corpus(options, sitl_dir, progress)
    print(format_table(results, title))
    if args.json:
        _write(args.json, title, results, complete=True)
        print(f"wrote {args.json}")
    return 0


def _write(path: str, title: str, results: list[ScenarioResult], complete: bool) -> None:
    """The --json file, replaced atomically (a reader never sees half of one)."""
    from lawn_swipt.cli.common import write_json

    tmp = Path(path).with_name(Path(path).name + ".tmp")
    write_json(tmp, {"title": title, "complete": complete, "scenarios": [r.as_dict() for r in results]})
    os.replace(tmp, path)


def _table_from(paths: list[str]) -> int:
    """Print the table of saved results (one corpus from several files, in seed order)."""
    import json

    from lawn_swipt.errors import UsageError
    from lawn_swipt.stress import ScenarioResult
    from lawn_swipt.stress_table import format_table

    titles, results = [], []
    for path in paths:
        try:
            payload = json.loads(Path(path).read_text("utf-8"))
            results += [ScenarioResult.from_dict(row) for row in payload["scenarios"]]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UsageError(f"{path}: not a `lawn-swipt stress --json` file ({exc})") from exc
        partial = "" if payload.get("complete", True) else f" (interrupted: {len(payload['scenarios'])} flown)"
        titles.append(str(payload.get("title", path)) + partial)
    seeds = [r.seed for r in results]
    if len(set(seeds)) != len(seeds):
        raise UsageError("the files repeat a scenario seed: they are not one corpus")
    results.sort(key=lambda r: r.seed)
    print(format_table(results, "\n".join(titles)))
    return 0
