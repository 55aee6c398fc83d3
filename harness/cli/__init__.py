"""``wgbench``: the bench's command line.

Each command group is one module of this package with an
``add_subparser(subparsers)`` that adds its commands and sets their
handlers; :data:`SUBPARSERS` lists them, in the order of ``wgbench --help``.
The shared argument groups and the number checks are in
:mod:`harness.cli.args`.  Handlers import what they run when they run, so
``wgbench --help`` stays quick.  Bench errors print one line and exit 1;
Ctrl-C and programming errors are not caught here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from dbc.errors import BenchError

SUBPARSERS = ("scenarios", "perf", "identify", "faults", "fuzz", "nodes", "listen", "busload")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command of every group in :data:`SUBPARSERS`."""
    parser = argparse.ArgumentParser(prog="wgbench", description="Wastegate position-control CAN bench")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBPARSERS:
        importlib.import_module(f"{__name__}.{name}").add_subparser(subparsers)
    return parser


def command_names() -> list[str]:
    """Every command, in the order of ``wgbench --help``."""
    parser = build_parser()
    (subparsers,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return list(subparsers.choices)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wgbench`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BenchError as err:
        print(f"wgbench {args.command}: error: {err}", file=sys.stderr)
        return 1
