"""``wgbench fuzz``: every receive path, robustness and integrity."""

from __future__ import annotations

import argparse

from harness.cli.args import add_seed_argument, positive_int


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
    p.set_defaults(handler=_fuzz)


def _fuzz(args: argparse.Namespace) -> int:
    from harness.experiments.fuzz import fuzz
    from harness.experiments.wirefuzz import LOG_FORMATS, fuzz_wire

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
    w = fuzz_wire(args.datagrams, seed=args.seed)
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
