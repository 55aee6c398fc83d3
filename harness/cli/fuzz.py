"""``wgbench fuzz``: every receive path, robustness and integrity."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from harness.cli.args import add_output_arguments, add_seed_argument, positive_int

if TYPE_CHECKING:
    from harness.experiments.fuzz import FuzzReport
    from harness.experiments.wirefuzz import WireFuzzReport


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fuzz``."""
    help_text = "fuzz every receive path: unhandled exceptions and state corrupted by rejected frames"
    p = subparsers.add_parser("fuzz", help=help_text, description=help_text)
    p.add_argument("--frames", type=positive_int, default=1_000_000, help="fuzz frames per check (default 10^6)")
    p.add_argument(
        "--datagrams",
        type=positive_int,
        default=20_000,
        help="udp_multicast datagrams for the wire check (default 20000)",
    )
    add_seed_argument(p, 0)
    add_output_arguments(p, progress=True)
    p.set_defaults(handler=_fuzz)


def _fuzz(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments.fuzz import fuzz
    from harness.experiments.wirefuzz import fuzz_wire

    total = 2 * args.frames + args.datagrams
    with progress("fuzz frames and datagrams", total, quiet=args.quiet) as advance:
        robustness = fuzz(args.frames, seed=args.seed, integrity=False, progress=advance)
        integrity = fuzz(args.frames, seed=args.seed, integrity=True, progress=advance)
        wire = fuzz_wire(args.datagrams, seed=args.seed, progress=advance)
    if args.json:
        from harness.cli.results import emit, fuzz_json

        doc = fuzz_json(robustness, integrity, wire, args.seed)
        emit(doc)
        return 0 if doc["passed"] else 3
    return _print(robustness, integrity, wire)


def _print(robustness: FuzzReport, integrity_report: FuzzReport, w: WireFuzzReport) -> int:
    from harness.experiments.wirefuzz import LOG_FORMATS

    bad = 0
    for r, integrity, title in (
        (robustness, False, "robustness (valid CRCs mixed in)"),
        (integrity_report, True, "integrity (must-reject frames)"),
    ):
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
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(w.kinds.items()))
    print(f"wire (udp_multicast datagrams through the bus's reader): {w.datagrams} datagrams ({kinds})")
    print(
        f"  frames {w.frames}, refused and counted {w.refused}, FD frames dropped and counted {w.fd_dropped}; "
        f"ill-typed frames let through: {w.ill_typed_frames}"
    )
    counted = ", ".join(f"{n} {c}" for n, c in w.node_counted.items())
    print(
        f"  then with {w.messages} ill-typed messages into the nodes (electric with fault injection, vacuum, ECU, "
        f"vehicle; counted: {counted}), the recorder ({', '.join(LOG_FORMATS)}; left out {w.not_recorded}) and "
        "the monitor"
    )
    print(f"  unhandled exceptions: {len(w.exceptions)}" + (f"  first: {w.exceptions[0]}" if w.exceptions else ""))
    bad += len(w.exceptions) + w.ill_typed_frames
    return 0 if bad == 0 else 3
