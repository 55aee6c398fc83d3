"""``wgbench fuzz``: every receive path, robustness and integrity."""

from __future__ import annotations

import argparse

from harness.cli.args import add_seed_argument, positive_int


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fuzz``."""
    help_text = "fuzz every receive path: unhandled exceptions and state corrupted by rejected frames"
    p = subparsers.add_parser("fuzz", help=help_text, description=help_text)
    p.add_argument("--frames", type=positive_int, default=1_000_000, help="fuzz frames per check (default 10^6)")
    add_seed_argument(p, 0)
    p.set_defaults(handler=_fuzz)


def _fuzz(args: argparse.Namespace) -> int:
    from harness.experiments.fuzz import fuzz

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
