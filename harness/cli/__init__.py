"""``wgbench``: the bench's command line.

Each subcommand is one entry of :data:`COMMANDS` (name -> adder of its
arguments and its handler).  Bench errors print one line and exit 1;
Ctrl-C and programming errors are not caught here.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from dbc.errors import BenchError
from harness import native
from harness.runtime.rtclock import DEFAULT_HOLD_S, DEFAULT_SLICE_S

Handler = Callable[[argparse.Namespace], int]
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Handler]] = {}


def command(
    name: str, help_text: str, add_args: Callable[[argparse.ArgumentParser], None]
) -> Callable[[Handler], Handler]:
    """Register a subcommand."""

    def deco(fn: Handler) -> Handler:
        COMMANDS[name] = (help_text, add_args, fn)
        return fn

    return deco


def _no_args(p: argparse.ArgumentParser) -> None:
    pass


# --- simulated time ---------------------------------------------------------------
@command("scenarios", "list the named scenarios", _no_args)
def _scenarios(args: argparse.Namespace) -> int:
    from harness.experiments.scenarios import SCENARIOS

    width = max(len(n) for n in SCENARIOS)
    for name, scn in SCENARIOS.items():
        print(f"{name:<{width}}  {scn.description}")
    return 0


def _run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario name (see `wgbench scenarios`)")
    p.add_argument("--seed", type=int, default=1, help="unit and noise seed (default 1)")
    p.add_argument("--log", type=Path, help="record every frame (.log candump, .asc, .blf, ... by extension)")
    p.add_argument("--plot", type=Path, help="write a plot in the paper's layout (.png)")


@command("run", "run a scenario in simulated time, print its metrics", _run_args)
def _run(args: argparse.Namespace) -> int:
    from harness.experiments.report import print_result
    from harness.experiments.scenarios import run_scenario

    result = run_scenario(args.scenario, seed=args.seed, record=args.log)
    print_result(result)
    if args.log:
        print(f"log: {args.log}")
    if args.plot:
        from harness.analysis.plot import plot_run

        plot_run(result.trace, args.plot, title=f"{result.scenario.name}: {result.scenario.description}")
        print(f"plot: {args.plot}")
    return 0 if result.passed else 3


def _demo_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out"), help="folder for logs and plots (default ./out)")
    p.add_argument("--seed", type=int, default=1)


@command("demo", "the paper's fig. 14 and 15 steps at 2400 rpm: metrics, candump logs, plots", _demo_args)
def _demo(args: argparse.Namespace) -> int:
    from harness.analysis.plot import plot_run
    from harness.experiments.report import print_result
    from harness.experiments.scenarios import run_scenario

    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BenchError(f"cannot create {args.out}: {err.strerror}") from err
    ok = True
    for name in ("fig14", "fig15"):
        log = args.out / f"{name}.log"
        result = run_scenario(name, seed=args.seed, record=log)
        print_result(result)
        png = plot_run(result.trace, args.out / f"{name}.png", title=f"{name}: {result.scenario.description}")
        print(f"log: {log}   plot: {png}\n")
        ok &= result.passed
    print("decode a log with:  cantools decode dbc/wastegate.dbc < out/fig14.log | less")
    return 0 if ok else 3


def _perf_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run (default 10)")
    p.add_argument(
        "--repeat",
        type=int,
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
    p.add_argument("--bus", help="with --realtime/--floor: python-can bus (default udp_multicast:239.74.71.1)")
    p.add_argument("--seed", type=int, default=1, help="with --realtime: unit serial (default 1)")
    p.add_argument("--spin-us", type=float, default=0.0, help="with --realtime: nodes' busy-wait per tick (us)")
    p.add_argument(
        "--rt-priority", type=int, default=0, help="with --realtime: run the nodes SCHED_FIFO at this priority"
    )
    p.add_argument(
        "--slice-us",
        type=float,
        default=DEFAULT_SLICE_S * 1e6,
        help=f"with --realtime: the nodes' fair-scheduler slice in us (default {DEFAULT_SLICE_S * 1e6:g}; "
        "0: the kernel's default)",
    )
    p.add_argument(
        "--loop-every-ms",
        type=float,
        default=DEFAULT_HOLD_S * 1e3,
        help=f"with --realtime/--floor: the nodes give their event loop a turn every this many ms of ticks "
        f"(default {DEFAULT_HOLD_S * 1e3:g}; 0: after every tick)",
    )


@command("perf", "benchmark: real-time factor of the simulated-time bench (--realtime: real-time bench)", _perf_args)
def _perf(args: argparse.Namespace) -> int:
    if args.floor:
        from harness.perf.floor import print_floor

        print_floor(
            args.seconds, args.bus, args.rt_priority, slice_s=args.slice_us * 1e-6, hold_s=args.loop_every_ms * 1e-3
        )
        return 0
    if args.realtime:
        from harness.perf.realtime import print_realtime_perf

        print_realtime_perf(
            args.seconds,
            args.bus,
            args.seed,
            args.spin_us * 1e-6,
            args.rt_priority,
            slice_s=args.slice_us * 1e-6,
            hold_s=args.loop_every_ms * 1e-3,
            repeat=1 if args.repeat is None else args.repeat,
        )
        return 0
    from harness.perf.sim import print_sim_perf

    print_sim_perf(args.seconds, 3 if args.repeat is None else args.repeat, args.interface)
    return 0


def _identify_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=1, help="actuator unit (default 1)")


@command("identify", "identify eq. (1) from square PWM pulses and report its model fit (eq. 2)", _identify_args)
def _identify(args: argparse.Namespace) -> int:
    from harness.experiments.ident import identify

    r = identify(args.seed)
    print(f"unit {args.seed}, open-loop square pulses through WG_Demand (engine off)")
    print(f"K_motor = {r.K_motor:.2f} %/s per % PWM (negative: above 50 % opens)")
    print(f"T_motor = {r.T_motor * 1e3:.1f} ms, L_motor = {r.L_motor * 1e3:.0f} ms")
    print(f"input offset u0 = {r.u0_pct:+.2f} % PWM (balances the return spring; eq. 1 assumes 0)")
    print(f"model fit (eq. 2): identification data {r.fit_ident_pct:.2f} %, validation data {r.fit_valid_pct:.2f} %")
    return 0


def _faults_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=1, help="actuator unit (default 1)")


@command("faults", "run the fault matrix in simulated time: detection, DTC, safe state, bounds", _faults_args)
def _faults(args: argparse.Namespace) -> int:
    from harness.experiments.faultmatrix import CASES, print_matrix, run_case

    results = [run_case(case, seed=args.seed) for case in CASES]
    print_matrix(results)
    failed = sum(not r.passed for r in results)
    print(f"{len(results) - failed} of {len(results)} cases within their bounds")
    return 0 if failed == 0 else 3


def _fuzz_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=1_000_000, help="fuzz frames per check (default 10^6)")
    p.add_argument("--seed", type=int, default=0)


@command("fuzz", "fuzz every receive path: unhandled exceptions and state corrupted by rejected frames", _fuzz_args)
def _fuzz(args: argparse.Namespace) -> int:
    from harness.experiments.fuzz import fuzz

    if args.frames < 1:
        raise BenchError("--frames must be at least 1")
    bad = 0
    for integrity, title in ((False, "robustness (valid CRCs mixed in)"), (True, "integrity (must-reject frames)")):
        r = fuzz(args.frames, seed=args.seed, integrity=integrity)
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(r.kinds.items()))
        print(f"{title}: {r.frames} frames over {r.ticks} ticks ({kinds})")
        print(f"  over the three receiving nodes: accepted {r.accepted}, rejected and counted {r.rejected}")
        print(f"  unhandled exceptions: {len(r.exceptions)}" + (f"  first: {r.exceptions[0]}" if r.exceptions else ""))
        if integrity:
            print(
                f"  accepted frames that no node had sent: {len(r.foreign)}"
                + (f"  {r.foreign[0]}" if r.foreign else "")
            )
        bad += len(r.exceptions) + len(r.foreign)
    return 0 if bad == 0 else 3


import harness.cli.realtime  # noqa: E402, F401  (registers the real-time subcommands)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(prog="wgbench", description="Wastegate position-control CAN bench")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add_args, fn) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_args(p)
        p.set_defaults(handler=fn)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wgbench`` console script."""
    native.activate()
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except BenchError as err:
        print(f"wgbench {args.command}: error: {err}", file=sys.stderr)
        return 1
