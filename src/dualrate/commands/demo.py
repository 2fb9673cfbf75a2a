"""``dualrate demo``: the main job of ``make demo``."""

from __future__ import annotations

import argparse
from typing import Any

from dualrate.cli import main as cli_main


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo", help="run the paper scenario with all four strategies and print the summary"
    )
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return cli_main(["simulate", "--scenario", "paper", "--strategy", "all", "--out", args.out])
