"""Parameter files: unit and calibration files round-trip and are checked; identify -> design -> verify."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.electric import ElectricControllerParams
from emulator.unit import draw_unit
from harness.cli import main
from harness.experiments.design import design
from harness.experiments.ident import identify, identify_log
from harness.experiments.scenarios import run_scenario
from harness.experiments.verify import draw_population, format_table, verify
from harness.nodes import params
from harness.nodes.param_schema import RANGES, Spread

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("seed", [None, 3])
def test_unit_file_round_trips(tmp_path: Path, seed: int | None) -> None:
    unit = draw_unit(seed)
    params.dump_unit(unit, tmp_path / "u.toml", actuator=None)
    assert params.load_unit(tmp_path / "u.toml") == (unit, "electric")


def test_calibration_file_round_trips(tmp_path: Path) -> None:
    cfg = dataclasses.replace(
        EcuConfig(), controller_params=ElectricControllerParams(soft_landing=None, K_motor=-17.0), pulsation=None
    )
    params.dump_calibration(cfg, tmp_path / "c.toml")
    assert params.load_calibration(tmp_path / "c.toml") == cfg


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[electric]\nK_motr = 3.0\n", ["electric.K_motr", "unknown key"]),
        ('[electric]\nK_motor = "fast"\n', ["electric.K_motor", "must be a number", "0.1 .. 1000"]),
        ("[electric]\nK_motor = -5.0\n", ["electric.K_motor", "out of range", "0.1 .. 1000 (%/s)/% PWM"]),
        ("theta_open = 0.0\ntheta_closed = 300.0\n", ["theta_closed", "75 .. 125 %"]),
        ("[sensor]\nadc_bits = 12.5\n", ["sensor.adc_bits", "must be an integer"]),
    ],
)
def test_bad_unit_files_name_file_key_and_range(tmp_path: Path, text: str, words: list[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("theta_open = 0.0\ntheta_closed = 100.0\n" * ("theta_open" not in text) + text)
    with pytest.raises(ConfigError) as err:
        params.load_unit(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg
    for w in words:
        assert w in msg


def test_ranges_name_real_fields() -> None:
    for cls, table in RANGES.items():
        names = {f.name for f in dataclasses.fields(cls)}
        assert set(table) <= names, (cls, set(table) - names)


def test_shipped_files_load() -> None:
    assert params.load_unit(params.shipped("electric-nominal.toml"))[0] == draw_unit(None)
    unit, actuator = params.load_unit(params.shipped("vacuum-nominal.toml"))
    assert actuator == "vacuum" and unit.vacuum == draw_unit(None).vacuum
    cfg = params.load_calibration(params.shipped("ecu-electric.toml"))
    assert isinstance(cfg.controller_params, ElectricControllerParams)
    assert (ROOT / "params" / "ecu-electric.toml").read_text() == params.shipped("ecu-electric.toml").read_text()


def test_shipped_calibration_is_the_design_of_the_reference_model() -> None:
    model = params.load_model(params.shipped("reference-model.toml"))
    assert design(model) == params.load_calibration(params.shipped("ecu-electric.toml"))


def test_ecu_never_imports_the_emulator() -> None:
    for path in (ROOT / "ecu").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] == "emulator" for n in names), path


def test_identification_recovers_a_hidden_unit_from_its_log(tmp_path: Path) -> None:
    nominal = draw_unit(None)
    hidden = dataclasses.replace(
        nominal,
        theta_open=1.5,
        theta_closed=98.0,
        electric=dataclasses.replace(nominal.electric, K_motor=15.0, T_motor=0.032, L_motor=0.022),
    )
    log = tmp_path / "capture.blf"
    identify(7, unit=hidden, record=log)
    model = identify_log(log)  # as a user's capture: only the frames
    span = hidden.theta_closed - hidden.theta_open
    k_true = -hidden.electric.K_motor * 100.0 / span  # in the calibrated position % the ECU sees
    assert model.K_motor == pytest.approx(k_true, rel=0.10)
    assert model.T_motor == pytest.approx(hidden.electric.T_motor, rel=0.10)
    assert abs(model.L_motor - hidden.electric.L_motor) <= 0.002
    assert model.fit_valid_pct > 90.0


def test_reading_a_log_closes_its_reader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A log read for identification is closed after it (python-can's readers close on stop(); an SQLite
    log's connection left open is a ResourceWarning from Python 3.13 on)."""
    import can

    log = tmp_path / "capture.db"
    identify(7, record=log)
    stopped = []
    real = can.LogReader

    def reader(path: str) -> object:
        made = real(path)
        stop = made.stop
        made.stop = lambda: (stopped.append(path), stop())[1]  # type: ignore[method-assign]
        return made

    monkeypatch.setattr(can, "LogReader", reader)
    identify_log(log)
    assert stopped == [str(log)]


def test_slow_heavy_unit_stays_stable_without_overshoot() -> None:
    unit = params.load_unit(params.shipped("electric-slow-heavy.toml"))[0]
    for name in ("fig14", "fig15"):
        result = run_scenario(name, seed=1, unit=unit)
        (step,) = result.steps
        # settling 0.18-0.20 s with the shipped calibration (it was designed for the nominal unit)
        assert step.metrics.overshoot_pct <= 5.0
        assert step.metrics.settling_time_s <= 0.3
        assert step.metrics.steady_state_error_pct <= 0.5


