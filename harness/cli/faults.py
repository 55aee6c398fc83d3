"""``wgbench faults``: the fault matrix in simulated time."""

from __future__ import annotations

import argparse

from harness.cli.args import add_seed_argument


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``faults``."""
    help_text = "run the fault matrix in simulated time: detection, DTC, safe state, bounds"
    p = subparsers.add_parser("faults", help=help_text, description=help_text)
    add_seed_argument(p, 1, "actuator unit (default 1)")
    p.set_defaults(handler=_faults)


def _faults(args: argparse.Namespace) -> int:
    from harness.experiments.faultmatrix import CASES, print_matrix, run_case

    results = [run_case(case, seed=args.seed) for case in CASES]
    print_matrix(results)
    failed = sum(not r.passed for r in results)
    print(f"{len(results) - failed} of {len(results)} cases within their bounds")
    return 0 if failed == 0 else 3
