"""``wgbench monitor``, ``record`` and ``status``: listen to any python-can bus."""

from __future__ import annotations

import argparse
from pathlib import Path

from harness.cli.args import BusOptions, add_bus_arguments, positive_float


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``monitor``, ``record`` and ``status``."""
    help_text = "live decoded view of the latest value of every signal (any python-can bus)"
    p = subparsers.add_parser("monitor", help=help_text, description=help_text)
    add_bus_arguments(p)
    p.add_argument("--duration", type=positive_float, help="listen this many seconds, print the table once, exit")
    p.add_argument("--once", action="store_true", help="listen 0.5 s (five cycles of the slowest message), print once")
    p.set_defaults(handler=_monitor)

    help_text = "record every frame on the bus to a file (flushed and closed on Ctrl-C/SIGTERM)"
    p = subparsers.add_parser("record", help=help_text, description=help_text)
    p.add_argument("path", type=Path, help="output file; format by extension (.log candump, .asc, .blf, .csv, ...)")
    add_bus_arguments(p)
    p.add_argument("--duration", type=positive_float, help="stop after this many seconds (default: Ctrl-C / SIGTERM)")
    p.set_defaults(handler=_record)

    help_text = "loop and receive statistics of the running nodes, read from the bus"
    p = subparsers.add_parser("status", help=help_text, description=help_text)
    add_bus_arguments(p)
    p.add_argument("--duration", type=positive_float, default=0.6, help="seconds to listen (default 0.6)")
    p.set_defaults(handler=_status)


def _monitor(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import monitor

    bus = BusOptions.from_namespace(args)
    duration = 0.5 if args.once else args.duration
    monitor(bus.spec, duration_s=duration, allow_lan_multicast=bus.allow_lan_multicast)
    return 0


def _record(args: argparse.Namespace) -> int:
    from harness.realtime.capture import record
    from harness.realtime.procs import die_with_parent

    bus = BusOptions.from_namespace(args)
    die_with_parent()
    stats = record(args.path, bus.spec, duration_s=args.duration, allow_lan_multicast=bus.allow_lan_multicast)
    notes = [f"{stats.bad} undecodable"] if stats.bad else []
    notes += [f"{stats.not_recorded} not recordable, left out"] if stats.not_recorded else []
    print(f"record: {stats.frames} frames to {args.path}" + (f" ({', '.join(notes)})" if notes else ""))
    return 0


def _status(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import status

    bus = BusOptions.from_namespace(args)
    print(status(bus.spec, duration_s=args.duration, allow_lan_multicast=bus.allow_lan_multicast))
    return 0
