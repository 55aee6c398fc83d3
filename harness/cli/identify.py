"""``wgbench identify``, ``design`` and ``verify``: the paper's workflow, identify -> design -> verify.

``identify`` fits eq. (1) (with Coulomb friction) from square PWM pulses on
the bench, or from a user's own log (``--log``, any python-can format), and
writes a model file; with ``--actuator vacuum`` (or a vacuum unit file) eq.
(6)/(7) from duty ramps and steps, on the bench or in a log; ``design`` turns a model file
into a calibration file (observer and LQR, eq. 3-12; the lambda-tuned PI or
the direction-aware controller for a vacuum model); ``verify`` runs a calibration on a population
of units and prints the pass table.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from harness.cli.args import add_output_arguments, add_seed_argument, finite_float, positive_int


def add_unit_argument(p: argparse.ArgumentParser) -> None:
    """``--unit FILE``: the actuator described by a unit file instead of the one ``--seed`` draws."""
    p.add_argument("--unit", type=Path, metavar="FILE", help="unit file (TOML): the actuator, instead of --seed's")


def add_calibration_argument(p: argparse.ArgumentParser) -> None:
    """``--calibration FILE``: the ECU's configuration from a calibration file."""
    p.add_argument(
        "--calibration", type=Path, metavar="FILE", help="calibration file (TOML): what the ECU is flashed with"
    )


