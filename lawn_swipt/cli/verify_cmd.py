"""``lawn-swipt verify RUN_DIR``: recompute every logged GCS decision and list the slots that differ."""

from __future__ import annotations

import argparse
import json

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "verify",
        help="re-run the GCS decision code on a run's logged inputs; exit 1 if any slot differs",
        description="Rebuild the station's controllers and SlotOptimiser from the run's scenario, feed them the "
        "logged estimates, link-report outcomes and warm starts slot by slot, and compare with the "
        "logged decisions (u to 1e-6 m/s^2 absolute; alpha, SINR, rates and powers to 1e-6 relative; "
        "eps to 1e-4 relative). Exit 0 if all agree, 1 if any slot differs, 2 on unreadable input.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--limit", type=int, default=20, help="list at most N differing slots (default 20)")
    p.set_defaults(func=_verify)


def _verify(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from tqdm import tqdm

    from gcs_bs.verify import format_verify, verify_run

    with tqdm(total=0, unit="slot", desc="verifying", leave=False, disable=None) as bar:

        def progress(n: int, total: int) -> None:
            bar.total = total
            bar.update(n - bar.n)

        result = verify_run(args.run_dir, progress=progress)
    if args.json:
        print(json.dumps({**asdict(result), "ok": result.ok}, indent=2))
    else:
        print(format_verify(result, args.limit))
    return 0 if result.ok else 1
