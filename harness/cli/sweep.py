"""``wgbench sweep SPEC.toml``: a sweep of simulated-time runs, on Dask or in this process.

The spec's format is in :mod:`harness.experiments.sweep`.  Tables go to
``--out`` (``sweep.parquet``, ``sweep.csv``, the journal ``cases.jsonl``),
failing cases' logs to ``--out``/failed.  Ctrl-C stops with the finished rows
kept (exit 130); ``--resume`` continues.  ``--case N`` runs exactly one case
here (``--plot``, ``--log``), as the summary's re-run lines do.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from harness.cli.args import add_output_arguments, positive_int


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``sweep``."""
    help_text = "run a sweep of scenarios or faults over units, operating points and calibrations (Dask)"
    p = subparsers.add_parser("sweep", help=help_text, description=help_text)
    p.add_argument("spec", type=Path, help="sweep spec (TOML): factors, levels or distributions, method, seed")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), help="folder for the tables (default out/sweep)")
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="worker processes of the local Dask cluster (default: one per core); 1: in this process, no Dask",
    )
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask cluster's scheduler instead")
    p.add_argument("--resume", action="store_true", help="continue the sweep whose journal is in --out")
    p.add_argument("--case", type=int, metavar="N", help="run only case N, here (with --plot / --log)")
    p.add_argument("--plot", type=Path, help="with --case: the case's plot (.png)")
    p.add_argument("--log", type=Path, help="with --case: record the case's frames to this log")
    p.add_argument("--heatmap", nargs=2, metavar=("X", "Y"), help="plot the pass rate over factors X and Y")
    p.add_argument("--worst", type=int, default=5, help="failing cases to list (default 5)")
    p.add_argument(
        "--benchmark",
        action="store_true",
        help="run the spec on 1 worker and on --workers (Dask), --repeat times each, alternating, each in a new "
        "process; print the best (and median) wall times, the speed-up of the bests, same tables?; and the host's "
        "ceiling: --workers plain processes at once without Dask, each a share of the cases",
    )
    p.add_argument("--repeat", type=positive_int, default=3, help="with --benchmark: runs of each (default 3)")
    add_output_arguments(p, progress=True)
    p.set_defaults(handler=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments import sweep, sweeptable
    from harness.experiments.sweepcase import run_case

    if not args.spec.exists() and args.spec.name == str(args.spec):  # a spec shipped with the package
        from harness.nodes.params import shipped

        args.spec = shipped(args.spec.name)
    spec = sweep.load_spec(args.spec)
    all_cases = sweep.cases(spec)
    if args.case is not None:
        if not 0 <= args.case < len(all_cases):
            last = len(all_cases) - 1
            print(f"wgbench sweep: error: --case {args.case}: the spec has cases 0..{last}", file=sys.stderr)
            return 1
        row = run_case(
            all_cases[args.case],
            record=str(args.log) if args.log else None,
            plot=str(args.plot) if args.plot else None,
        )
        print(json.dumps(row, indent=None if args.json else 1))
        return 0 if row["passed"] else 3
    if args.benchmark:
        if args.workers < 2:
            print("wgbench sweep: error: --benchmark compares 1 worker with --workers >= 2", file=sys.stderr)
            return 1
        fig = sweeptable.benchmark(args.spec, args.out, args.workers, args.repeat)
        n = args.workers
        print(f"{fig['cases']} cases, best of {fig['repeat']} (median): 1 worker {fig['wall_1_s']:.1f} s "
              f"({fig['median_1_s']:.1f}), {n} workers (Dask LocalCluster) {fig[f'wall_{n}_s']:.1f} s "
              f"({fig[f'median_{n}_s']:.1f}): {fig['speedup']:.2f}x; tables identical: {fig['identical']}")  # fmt: skip
        print(f"host ceiling: {n} plain processes at once, no Dask, 1/{n} of the cases each: "
              f"{fig['wall_split_s']:.1f} s ({fig['median_split_s']:.1f}): {fig['ceiling']:.2f}x; Dask reaches "
              f"{100.0 * fig['speedup'] / fig['ceiling']:.0f} % of it")  # fmt: skip
        return 0 if fig["identical"] else 3
    try:
        # the cluster first: a local one forks its workers, which must not happen beside the bar's thread
        with (
            sweep.dask_client(args.workers, args.scheduler) as client,
            progress("sweep cases", len(all_cases), quiet=args.quiet or args.json, eta=True) as advance,
        ):
            rows = sweep.run(
                spec,
                args.out,
                workers=args.workers,
                scheduler=args.scheduler,
                resume=args.resume,
                progress=advance,
                client=client,
            )
    except KeyboardInterrupt:
        rows = sweeptable.journal_rows(args.out) if (args.out / "cases.jsonl").exists() else []
        if rows:
            sweeptable.write_tables(rows, args.out)
        print(
            f"wgbench sweep: interrupted: {len(rows)} of {len(all_cases)} cases done and kept in {args.out}; "
            f"`wgbench sweep {args.spec} --out {args.out} --resume` continues",
            file=sys.stderr,
        )
        return 130
    parquet, csv = sweeptable.write_tables(rows, args.out)
    plots = [sweeptable.plot_distributions(rows, args.out / "sweep-metrics.png")]
    if args.heatmap:
        names = sweeptable.factor_names(rows)
        for name in args.heatmap:
            if name not in names:
                print(f"wgbench sweep: error: --heatmap {name}: not a factor ({', '.join(names)})", file=sys.stderr)
                return 1
        x, y = args.heatmap
        plots.append(sweeptable.plot_heatmap(rows, x, y, args.out / "sweep-heatmap.png"))
    passed = sum(bool(r["passed"]) for r in rows)
    if args.json:
        print(json.dumps({"schema": "wgbench.sweep", "schema_version": 1, "cases": len(rows), "passed": passed,
                          "parquet": str(parquet), "csv": str(csv), "rows": rows}))  # fmt: skip
    else:
        print(sweeptable.summary(rows, str(args.spec), args.out, args.worst))
        print(f"tables: {parquet}, {csv}; plots: {', '.join(str(p) for p in plots)}")
    return 0 if passed == len(rows) else 3