def add_learn_argument(p: argparse.ArgumentParser) -> None:
    """``--learn``: the ECU learns its motor on the unit first (Demand_Request PLANT_LEARN, engine off)."""
    p.add_argument(
        "--learn",
        action="store_true",
        help="the ECU first learns its motor on the unit (its own bench run, engine off, as at the end of the line) "
        "and starts designed for the model it found",
    )


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``identify``, ``design`` and ``verify``."""
    help_text = (
        "identify eq. (1) from square PWM pulses (or a log), or eq. (6)/(7) of a vacuum actuator from duty"
        " ramps and steps, and write a model file with its fit (eq. 2)"
    )
    p = subparsers.add_parser("identify", help=help_text, description=help_text)
    add_seed_argument(p, 1, "actuator unit (default 1)")
    add_unit_argument(p)
    p.add_argument(
        "--actuator", choices=("electric", "vacuum"), default=None, help="default: the unit file's, else electric"
    )
    p.add_argument("--log", type=Path, metavar="FILE", help="identify from this CAN log instead (python-can format)")
    p.add_argument("--record", type=Path, metavar="FILE", help="bench run: also record every frame to this log")
    p.add_argument("--dbc", type=Path, help="DBC to decode --log with (default: the bench's)")
    p.add_argument(
        "--command",
        dest="command_signal",
        default="WG_Command.Command_Duty",
        metavar="MSG.SIG",
        help="PWM duty signal, %%",
    )
    p.add_argument("--command-scale", type=finite_float, default=1.0, help="duty %% = offset + scale * signal")
    p.add_argument("--command-offset", type=finite_float, default=0.0)
    p.add_argument(
        "--position", metavar="MSG.SIG", help="position signal in %% (100 = closed), e.g. HIL_Truth.Truth_Position"
    )
    p.add_argument("--position-scale", type=finite_float, default=1.0, help="position %% = offset + scale * signal")
    p.add_argument("--position-offset", type=finite_float, default=0.0)
    p.add_argument(
        "--voltage",
        default="WG_Feedback.Feedback_SensorVoltage",
        metavar="MSG.SIG",
        help="sensor voltage signal, used without --position (default %(default)s)",
    )
    p.add_argument(
        "--v-closed", type=finite_float, help="sensor voltage at the closed stop (default 0.5, or --calibration's)"
    )
    p.add_argument(
        "--v-open", type=finite_float, help="sensor voltage at the open stop (default 4.5, or --calibration's)"
    )
    add_calibration_argument(p)
    p.add_argument(
        "--window", type=finite_float, nargs=2, metavar=("T0", "T1"), help="fit on this time window of the log"
    )
    p.add_argument("--valid-window", type=finite_float, nargs=2, metavar=("T0", "T1"), help="validate on this window")
    p.add_argument("-o", "--output", type=Path, metavar="MODEL", help="write the model file (TOML)")
    add_output_arguments(p, progress=True)
    p.set_defaults(handler=_identify)

    help_text = "design observer and LQR (eq. 3-12) from a model file and write a calibration file"
    p = subparsers.add_parser("design", help=help_text, description=help_text)
    p.add_argument("model", type=Path, help="model file (from wgbench identify -o)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CAL", help="calibration file to write")
    p.add_argument(
        "--controller",
        choices=("lambda-pi", "direction-aware"),
        help="vacuum model: the controller to design (default lambda-pi, or --calibration's)",
    )
    add_calibration_argument(p)
    p.set_defaults(handler=_design)

    help_text = "run the spec scenarios on a population of units with a calibration; print the pass table"
    p = subparsers.add_parser("verify", help=help_text, description=help_text)
    p.add_argument("calibration", type=Path, nargs="?", help="calibration file (default: the ECU's shipped one)")
    p.add_argument("--population", type=positive_int, default=20, metavar="N", help="units to draw (default 20)")
    add_seed_argument(p, 0, "population seed (default 0)")
    add_unit_argument(p)
    p.add_argument(
        "--spread", type=Path, metavar="FILE", help="file with a [spread] section (default spread otherwise)"
    )
    p.add_argument("--jobs", type=positive_int, default=1, help="processes (default 1)")
    add_learn_argument(p)
    p.add_argument("--worst", type=positive_int, default=3, help="worst units to write unit files for (default 3)")
    p.add_argument("--out", type=Path, default=Path("."), help="folder for the worst units' files (default .)")
    p.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar (there is none when stderr is not a terminal)"
    )
    p.set_defaults(handler=_verify)


def _identify(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments.ident import identify, identify_log
    from harness.nodes import params

    source: dict[str, object]

    actuator = args.actuator or (params.load_unit(args.unit)[1] if args.unit else "electric")
    if actuator == "vacuum":
        return _identify_vacuum(args)
    if args.log is not None:
        signals, windows = _log_signals(args)
        with progress("identifying", None, quiet=args.quiet):
            r = identify_log(args.log, signals, dbc=args.dbc, windows=windows)
        source = {"kind": "log", "log": str(args.log)}
        what = f"log {args.log}: {r.samples} samples fitted"
    else:
        unit = params.load_unit(args.unit)[0] if args.unit else None
        with progress("identifying on the bench", None, quiet=args.quiet):
            r = identify(args.seed, unit=unit, record=args.record)
        source = {"kind": "bench", "seed": args.seed, "unit": str(args.unit) if args.unit else None}
        source["record"] = str(args.record) if args.record else None
        unit_name = f"unit file {args.unit}" if args.unit else f"unit {args.seed}"
        what = f"{unit_name}, open-loop square pulses through WG_Demand (engine off)"
    if args.output:
        params.dump_model(r, args.output)
    if args.json:
        from harness.cli.results import emit, identify_json

        emit(identify_json(r, source, args.output))
        return 0
    print(what)
    print(f"K_motor = {r.K_motor:.2f} +- {r.K_motor_std:.2f} %/s per % PWM (negative: above 50 % opens)")
    print(f"T_motor = {r.T_motor * 1e3:.2f} +- {r.T_motor_std * 1e3:.2f} ms")
    print(f"L_motor = {r.L_motor * 1e3:.1f} +- {r.L_motor_std * 1e3:.1f} ms")
    print(f"Coulomb friction = {r.friction_coulomb_pct:.2f} +- {r.friction_coulomb_std:.2f} % PWM")
    print(f"input offset u0 = {r.u0_pct:+.2f} % PWM (balances the return spring; eq. 1 assumes 0)")
    valid = f"{r.fit_valid_pct:.2f} %" if r.fit_valid_pct else "-"
    print(f"model fit (eq. 2): identification data {r.fit_ident_pct:.2f} %, validation data {valid}")
    print("uncertainty: 1 sigma from the least-squares Jacobian (residuals correlated: a lower bound)")
    if args.record:
        print(f"log: {args.record}")
    if args.output:
        print(f"model: {args.output}")
    return 0


def _log_signals(args: argparse.Namespace) -> tuple[Any, list[tuple[float, float]] | None]:
    """The log's signals and windows the options name."""
    from harness.experiments.ident import LogSignals
    from harness.nodes import params

    cal = params.load_calibration(args.calibration).calibration if args.calibration else None
    signals = LogSignals(
        command=args.command_signal,
        position=args.position,
        voltage=None if args.position else args.voltage,
        v_closed=args.v_closed if args.v_closed is not None else (cal.v_closed if cal else 0.5),
        v_open=args.v_open if args.v_open is not None else (cal.v_open if cal else 4.5),
        command_scale=args.command_scale,
        command_offset=args.command_offset,
        position_scale=args.position_scale,
        position_offset=args.position_offset,
    )
    windows = None
    if args.window:
        windows = [tuple(args.window)] + ([tuple(args.valid_window)] if args.valid_window else [])
    return signals, windows


