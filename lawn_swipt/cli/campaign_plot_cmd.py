"""``lawn-swipt campaign plot DIR --out FIGDIR``: the paper's figures from a collected campaign table
(registered by :mod:`lawn_swipt.cli.campaign_cmd`; the figures: :mod:`lawn_swipt.campaign.figures`)."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register"]


def register(subparsers: Any) -> None:
    """Add ``plot DIR --out FIGDIR`` to the ``campaign`` command's subparsers."""
    p = subparsers.add_parser(
        "plot",
        help="the paper's Figs. 4-9 (PNG + CSV) from a collected campaign table, with 95 %% confidence intervals",
        description="Draw the figures a collected campaign table gives (track rows: Fig. 4; cold-start slot rows: "
        "Fig. 5; warm slot rows: Fig. 6, or Figs. 7-9 for a swept Pmax / Nt / SE threshold), every scheme on the "
        "same slots, harvest also compared at equal served sets; print each figure's numbers with their CIs.",
    )
    p.add_argument("dir", metavar="DIR", help="a campaign folder (after `campaign collect`) or a table file")
    p.add_argument(
        "--out", default=None, metavar="FIGDIR", help="where the figures go (default: figures/ beside the table)"
    )
    p.add_argument(
        "--reference",
        default="exact",
        metavar="SCHEME",
        help="the scheme the others are compared with at equal served sets (default exact)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resamples (default 0)")
    p.set_defaults(func=_plot)


def _plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lawn_swipt.campaign.figures import plot_campaign

    src = Path(args.dir)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / "figures"
    for result in plot_campaign(args.dir, out, seed=args.seed, reference=args.reference):
        if result.png.suffix == ".png":
            print(f"wrote {result.png} and {result.csv}")
        for line in result.lines:
            print(f"  {line}")
    return 0
