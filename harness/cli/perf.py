"""``wgbench perf``: the benchmarks (simulated time; ``--realtime``; ``--floor``); ``wgbench soak``."""

from __future__ import annotations

import argparse
from typing import Any

from harness.cli.args import (
    BusOptions,
    add_bus_arguments,
    add_output_arguments,
    add_scheduling_arguments,
    add_seed_argument,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    scheduling_from_namespace,
)
from harness.runtime.rtclock import DEFAULT_HOLD_S, DEFAULT_SLICE_S, Scheduling


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``perf`` and ``soak``."""
    help_text = "benchmark: real-time factor of the simulated-time bench (--realtime: real-time bench)"
    p = subparsers.add_parser("perf", help=help_text, description=help_text)
    p.add_argument("--seconds", type=positive_float, default=10.0, help="simulated seconds per run (default 10)")
    p.add_argument(
        "--repeat",
        type=positive_int,
        default=None,
        help="runs; the best and the median are reported (default 3; with --realtime 1, and more runs add "
        "their median and range)",
    )
    p.add_argument(
        "--interface",
        default="wgsim",
        choices=["wgsim", "virtual"],
        help="python-can interface for the in-process bus (default wgsim)",
    )
    p.add_argument(
        "--peer",
        action="store_true",
        help="instead: the bench beside python-control's bare loop of the same plant (optional dependency "
        "control), alternating, best of --repeat; prints both real-time factors and their ratio",
    )
    p.add_argument(
        "--startup",
        action="store_true",
        help="instead: how long wgbench commands take to start (a new process each, best of --repeat)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="instead: emulator and ECU as processes on a real bus (udp_multicast on lo unless --bus), "
        "--seconds of wall time; prints lateness, CPU, lost frames, command->feedback latency",
    )
    p.add_argument(
        "--floor",
        action="store_true",
        help="instead: what a 1 kHz node costs on --bus before it computes anything (wake-up, one frame "
        "sent, a poll), --seconds per stage",
    )
    add_bus_arguments(
        p,
        help_text="with --realtime/--floor: python-can bus (default udp_multicast:239.74.71.1)",
        lan_multicast=False,
    )
    add_seed_argument(p, 1, "with --realtime: unit serial (default 1)")
    add_scheduling_arguments(
        p,
        spin_default_s=0.0,
        help_text={
            "spin_us": "with --realtime: nodes' busy-wait per tick (us)",
            "rt_priority": "with --realtime: run the nodes SCHED_FIFO at this priority",
            "slice_us": f"with --realtime: the nodes' fair-scheduler slice in us (default "
            f"{DEFAULT_SLICE_S * 1e6:g}; 0: the kernel's default)",
            "loop_every_ms": f"with --realtime/--floor: the nodes give their event loop a turn every this many "
            f"ms of ticks (default {DEFAULT_HOLD_S * 1e3:g}; 0: after every tick)",
        },
    )
    add_output_arguments(p)
    # every command of the parser (the start-up benchmark times each one's --help), read when it runs
    p.set_defaults(handler=_perf, commands=lambda: list(subparsers.choices))

    help_text = (
        "benchmark: the real-time bench for MINUTES beside LOAD busy-loop processes; prints confirmed and "
        "pending DTCs, safe-state entries, the largest gaps, frames lost; exit 3 on a confirmed DTC or a safe state"
    )
    p = subparsers.add_parser("soak", help=help_text, description=help_text)
    p.add_argument("--minutes", type=positive_float, default=10.0, help="how long to run (default 10)")
    p.add_argument("--load", type=non_negative_int, default=1, help="busy-loop processes beside the bench (default 1)")
    p.add_argument(
        "--spawn-every",
        type=non_negative_float,
        default=30.0,
        metavar="S",
        help="start a short-lived process (wgbench scenarios) every S seconds (default 30; 0: never)",
    )
    add_bus_arguments(p, help_text="python-can bus (default udp_multicast:239.74.71.1 on lo)", lan_multicast=False)
    add_seed_argument(p, 1, "unit serial (default 1)")
    add_scheduling_arguments(p, spin_default_s=0.0, help_text={"spin_us": "the nodes' busy-wait per tick (us)"})
    p.set_defaults(handler=_soak)


def _soak(args: argparse.Namespace) -> int:
    from harness.perf.soak import run_soak

    bus = BusOptions.from_namespace(args)
    return run_soak(
        args.minutes, args.load, bus.spec, args.seed, scheduling_from_namespace(args), spawn_every_s=args.spawn_every
    )


def _perf(args: argparse.Namespace) -> int:
    bus = BusOptions.from_namespace(args)
    sched = scheduling_from_namespace(args)
    if args.json:
        from harness.cli.results import document, emit

        emit(document("perf", **_perf_json(args, bus, sched)))
        return 0
    if args.peer:
        from harness.perf.peer import print_peer_perf

        print_peer_perf(args.seconds, 5 if args.repeat is None else args.repeat)
        return 0
    if args.startup:
        from harness.perf.startup import print_startup_perf

        print_startup_perf(3 if args.repeat is None else args.repeat, args.commands())
        return 0
    if args.floor:
        from harness.perf.floor import print_floor

        print_floor(args.seconds, bus.spec, sched.rt_priority, slice_s=sched.slice_s, hold_s=sched.hold_s)
        return 0
    if args.realtime:
        from harness.perf.realtime import print_realtime_perf

        print_realtime_perf(
            args.seconds,
            bus.spec,
            args.seed,
            sched.spin_s,
            sched.rt_priority,
            slice_s=sched.slice_s,
            hold_s=sched.hold_s,
            repeat=1 if args.repeat is None else args.repeat,
        )
        return 0
    from harness.perf.sim import print_sim_perf

    print_sim_perf(args.seconds, 3 if args.repeat is None else args.repeat, args.interface)
    return 0


def _perf_json(args: argparse.Namespace, bus: BusOptions, sched: Scheduling) -> dict[str, Any]:
    """The ``perf`` document's keys: ``mode`` and the figures of that mode (the others null)."""
    out: dict[str, Any] = {"mode": "sim", "sim": None, "realtime": None, "floor": None, "peer": None, "startup": None}
    if args.peer:
        from harness.perf.peer import peer_perf

        out.update(mode="peer", peer=peer_perf(args.seconds, 5 if args.repeat is None else args.repeat))
    elif args.startup:
        from harness.perf.startup import startup_perf

        out.update(mode="startup", startup=startup_perf(3 if args.repeat is None else args.repeat, args.commands()))
    elif args.floor:
        from dataclasses import asdict

        from harness.perf.floor import floor_stages

        spec, sched_text, stages = floor_stages(
            args.seconds, bus.spec, sched.rt_priority, slice_s=sched.slice_s, hold_s=sched.hold_s
        )
        out.update(mode="floor", floor={name: asdict(st) for name, st in stages.items()}, bus=spec, sched=sched_text)
    elif args.realtime:
        from harness.cli.results import stdout_to_stderr
        from harness.perf.realtime import realtime_runs, run_json

        with stdout_to_stderr():  # the node processes' exit reports
            runs = realtime_runs(
                args.seconds,
                bus.spec,
                args.seed,
                sched.spin_s,
                sched.rt_priority,
                slice_s=sched.slice_s,
                hold_s=sched.hold_s,
                repeat=1 if args.repeat is None else args.repeat,
            )
        out.update(mode="realtime", realtime=[run_json(r) for r in runs])
    else:
        from harness.perf.sim import sim_perf

        out["sim"] = sim_perf(args.seconds, 3 if args.repeat is None else args.repeat, args.interface)
    return out