def _identify_vacuum(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments import vacuum_id
    from harness.nodes import params

    if args.log is not None:
        signals, windows = _log_signals(args)
        with progress("identifying", None, quiet=args.quiet):
            r = vacuum_id.identify_log(args.log, signals, dbc=args.dbc, windows=windows)
        name = f"log {args.log}"
        model = vacuum_id.to_model(r, f"log {args.log.name}")
    else:
        unit = None
        if args.unit:
            unit, kind = params.load_unit(args.unit)
            if kind != "vacuum":
                raise ConfigError(f"{args.unit}: an {kind} unit, not a vacuum one")
        name = f"unit file {args.unit}" if args.unit else f"unit {args.seed}"
        with progress("identifying on the bench", None, quiet=args.quiet):
            r = vacuum_id.identify(args.seed, unit=unit)
        model = vacuum_id.to_model(r, f"bench, {name}, open-loop duty ramps and steps")
    if args.output:
        params.dump_model(model, args.output)
    if args.json:
        import dataclasses

        from harness.cli.results import emit

        emit({"command": "identify", "actuator": "vacuum", "model": dataclasses.asdict(model)})
        return 0
    print(
        f"{name}: open-loop duty ramps and steps"
        if args.log
        else f"{name}, open-loop duty ramps (3 operating points) and steps through WG_Demand"
    )
    print(f"f_wg (eq. 6): position = {model.c1:.3f} * duty {model.c2:+.2f} %, hysteresis +-{model.hyst_pct:.2f} % duty")
    print(f"T_wg (eq. 7) = {model.T_wg * 1e3:.1f} ms")
    print(
        f"model fit (eq. 2): ramps {model.fit_ramps_pct:.2f} %, identification steps {model.fit_ident_pct:.2f} %,"
        f" validation steps {model.fit_valid_pct:.2f} %"
    )
    if args.output:
        print(f"model: {args.output}")
    return 0


def _design(args: argparse.Namespace) -> int:
    from harness.experiments.design import design, design_vacuum
    from harness.nodes import params

    base = params.load_calibration(args.calibration) if args.calibration else None
    model = params.load_any_model(args.model)
    if isinstance(model, params.VacuumModel):
        cfg = design_vacuum(model, base, args.controller)
        header = (
            f"vacuum ECU calibration designed by `wgbench design` from {args.model.name}\n"
            f"model: f_wg = {model.c1:.4f} * duty {model.c2:+.3f} %, hysteresis {model.hyst_pct:.2f} % duty, "
            f"T_wg {model.T_wg * 1e3:.1f} ms ({model.source})"
        )
        params.dump_calibration(cfg, args.output, header=header)
        print(f"controller {cfg.controller or 'lambda-pi'}: {cfg.controller_params}")
        print(f"calibration: {args.output}")
        return 0
    if args.controller is not None:
        raise ConfigError(f"{args.model}: an electric model; --controller is for vacuum models")
    cfg = design(model, base)
    header = (
        f"ECU calibration designed by `wgbench design` from {args.model.name}\n"
        f"model: K_motor {model.K_motor:.3f} %/s per %, T_motor {model.T_motor * 1e3:.2f} ms, "
        f"L_motor {model.L_motor * 1e3:.2f} ms, Coulomb friction {model.friction_coulomb_pct:.2f} % ({model.source})"
    )
    params.dump_calibration(cfg, args.output, header=header)
    p = cfg.controller_params
    print(f"K_motor {p.K_motor} T_motor {p.T_motor} delay_steps {p.delay_steps} friction_ff_pct {p.friction_ff_pct}")
    print(f"calibration: {args.output}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from harness.cli.progress import progress
    from harness.experiments.verify import format_table, verify, write_worst
    from harness.nodes import params

    path = args.calibration or params.shipped("ecu-electric.toml")
    cfg = params.load_calibration(path)
    spread = params.load_spread(args.spread) if args.spread else None
    base = params.load_unit(args.unit)[0] if args.unit else None
    learning = ", each ECU first learning its motor" if args.learn else ""
    print(f"verify {path} on {args.population} units (population seed {args.seed}, {args.jobs} process(es){learning})")

    with progress("units", args.population, quiet=args.quiet) as advance:
        told = [0]

        def done(n: int) -> None:
            advance(n - told[0])
            told[0] = n

        pop = verify(
            cfg,
            args.population,
            seed=args.seed,
            spread=spread,
            base=base,
            jobs=args.jobs,
            progress=done,
            learn=args.learn,
        )
    worst = pop.worst(args.worst)
    print(format_table(pop, worst))
    for f, command in write_worst(pop, args.out, args.worst, args.seed, args.calibration, learn=args.learn):
        print(f"worst unit file: {f}  ({command})")
    return 0 if all(u.passed for u in pop.units) else 3
