"""``wgbench`` commands that run the real-time bench's nodes as processes on a real bus.

``emulator``, ``ecu`` and ``demand`` run one node each; ``bench`` starts and
supervises emulator and ECU (and a recorder).  ``--bus interface:channel``
takes any python-can interface (``socketcan:vcan0``,
``udp_multicast:239.74.71.1``); without it python-can's own configuration is
used (see docs/realtime.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from harness.cli.args import (
    BusOptions,
    add_bus_arguments,
    add_scheduling_arguments,
    add_seed_argument,
    non_negative_float,
    percent,
    positive_float,
    scheduling_from_namespace,
)

if TYPE_CHECKING:
    from harness.realtime.process import NodeBuilder, Script


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``emulator``, ``ecu``, ``demand`` and ``bench``."""
    help_text = "real time: actuator + engine + sensor emulator on a CAN bus"
    p = subparsers.add_parser("emulator", help=help_text, description=help_text)
    _add_node_arguments(p)
    p.add_argument("--fault-injection", action="store_true", help="honour HIL_FaultInject requests")
    p.set_defaults(handler=_emulator)

    help_text = "real time: the wastegate position controller on a CAN bus (EOL calibration of --seed)"
    p = subparsers.add_parser("ecu", help=help_text, description=help_text)
    _add_node_arguments(p)
    p.set_defaults(handler=_ecu)

    help_text = "real time: play the vehicle side (position demand, engine speed, profiles)"
    p = subparsers.add_parser("demand", help=help_text, description=help_text)
    add_bus_arguments(p)
    _add_key(p)
    p.add_argument("position", type=percent, nargs="?", help="closed-loop position demand in %% (100 = closed)")
    p.add_argument("--profile", type=Path, help="time,demand,rpm[,throttle] steps (text/CSV or .json)")
    p.add_argument(
        "--rpm", type=non_negative_float, help="engine speed to request (default: leave the engine as it is)"
    )
    p.add_argument("--throttle", type=percent, default=25.0, help="throttle %% with --rpm or a profile (default 25)")
    p.add_argument(
        "--duration", type=positive_float, help="stop after this many seconds (default: Ctrl-C; profile: its end)"
    )
    p.add_argument(
        "--hold", type=non_negative_float, default=0.5, help="seconds to hold a profile's last step (default 0.5)"
    )
    add_scheduling_arguments(
        p, spin_default_s=0.0, help_text={"spin_us": "busy-wait before each 10 ms tick (default 0)"}
    )
    _add_stats_out(p)
    p.set_defaults(handler=_demand)

    help_text = "real time: start emulator and ECU as child processes and supervise them"
    p = subparsers.add_parser("bench", help=help_text, description=help_text)
    add_bus_arguments(p)
    _add_key(p)
    _add_actuator(p)
    add_seed_argument(p, None, "unit serial for emulator and ECU calibration; omitted: nominal unit")
    _add_files(p)
    p.add_argument("--fault-injection", action="store_true", help="the emulator honours HIL_FaultInject")
    p.add_argument("--record", type=Path, help="also record every frame to this file (.log/.asc/.blf/...)")
    p.add_argument("--grace", type=non_negative_float, default=3.0, help="seconds a child gets to stop before SIGKILL")
    add_scheduling_arguments(p, spin_default_s=None)
    p.set_defaults(handler=_bench)


def _add_actuator(p: argparse.ArgumentParser) -> None:
    p.add_argument("--actuator", default="electric", help="actuator type (default electric)")


def _add_stats_out(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stats-out", type=Path, help="write the exit statistics as JSON to this file")


def _add_files(p: argparse.ArgumentParser) -> None:
    from harness.cli.identify import add_calibration_argument, add_unit_argument

    add_unit_argument(p)
    add_calibration_argument(p)


def _add_key(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--key",
        type=Path,
        help="authenticate WG_Command, WG_Feedback and WG_Demand with this bench key "
        "(one line of 32/48/64 hex digits: AES-CMAC, dbc/secoc.py); every node of the bench needs it",
    )


def _key(args: argparse.Namespace) -> bytes | None:
    from dbc.secoc import load_key

    return load_key(args.key) if args.key is not None else None


def _add_node_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    _add_key(p)
    _add_actuator(p)
    add_seed_argument(p, None, "unit serial; omitted: the nominal unit")
    _add_files(p)
    add_scheduling_arguments(p)
    _add_stats_out(p)


def _serve(build: NodeBuilder, args: argparse.Namespace, script: Script | None = None) -> int:
    from harness.realtime.process import serve_node
    from harness.realtime.procs import die_with_parent
    from harness.runtime.rtclock import run_realtime

    bus = BusOptions.from_namespace(args)
    sched = scheduling_from_namespace(args)
    die_with_parent()
    run_realtime(
        lambda: serve_node(
            build,
            bus.spec,
            allow_lan_multicast=bus.allow_lan_multicast,
            spin_s=sched.spin_s,
            script=script,
            stats_out=args.stats_out,
            rt_priority=sched.rt_priority,
            slice_s=sched.slice_s,
            hold_s=sched.hold_s,
        )
    )
    return 0


def _emulator(args: argparse.Namespace) -> int:
    from harness.realtime.process import build_emulator

    return _serve(build_emulator(args.seed, args.actuator, args.fault_injection, unit=args.unit, key=_key(args)), args)


def _ecu(args: argparse.Namespace) -> int:
    from harness.realtime.process import build_ecu

    return _serve(
        build_ecu(args.seed, args.actuator, unit=args.unit, calibration=args.calibration, key=_key(args)), args
    )


def _demand(args: argparse.Namespace) -> int:
    from dbc.errors import ConfigError
    from harness.nodes.demand_profile import Step, load_profile
    from harness.realtime.process import build_vehicle, play

    key = _key(args)
    if (args.position is None) == (args.profile is None):
        raise ConfigError("give a position demand or --profile (one of them)")
    if args.profile is not None:
        steps = load_profile(args.profile)
        end = steps[-1].t_s + args.hold if args.duration is None else args.duration
    else:
        steps = [Step(0.0, args.position, args.rpm, args.throttle if args.rpm is not None else None)]
        end = args.duration
    return _serve(build_vehicle(key=key), args, lambda node: play(node, steps, args.throttle, end))


def _bench(args: argparse.Namespace) -> int:
    import asyncio

    from harness.realtime.procs import Child, supervise, wgbench_argv

    common = BusOptions.from_namespace(args).argv()
    if args.key is not None:
        _key(args)  # a bad key file is one line here, not in each child
        common += ["--key", str(args.key.resolve())]
    unit = ["--actuator", args.actuator] + (["--seed", str(args.seed)] if args.seed is not None else [])
    unit += scheduling_from_namespace(args).argv()
    unit += ["--unit", str(args.unit.resolve())] if args.unit is not None else []
    ecu_files = ["--calibration", str(args.calibration.resolve())] if args.calibration is not None else []
    children = [
        Child("emulator", wgbench_argv("emulator", *common, *unit, *(["--fault-injection"] * args.fault_injection))),
        Child("ecu", wgbench_argv("ecu", *common, *unit, *ecu_files)),
    ]
    if args.record is not None:
        children.append(Child("record", wgbench_argv("record", str(args.record), *common)))
    return asyncio.run(supervise(children, args.grace))
