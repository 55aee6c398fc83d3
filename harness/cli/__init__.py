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
import signal
import sys
from collections.abc import Sequence
from types import FrameType

from dbc.errors import BenchError
from harness import native
from harness.buses import logformats

SUBPARSERS = (
    "scenarios",
    "perf",
    "identify",
    "faults",
    "sweep",
    "fuzz",
    "nodes",
    "send",
    "listen",
    "busload",
    "uds",
    "schema",
)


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


# the commands that run until SIGINT/SIGTERM and install their own handlers once set up
STOPPED_BY_SIGNAL = frozenset({"emulator", "ecu", "demand", "bench", "monitor", "record", "status", "uds"})
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _EarlyStop(BaseException):  # not an Exception: no ``except Exception`` may swallow it
    """SIGINT/SIGTERM before the command's own handlers were installed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _early_stop(signum: int, frame: FrameType | None) -> None:
    raise _EarlyStop(signum)


def _stop_early_on_signals() -> None:
    """For a command that stops on a signal: a signal before its own handlers are in place ends it cleanly.

    A supervisor (:mod:`harness.realtime.procs`) starts children with SIGINT/SIGTERM
    blocked, so that one sent while the interpreter starts stays pending; here the
    handler is installed and the signals unblocked (a pending one is handled at
    once).  Once the command installs its own handlers (``serve_node``,
    ``stop_on_signals``), those take over.
    """
    for sig in _STOP_SIGNALS:
        signal.signal(sig, _early_stop)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wgbench`` console script."""
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in words if not a.startswith("-")), None)
    if argv is not None or command not in STOPPED_BY_SIGNAL:
        return _main(words)
    try:
        _stop_early_on_signals()
        return _main(words)
    except _EarlyStop as stop:
        print(f"wgbench {command}: stopped by {stop} before it was running", file=sys.stderr)
        return 0


def _main(argv: Sequence[str]) -> int:
    native.single_threaded_blas()  # before numpy loads: small matrices, and cores shared with the other processes
    logformats.defer_mf4()  # asammdf (and pandas) only for a command that opens an .mf4
    native.activate()
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BenchError as err:
        print(f"wgbench {args.command}: error: {err}", file=sys.stderr)
        return 1