def test_population_is_seeded_and_in_its_spread() -> None:
    units = draw_population(20, seed=4)
    assert units == draw_population(20, seed=4)
    for u in units:
        assert 0.7 * 20.0 <= u.electric.K_motor <= 1.3 * 20.0
        assert 0.015 <= u.electric.L_motor <= 0.025
        assert -5.0 <= u.theta_open <= 5.0


def test_verify_prints_a_pass_table(tmp_path: Path) -> None:
    pop = verify(None, 2, seed=1, spread=Spread(L_motor_s=(0.019, 0.019)))
    text = format_table(pop, pop.worst(1))
    assert "fig14 @0.5s 80->25%" in text and "units stable" in text and "run time" in text
    assert "units whose every step overshoots <= 5 %: " in text


@pytest.mark.parametrize("learn", [False, True])
def test_verify_names_a_command_that_reruns_its_worst_unit_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], learn: bool
) -> None:
    """The printed command re-runs the worst unit's worst scenario with the noise seed and calibration
    verify used (and, with --learn, after the same plant learning): its step shows the figures verify
    found for that unit, to the last digit printed."""
    import re
    import shlex

    cal = params.shipped("ecu-electric.toml")
    flags = ["--learn"] if learn else []
    n = 1 if learn else 3  # the worst of one unit is printed too, and unit 0 meets the spec once learned
    rc = main(["verify", str(cal), "--population", str(n), "--out", str(tmp_path), "--worst", "1", "-q", *flags])
    assert rc == (0 if learn else 3)
    out = capsys.readouterr().out
    command = re.search(r"worst unit file: \S+  \((wgbench run .*)\)", out)
    assert command, out
    worst_unit = verify(params.load_calibration(cal), n, learn=learn).worst(1)[0]
    worst = max(worst_unit.steps, key=lambda s: s.score)
    argv = shlex.split(command.group(1))[1:]
    assert argv[:2] == ["run", worst.scenario] and "--calibration" in argv
    assert ("--learn" in argv) is learn
    main(argv)
    rerun = capsys.readouterr().out
    line = next(x for x in rerun.splitlines() if x.strip().startswith(f"{worst.t_s:.2f} "))
    m = worst.metrics
    assert f" {m.overshoot_pct:.2f}%" in line and f" {m.iae:.3f} " in line, (line, m)
    assert f" {m.steady_state_error_pct:.3f}%" in line, (line, m)


def test_cli_run_with_unit_and_calibration_files(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        ["run", "fig14", "--unit", str(params.shipped("electric-slow-heavy.toml")),
         "--calibration", str(params.shipped("ecu-electric.toml"))]
    )  # fmt: skip
    assert rc == 0
    assert "PASS" in capsys.readouterr().out


def test_cli_rejects_a_vacuum_unit_for_an_electric_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "fig14", "--unit", str(params.shipped("vacuum-nominal.toml"))]) == 1
    assert "vacuum unit" in capsys.readouterr().err


@pytest.mark.parametrize("index", [13, 16])
def test_reference_trajectory_keeps_small_steps_from_overshooting_off_design(index: int) -> None:
    """Units of the verify population that differ from the design (13: dead time 23.7 ms against the
    20 ms designed for; 16: K x1.26, T x1.30): the shipped calibration's reference trajectory holds the
    small steps at 3000 rpm within 5 % overshoot (measured 0.0-2.5 %); the same calibration with the
    demand stepped straight into the LQR overshoots them (measured 18.6-23.0 % on the way back)."""
    unit = draw_population(index + 1, seed=0)[index]
    shipped = params.load_calibration(params.shipped("ecu-electric.toml"))
    assert isinstance(shipped.controller_params, ElectricControllerParams)
    assert shipped.controller_params.ref_wn is not None
    no_traj = dataclasses.replace(shipped.controller_params, ref_wn=None)
    stepped = dataclasses.replace(shipped, controller_params=no_traj)
    with_traj = run_scenario("small3000", seed=index, ecu_config=shipped, unit=unit)
    without = run_scenario("small3000", seed=index, ecu_config=stepped, unit=unit)
    assert [s.metrics.overshoot_pct <= 5.0 for s in with_traj.steps] == [True, True]
    assert max(s.metrics.overshoot_pct for s in without.steps) > 8.0


@pytest.mark.asyncio
async def test_without_a_calibration_the_ecu_is_flashed_with_the_shipped_one() -> None:
    """Wherever nobody names a calibration, the ECU runs the identified and designed one, not the
    controller's built-in parameters (which equal no unit's identification)."""
    from harness.experiments.scenarios import get, scenario_config
    from harness.sim import SimBench

    shipped = params.load_calibration(params.shipped("ecu-electric.toml")).controller_params
    assert shipped != ElectricControllerParams()
    assert params.ecu_default("electric").controller_params == shipped
    assert scenario_config(get("fig14")).controller_params == shipped
    async with SimBench(seed=1) as bench:
        assert bench.ecu_config.controller_params == shipped
    assert params.ecu_default("vacuum").actuator == "vacuum"  # no identified vacuum calibration yet
