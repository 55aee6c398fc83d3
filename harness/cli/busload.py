"""``wgbench busload``: the bus load the DBC's cycle times imply."""

from __future__ import annotations

import argparse

from harness.cli.args import add_output_arguments, positive_int


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``busload``."""
    help_text = "bus load the DBC's cycle times imply, nominal and with worst-case bit stuffing"
    p = subparsers.add_parser("busload", help=help_text, description=help_text)
    p.add_argument("--bitrate", type=positive_int, help="bit/s (default: the DBC's Baudrate, 500000)")
    p.add_argument("--secoc", action="store_true", help="with a key (--key): secured PDUs with their MAC bytes")
    add_output_arguments(p)
    p.set_defaults(handler=_busload)


def _busload(args: argparse.Namespace) -> int:
    from harness.analysis.busload import bus_load, format_bus_load

    load = bus_load(bitrate=args.bitrate, secoc=args.secoc)
    if args.json:
        from harness.cli.results import busload_json, emit

        emit(busload_json(load))
    else:
        print(format_bus_load(load))
    return 0
