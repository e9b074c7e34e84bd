"""``lawn-swipt keygen``: make a 32-byte MAVLink 2 signing key (hex, mode 0600)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "keygen",
        help="make a MAVLink 2 signing key (32 random bytes as hex, mode 0600)",
        description="Write a fresh signing key for `lawn-swipt run --key-file` (or "
        "LAWN_SWIPT_KEY_FILE). Without -o the hex key goes to stdout, e.g. to "
        "export LAWN_SWIPT_KEY. Never put the key in a scenario file.",
    )
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE", help="write the key here (mode 0600)")
    p.add_argument("--force", action="store_true", help="overwrite an existing FILE")
    p.set_defaults(func=_keygen)


def _keygen(args: argparse.Namespace) -> int:
    from protocol.keys import generate_key, write_key_file

    key = generate_key()
    if args.output is None:
        sys.stdout.write(key.hex() + "\n")
        return 0
    path = write_key_file(args.output, key, overwrite=args.force)
    print(
        f"signing key written to {path} (mode 0600); use --key-file {path} or LAWN_SWIPT_KEY_FILE={path}",
        file=sys.stderr,
    )
    return 0
