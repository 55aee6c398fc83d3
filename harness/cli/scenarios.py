"""``wgbench scenarios``, ``run``, ``report`` and ``demo``: the named scenarios in simulated time."""

from __future__ import annotations

import argparse
import contextlib
import shlex
from pathlib import Path
from typing import TYPE_CHECKING

from dbc.errors import BenchError
from harness.cli.args import add_bus_arguments, add_output_arguments, add_seed_argument, positive_float
from harness.cli.identify import add_calibration_argument, add_learn_argument, add_unit_argument

if TYPE_CHECKING:
    from ecu.app import EcuConfig
    from emulator.unit import Unit
    from harness.experiments.spec import Scenario, ScenarioResult


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``scenarios``, ``run``, ``report`` and ``demo``."""
    help_text = "list the named scenarios"
    p = subparsers.add_parser("scenarios", help=help_text, description=help_text)
    p.set_defaults(handler=_scenarios)

    help_text = "run a scenario (a name or a scenario file) in simulated time, or in real time on --bus"
    p = subparsers.add_parser("run", help=help_text, description=help_text)
    p.add_argument("scenario", help="scenario name (see `wgbench scenarios`) or scenario file (FILE.toml)")
    add_seed_argument(p, None, "unit and noise seed (default: the file's seed, else 1)")
    add_unit_argument(p)
    add_calibration_argument(p)
    add_learn_argument(p)
    p.add_argument("--log", type=Path, help="record every frame (.log candump, .asc, .blf, ... by extension)")
    p.add_argument("--plot", type=Path, help="write a plot in the paper's layout (.png)")
    p.add_argument("--report", type=Path, metavar="FILE", help="also write a self-contained HTML report")
    add_output_arguments(p, junit=True)
    add_bus_arguments(
        p,
        help_text="run in real time on this python-can bus (e.g. udp_multicast:239.74.71.1) instead of simulated "
        "time: the vehicle side plays the scenario, the judge reads the bus",
    )
    p.add_argument(
        "--nodes",
        choices=("processes", "external", "local"),
        default="processes",
        help="with --bus: emulator and ECU as child processes (default), already on the bus, or in this process",
    )
    p.add_argument(
        "--ready-timeout",
        type=positive_float,
        default=30.0,
        metavar="S",
        help="with --bus: wait for the nodes this long",
    )
    p.set_defaults(handler=_run)

    help_text = "run several scenarios; write one self-contained HTML page with each one's plot and tables"
    p = subparsers.add_parser("report", help=help_text, description=help_text)
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenario names (default: fig14 fig15)")
    p.add_argument("-o", "--output", type=Path, default=Path("report.html"), help="the page (default report.html)")
    add_seed_argument(p, 1, "unit and noise seed (default 1)")
    add_output_arguments(p, junit=True, progress=True)
    p.set_defaults(handler=_report)

    help_text = "the paper's fig. 14 and 15 steps at 2400 rpm: metrics, candump logs, plots"
    p = subparsers.add_parser("demo", help=help_text, description=help_text)
    p.add_argument("--out", type=Path, default=Path("out"), help="folder for logs and plots (default ./out)")
    add_seed_argument(p, 1)
    p.set_defaults(handler=_demo)


def _scenarios(args: argparse.Namespace) -> int:
    from harness.experiments.scenario_list import listing, shipped_files

    rows = listing()  # from the files alone: listing them imports nothing of the bench
    width = max(len(name) for name, _ in rows)
    for name, description in rows:
        print(f"{name:<{width}}  {description}")
    files = shipped_files()
    if files:
        print(f"scenario files: {files[0].parent}  (wgbench run NAME, or a file of your own: wgbench run FILE.toml)")
    return 0


def _run(args: argparse.Namespace) -> int:
    from harness.experiments.report import print_result
    from harness.experiments.scenarios import get, run_scenario
    from harness.nodes import params

    kwargs = {}
    scenario = get(args.scenario)
    seed = args.seed if args.seed is not None else scenario.seed if scenario.seed is not None else 1
    if args.unit is not None:
        unit, actuator = params.load_unit(args.unit)
        if actuator != scenario.actuator:
            raise BenchError(
                f"{args.unit} describes a {actuator} unit; scenario {scenario.name} is {scenario.actuator}"
            )
        kwargs["unit"] = unit
    cfg = params.load_calibration(args.calibration) if args.calibration is not None else None
    if args.learn:
        cfg = _learn_first(args, scenario, seed, kwargs.get("unit"), cfg)
    if args.plot:
        from harness.analysis.plot import plot_format

        plot_format(args.plot)  # a plot that cannot be written is refused before the run
    if args.bus is not None:
        result = _run_realtime(args, scenario, seed)
    else:
        result = run_scenario(scenario, seed=seed, record=args.log, ecu_config=cfg, **kwargs)
    if not args.json:
        print_result(result)
        if args.log:
            print(f"log: {args.log}")
    if args.plot:
        from harness.experiments.htmlreport import plot_result

        plot_result(result, args.plot)
        if not args.json:
            print(f"plot: {args.plot}")
    if args.report:
        from harness.experiments.htmlreport import html_report

        html_report([result], args.report)
        if not args.json:
            print(f"report: {args.report}")
    if args.junit:
        from harness.cli.results import run_junit_cases, write_junit

        write_junit(args.junit, f"wgbench run {result.scenario.name}", run_junit_cases(result))
    if args.json:
        from harness.cli.results import emit, run_json

        emit(run_json(result, args.log, args.plot))
    return 0 if result.passed else 3


def _learn_first(
    args: argparse.Namespace, scenario: Scenario, seed: int, unit: Unit | None, cfg: EcuConfig | None
) -> EcuConfig | None:
    """``--learn``: the ECU learns its motor on the unit first (its own bench run); the configuration it keeps."""
    from harness.experiments.learn import learn_plant, with_plant

    if args.bus is not None:
        raise BenchError("--learn runs in simulated time only (on a bus, send Demand_Request PLANT_LEARN)")
    if scenario.actuator != "electric":
        raise BenchError(f"--learn: scenario {scenario.name} is {scenario.actuator}; only the electric ECU learns")
    learned = learn_plant(unit, cfg, seed=seed)
    m = learned.model
    if not args.json:
        if m is None:
            print(f"plant learning refused ({learned.reason}): the ECU runs on its calibration")
        else:
            print(
                f"plant learned in {learned.duration_s:.2f} s: K_motor {m.K_motor:.2f} %/s per %, "
                f"T_motor {m.T_motor * 1e3:.1f} ms, dead time {m.L_motor * 1e3:.1f} ms, "
                f"friction {m.friction_coulomb_pct:.2f} % (Coulomb) / {m.friction_static_pct:.2f} % (static), "
                f"fit {m.fit_ident_pct:.1f} %"
            )
    return with_plant(cfg, m) if m is not None else cfg


def _run_realtime(args: argparse.Namespace, scenario: Scenario, seed: int) -> ScenarioResult:
    from dataclasses import replace

    from harness.cli.results import stdout_to_stderr
    from harness.experiments.rtscenario import run_realtime

    if args.unit is not None:
        scenario = replace(scenario, unit_file=str(args.unit))
    if args.calibration is not None:
        scenario = replace(scenario, calibration_file=str(args.calibration))
    with stdout_to_stderr() if args.json else contextlib.nullcontext():
        return run_realtime(
            scenario,
            args.bus,
            nodes=args.nodes,
            seed=seed,
            record=args.log,
            allow_lan_multicast=args.allow_lan_multicast,
            ready_timeout_s=args.ready_timeout,
        )


def _report(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments.htmlreport import html_report
    from harness.experiments.scenarios import get, run_scenario

    names = args.scenarios or ["fig14", "fig15"]
    for name in names:
        get(name)  # an unknown name is refused before any run
    if args.output.is_dir():
        raise BenchError(f"cannot write report {args.output}: it is a directory")
    results = []
    with progress("scenarios", len(names), quiet=args.quiet or args.json) as advance:
        for name in names:
            results.append(run_scenario(name, seed=args.seed))
            advance(1)
    html_report(results, args.output)
    if args.junit:
        from harness.cli.results import run_junit_cases, write_junit

        write_junit(args.junit, "wgbench report", [c for r in results for c in run_junit_cases(r)])
    if args.json:
        from harness.cli.results import document, emit, run_json

        emit(document("report", report=str(args.output), runs=[run_json(r) for r in results]))
    else:
        for r in results:
            print(f"{r.scenario.name}: {'PASS' if r.passed else 'FAIL'}")
        print(f"report: {args.output}")
    return 0 if all(r.passed for r in results) else 3


def _demo(args: argparse.Namespace) -> int:
    from harness.experiments.htmlreport import plot_result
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
        png = plot_result(result, args.out / f"{name}.png")
        print(f"log: {log}   plot: {png}\n")
        ok &= result.passed
    print(f"decode a log with:  cantools decode dbc/wastegate.dbc < {shlex.quote(str(args.out / 'fig14.log'))} | less")
    return 0 if ok else 3
