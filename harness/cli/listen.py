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
    _add_key(p, "shows and counts the frames that fail")
    p.set_defaults(handler=_monitor)

    help_text = "record every frame on the bus to a file (flushed and closed on Ctrl-C/SIGTERM)"
    p = subparsers.add_parser("record", help=help_text, description=help_text)
    p.add_argument("path", type=Path, help="output file; format by extension (.log candump, .asc, .blf, .csv, ...)")
    add_bus_arguments(p)
    p.add_argument("--duration", type=positive_float, help="stop after this many seconds (default: Ctrl-C / SIGTERM)")
    _add_key(p, "records every frame all the same and prints the count that failed at the end")
    p.set_defaults(handler=_record)

    help_text = "loop and receive statistics of the running nodes, read from the bus"
    p = subparsers.add_parser("status", help=help_text, description=help_text)
    add_bus_arguments(p)
    p.add_argument("--duration", type=positive_float, default=0.6, help="seconds to listen (default 0.6)")
    p.set_defaults(handler=_status)


def _add_key(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--key",
        type=Path,
        help="the bench key (the nodes' --key file): verify the MACs of WG_Command, WG_Feedback, WG_Demand and "
        f"HIL_FaultInject (its HIL_FaultAuth) on this host's clock; {what}",
    )


def _key(args: argparse.Namespace) -> bytes | None:
    from dbc.secoc import load_key

    return load_key(args.key) if args.key is not None else None


def _monitor(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import monitor

    bus = BusOptions.from_namespace(args)
    duration = 0.5 if args.once else args.duration
    monitor(bus.spec, duration_s=duration, allow_lan_multicast=bus.allow_lan_multicast, key=_key(args))
    return 0


def _record(args: argparse.Namespace) -> int:
    from harness.realtime.capture import record
    from harness.realtime.procs import die_with_parent

    bus = BusOptions.from_namespace(args)
    key = _key(args)
    die_with_parent()
    stats = record(args.path, bus.spec, duration_s=args.duration, allow_lan_multicast=bus.allow_lan_multicast, key=key)
    notes = [f"{stats.bad} undecodable"] if stats.bad else []
    notes += [f"{stats.not_recorded} not recordable, left out"] if stats.not_recorded else []
    print(f"record: {stats.frames} frames to {args.path}" + (f" ({', '.join(notes)})" if notes else ""))
    if stats.mac is not None:
        print(f"record: {stats.mac.summary()}")
    return 0


def _status(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import status

    bus = BusOptions.from_namespace(args)
    print(status(bus.spec, duration_s=args.duration, allow_lan_multicast=bus.allow_lan_multicast))
    return 0
