"""Re-identification of eq. (6)/(7) on the bench against the constants the ECU ships with (ecu.vacuum)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dbc.errors import ConfigError
from ecu import vacuum
from emulator.unit import Unit
from harness.cli import main
from harness.experiments import vacuum_id
from harness.experiments.scenarios import run_scenario
from harness.experiments.vacuum_id import STEP_POINT, identify
from harness.nodes import params
from harness.sim import SimBench, run_in_sim_time


@pytest.fixture(scope="module")
def identified():
    # the shipped constants come from 40 s ramps at three operating points; this is the same
    # experiment at a sixth of the cost: 20 s ramps at the fig. 17 point only.  The faster ramp
    # lags more on the way up (more apparent hysteresis, a flatter line, c_wg,max further up)
    return identify(None, ramp_s=20.0, points=(STEP_POINT,))


# the tests of the one identification run on one test worker: it is made once, not once on each
IDENTIFIED = pytest.mark.xdist_group("vacuum-identified")


@IDENTIFIED
def test_static_compensator_eq6(identified) -> None:
    m = identified.fmap
    assert m.c1 == pytest.approx(vacuum.C1, rel=0.04)
    assert m.c2 == pytest.approx(vacuum.C2, abs=1.5)
    assert m.c_wg_min == pytest.approx(vacuum.IDENTIFIED.c_wg_min, abs=1.5)
    assert m.c_wg_max == pytest.approx(vacuum.IDENTIFIED.c_wg_max, abs=2.5)


@IDENTIFIED
def test_time_constant_eq7_and_hysteresis(identified) -> None:
    assert identified.T_wg == pytest.approx(vacuum.T_WG_S, rel=0.1)
    # the faster ramp can only add up-ramp lag to the apparent play
    assert vacuum.HYST_PCT - 0.3 <= identified.hyst_pct <= vacuum.HYST_PCT + 1.5


@IDENTIFIED
def test_model_fit_eq2_is_like_the_papers(identified) -> None:
    """Paper, fig. 7: 83.71 % on validation data, low because of the nonlinearities."""
    assert 80.0 < identified.fit_valid_pct < 95.0
    assert 80.0 < identified.fit_ident_pct < 95.0
    assert identified.fit_ramps_pct > 85.0


@IDENTIFIED
def test_identify_and_design_on_the_command_line(
    identified: vacuum_id.VacuumIdentified, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The commands `make calibration` runs, on this module's shorter experiment: a model file, then a
    calibration that runs the vacuum scenarios."""
    asked = []

    def shorter(seed: int | None, unit: Unit | None = None) -> vacuum_id.VacuumIdentified:
        asked.append(unit)
        return identified

    monkeypatch.setattr(vacuum_id, "identify", shorter)
    model_file, cal_file = tmp_path / "vac-model.toml", tmp_path / "ecu-vac.toml"
    unit = str(params.shipped("vacuum-nominal.toml"))
    assert main(["identify", "--unit", unit, "-o", str(model_file), "-q"]) == 0
    assert asked == [params.load_unit(unit)[0]]
    model = params.load_any_model(model_file)
    assert isinstance(model, vacuum.VacuumModel)
    assert model.c1 == pytest.approx(vacuum.C1, rel=0.04) and model.fit_valid_pct > 80.0
    assert main(["design", str(model_file), "-o", str(cal_file), "--controller", "direction-aware"]) == 0
    cal = params.load_calibration(cal_file)
    assert cal.controller == "direction-aware" and cal.controller_params.c1 == round(model.c1, 2)
    assert run_scenario("fig17-da", ecu_config=cal).passed


def test_a_users_log_gives_the_bench_identification_of_the_same_run(tmp_path: Path) -> None:
    """One recorded run (a 10 s ramp up and down, then duty steps), read back as a user's capture: its
    ramp and its steps are told apart, and the model is the one fitted on the bench's own record of the
    same run (the same samples: equal to rounding)."""
    log = tmp_path / "vacuum.blf"
    rpm, throttle = STEP_POINT

    async def run() -> tuple[tuple[float, float], tuple[float, float], list[tuple[vacuum.Array, vacuum.Array]]]:
        async with SimBench(
            actuator="vacuum", seed=None, engine_rpm=rpm, throttle_pct=throttle, start_pct=0.0, record=log
        ) as bench:
            t0 = bench.now
            ramp = await vacuum_id.record(bench, vacuum_id.ramp(10.0))
            t1 = bench.now
            steps = await vacuum_id.record(bench, vacuum_id.IDENT_STEPS[:5])
            return (t0 + 0.05, t1), (t1 + 0.05, bench.now), [ramp, steps]

    w_ramp, w_steps, (ramp, steps) = run_in_sim_time(run)
    on_bench = vacuum_id.fit([ramp], steps)
    from_log = vacuum_id.identify_log(log, windows=[w_steps, w_ramp])  # in any order
    assert from_log.fmap.c1 == pytest.approx(on_bench.fmap.c1, rel=1e-9)
    assert from_log.fmap.c2 == pytest.approx(on_bench.fmap.c2, rel=1e-9)
    assert from_log.T_wg == pytest.approx(on_bench.T_wg, rel=1e-9)
    assert from_log.hyst_pct == pytest.approx(on_bench.hyst_pct, rel=1e-9)
    assert from_log.fit_ident_pct > 80.0
    with pytest.raises(ConfigError, match="needs a duty ramp"):
        vacuum_id.identify_log(log, windows=[w_steps])
    # the same on the command line, into a model file
    model_file = tmp_path / "model.toml"
    argv = ["identify", "--actuator", "vacuum", "--log", str(log), "-o", str(model_file), "-q"]
    assert main([*argv, "--window", *map(str, w_ramp), "--valid-window", *map(str, w_steps)]) == 0
    assert params.load_vacuum_model(model_file).c1 == pytest.approx(on_bench.fmap.c1, rel=1e-9)
