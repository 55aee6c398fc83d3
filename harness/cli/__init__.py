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
from harness import native

SUBPARSERS = ("scenarios", "perf", "identify", "faults", "fuzz", "nodes", "listen", "busload", "uds")


class _VersionAction(argparse.Action):
    """``--version``: print ``wgbench <version>`` (the installed distribution's) and exit."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="print the version and exit")

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[object] | None,
        option_string: str | None = None,
    ) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            text = version("wastegate-bench")
        except PackageNotFoundError:
            parser.exit(1, f"{parser.prog}: error: the wastegate-bench distribution is not installed\n")
        print(f"{parser.prog} {text}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command of every group in :data:`SUBPARSERS`."""
    parser = argparse.ArgumentParser(prog="wgbench", description="Wastegate position-control CAN bench")
    parser.add_argument("--version", action=_VersionAction)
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
    native.activate()
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BenchError as err:
        print(f"wgbench {args.command}: error: {err}", file=sys.stderr)
        return 1
