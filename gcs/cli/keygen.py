"""``droneshow keygen FILE``: write a new 32-byte MAVLink 2 signing key, readable by its owner only."""

from __future__ import annotations

import argparse
from pathlib import Path

from fleet.mavlink.signing import write_key


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="where to write the key (refuses to overwrite)")


def run(args: argparse.Namespace) -> int:
    write_key(args.file)
    print(f"keygen: wrote a 32-byte signing key to {args.file} (mode 0600)")
    return 0
