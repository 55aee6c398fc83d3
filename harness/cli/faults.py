"""``wgbench faults``: the fault matrix in simulated time."""

from __future__ import annotations

import argparse

from harness.cli.args import add_output_arguments, add_seed_argument


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``faults``."""
    help_text = "run the fault matrix in simulated time: detection, DTC, safe state, bounds"
    p = subparsers.add_parser("faults", help=help_text, description=help_text)
    add_seed_argument(p, 1, "actuator unit (default 1)")
    add_output_arguments(p, junit=True, progress=True)
    p.set_defaults(handler=_faults)


def _faults(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments.faultmatrix import CASES, print_matrix, run_case

    results = []
    with progress("fault cases", len(CASES), quiet=args.quiet) as advance:
        for case in CASES:
            results.append(run_case(case, seed=args.seed))
            advance(1)
    if args.junit:
        from harness.cli.results import faults_junit_cases, write_junit

        write_junit(args.junit, "wgbench faults", faults_junit_cases(results))
    failed = sum(not r.passed for r in results)
    if args.json:
        from harness.cli.results import emit, faults_json

        emit(faults_json(results, args.seed))
    else:
        print_matrix(results)
        print(f"{len(results) - failed} of {len(results)} cases within their bounds")
    return 0 if failed == 0 else 3
