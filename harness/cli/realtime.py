"""``wgbench`` subcommands of the real-time bench: separate processes on a real bus.

``emulator``, ``ecu`` and ``demand`` run one node each; ``bench`` starts and
supervises emulator and ECU (and a recorder); ``monitor``, ``record`` and
``status`` listen; ``busload`` prints what the DBC's cycle times cost at
the DBC's bit rate.  ``--bus interface:channel`` takes any python-can
interface (``socketcan:vcan0``, ``udp_multicast:239.74.71.1``); without it
python-can's own configuration is used (see docs/realtime.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from harness.cli import command
from harness.runtime.rtclock import DEFAULT_HOLD_S, DEFAULT_SLICE_S, DEFAULT_SPIN_S


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--bus",
        metavar="INTERFACE:CHANNEL",
        help="python-can bus, e.g. socketcan:vcan0 or udp_multicast:239.74.71.1[,port=N]; "
        "default: python-can's configuration (CAN_INTERFACE/CAN_CHANNEL, ~/.canrc)",
    )
    p.add_argument(
        "--allow-lan-multicast",
        action="store_true",
        help="udp_multicast only: allow a group routed via a real network interface (multi-host use; "
        "without it the group must route via lo)",
    )


def _node_args(p: argparse.ArgumentParser) -> None:
    _bus_args(p)
    p.add_argument("--actuator", default="electric", help="actuator type (default electric)")
    p.add_argument("--seed", type=int, help="unit serial; omitted: the nominal unit")
    p.add_argument(
        "--spin-us",
        type=float,
        default=DEFAULT_SPIN_S * 1e6,
        help=f"busy-wait this long before each deadline (default {DEFAULT_SPIN_S * 1e6:g} us; 0: sleep only)",
    )
    _rt_arg(p)
    p.add_argument("--stats-out", type=Path, help="write the exit statistics as JSON to this file")


def _rt_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run SCHED_FIFO at priority N (1..99; needs root): bounded wake-up latency on a busy machine",
    )
    p.add_argument(
        "--slice-us",
        type=float,
        default=DEFAULT_SLICE_S * 1e6,
        metavar="US",
        help=f"without --rt-priority: ask the fair scheduler for this time slice (Linux >= 6.12, no privilege; "
        f"default {DEFAULT_SLICE_S * 1e6:g} us; 0: the kernel's default)",
    )
    p.add_argument(
        "--loop-every-ms",
        type=float,
        default=DEFAULT_HOLD_S * 1e3,
        metavar="MS",
        help=f"give the event loop a turn every MS of ticks, sleeping to each tick's deadline in between: less "
        f"CPU, signals answered within MS (default {DEFAULT_HOLD_S * 1e3:g}; 0: after every tick)",
    )


def _emulator_args(p: argparse.ArgumentParser) -> None:
    _node_args(p)
    p.add_argument("--fault-injection", action="store_true", help="honour HIL_FaultInject requests")


def _serve(build: object, args: argparse.Namespace, script: object = None) -> int:
    from harness.realtime.process import serve_node
    from harness.realtime.procs import die_with_parent
    from harness.runtime.rtclock import run_realtime

    die_with_parent()
    run_realtime(
        lambda: serve_node(
            build,  # type: ignore[arg-type]
            args.bus,
            allow_lan_multicast=args.allow_lan_multicast,
            spin_s=args.spin_us * 1e-6,
            script=script,  # type: ignore[arg-type]
            stats_out=args.stats_out,
            rt_priority=args.rt_priority,
            slice_s=args.slice_us * 1e-6,
            hold_s=args.loop_every_ms * 1e-3,
        )
    )
    return 0


@command("emulator", "real time: actuator + engine + sensor emulator on a CAN bus", _emulator_args)
def _emulator(args: argparse.Namespace) -> int:
    from harness.realtime.process import build_emulator

    return _serve(build_emulator(args.seed, args.actuator, args.fault_injection), args)


@command("ecu", "real time: the wastegate position controller on a CAN bus (EOL calibration of --seed)", _node_args)
def _ecu(args: argparse.Namespace) -> int:
    from harness.realtime.process import build_ecu

    return _serve(build_ecu(args.seed, args.actuator), args)


def _demand_args(p: argparse.ArgumentParser) -> None:
    _bus_args(p)
    p.add_argument("position", type=float, nargs="?", help="closed-loop position demand in %% (100 = closed)")
    p.add_argument("--profile", type=Path, help="time,demand,rpm[,throttle] steps (text/CSV or .json)")
    p.add_argument("--rpm", type=float, help="engine speed to request (default: leave the engine as it is)")
    p.add_argument("--throttle", type=float, default=25.0, help="throttle %% with --rpm or a profile (default 25)")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C; profile: its end)")
    p.add_argument("--hold", type=float, default=0.5, help="seconds to hold a profile's last step (default 0.5)")
    p.add_argument("--spin-us", type=float, default=0.0, help="busy-wait before each 10 ms tick (default 0)")
    _rt_arg(p)
    p.add_argument("--stats-out", type=Path, help="write the exit statistics as JSON to this file")


@command("demand", "real time: play the vehicle side (position demand, engine speed, profiles)", _demand_args)
def _demand(args: argparse.Namespace) -> int:
    from dbc.errors import ConfigError
    from harness.nodes.demand_profile import Step, load_profile
    from harness.realtime.process import build_vehicle, play

    if (args.position is None) == (args.profile is None):
        raise ConfigError("give a position demand or --profile (one of them)")
    if args.profile is not None:
        steps = load_profile(args.profile)
        end = steps[-1].t_s + args.hold if args.duration is None else args.duration
    else:
        steps = [Step(0.0, args.position, args.rpm, args.throttle if args.rpm is not None else None)]
        end = args.duration
    return _serve(build_vehicle(), args, lambda node: play(node, steps, args.throttle, end))


def _bench_args(p: argparse.ArgumentParser) -> None:
    _bus_args(p)
    p.add_argument("--actuator", default="electric", help="actuator type (default electric)")
    p.add_argument("--seed", type=int, help="unit serial for emulator and ECU calibration; omitted: nominal unit")
    p.add_argument("--fault-injection", action="store_true", help="the emulator honours HIL_FaultInject")
    p.add_argument("--record", type=Path, help="also record every frame to this file (.log/.asc/.blf/...)")
    p.add_argument("--grace", type=float, default=3.0, help="seconds a child gets to stop before SIGKILL")
    _rt_arg(p)


@command("bench", "real time: start emulator and ECU as child processes and supervise them", _bench_args)
def _bench(args: argparse.Namespace) -> int:
    import asyncio

    from harness.realtime.procs import Child, scheduling_argv, supervise, wgbench_argv

    common: list[str] = []
    if args.bus:
        common += ["--bus", args.bus]
    if args.allow_lan_multicast:
        common.append("--allow-lan-multicast")
    unit = ["--actuator", args.actuator] + (["--seed", str(args.seed)] if args.seed is not None else [])
    unit += scheduling_argv(args.rt_priority, args.slice_us * 1e-6, args.loop_every_ms * 1e-3)
    children = [
        Child("emulator", wgbench_argv("emulator", *common, *unit, *(["--fault-injection"] * args.fault_injection))),
        Child("ecu", wgbench_argv("ecu", *common, *unit)),
    ]
    if args.record is not None:
        children.append(Child("record", wgbench_argv("record", str(args.record), *common)))
    return asyncio.run(supervise(children, args.grace))


def _listen_args(p: argparse.ArgumentParser) -> None:
    _bus_args(p)
    p.add_argument("--duration", type=float, help="listen this many seconds, print the table once, exit")
    p.add_argument("--once", action="store_true", help="listen 0.5 s (five cycles of the slowest message), print once")


@command("monitor", "live decoded view of the latest value of every signal (any python-can bus)", _listen_args)
def _monitor(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import monitor

    duration = 0.5 if args.once else args.duration
    monitor(args.bus, duration_s=duration, allow_lan_multicast=args.allow_lan_multicast)
    return 0


def _record_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", type=Path, help="output file; format by extension (.log candump, .asc, .blf, .csv, ...)")
    _bus_args(p)
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C / SIGTERM)")


@command("record", "record every frame on the bus to a file (flushed and closed on Ctrl-C/SIGTERM)", _record_args)
def _record(args: argparse.Namespace) -> int:
    from harness.realtime.capture import record
    from harness.realtime.procs import die_with_parent

    die_with_parent()
    stats = record(args.path, args.bus, duration_s=args.duration, allow_lan_multicast=args.allow_lan_multicast)
    print(f"record: {stats.frames} frames to {args.path}" + (f" ({stats.bad} undecodable)" if stats.bad else ""))
    return 0


def _status_args(p: argparse.ArgumentParser) -> None:
    _bus_args(p)
    p.add_argument("--duration", type=float, default=0.6, help="seconds to listen (default 0.6)")


@command("status", "loop and receive statistics of the running nodes, read from the bus", _status_args)
def _status(args: argparse.Namespace) -> int:
    from harness.realtime.monitor import status

    print(status(args.bus, duration_s=args.duration, allow_lan_multicast=args.allow_lan_multicast))
    return 0


def _busload_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bitrate", type=int, help="bit/s (default: the DBC's Baudrate, 500000)")


@command("busload", "bus load the DBC's cycle times imply, nominal and with worst-case bit stuffing", _busload_args)
def _busload(args: argparse.Namespace) -> int:
    from harness.analysis.busload import bus_load, format_bus_load

    print(format_bus_load(bus_load(bitrate=args.bitrate)))
    return 0
