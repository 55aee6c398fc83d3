"""Re-identification of eq. (6)/(7) on the bench against the constants the ECU ships with (ecu.vacuum)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ecu import vacuum
from emulator.unit import Unit
from harness.cli import main
from harness.experiments import vacuum_id
from harness.experiments.scenarios import run_scenario
from harness.experiments.vacuum_id import STEP_POINT, identify
from harness.nodes import params


@pytest.fixture(scope="module")
def identified():
    # the shipped constants come from 40 s ramps at three operating points; this is the same
    # experiment at a sixth of the cost: 20 s ramps at the fig. 17 point only.  The faster ramp
    # lags more on the way up (more apparent hysteresis, a flatter line, c_wg,max further up)
    return identify(None, ramp_s=20.0, points=(STEP_POINT,))


def test_static_compensator_eq6(identified) -> None:
    m = identified.fmap
    assert m.c1 == pytest.approx(vacuum.C1, rel=0.04)
    assert m.c2 == pytest.approx(vacuum.C2, abs=1.5)
    assert m.c_wg_min == pytest.approx(vacuum.IDENTIFIED.c_wg_min, abs=1.5)
    assert m.c_wg_max == pytest.approx(vacuum.IDENTIFIED.c_wg_max, abs=2.5)


def test_time_constant_eq7_and_hysteresis(identified) -> None:
    assert identified.T_wg == pytest.approx(vacuum.T_WG_S, rel=0.1)
    # the faster ramp can only add up-ramp lag to the apparent play
    assert vacuum.HYST_PCT - 0.3 <= identified.hyst_pct <= vacuum.HYST_PCT + 1.5


def test_model_fit_eq2_is_like_the_papers(identified) -> None:
    """Paper, fig. 7: 83.71 % on validation data, low because of the nonlinearities."""
    assert 80.0 < identified.fit_valid_pct < 95.0
    assert 80.0 < identified.fit_ident_pct < 95.0
    assert identified.fit_ramps_pct > 85.0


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
    assert params.model_actuator(model_file) == "vacuum"
    model = params.load_vacuum_model(model_file)
    assert model.c1 == pytest.approx(vacuum.C1, rel=0.04) and model.fit_valid_pct > 80.0
    assert main(["design", str(model_file), "-o", str(cal_file), "--controller", "direction-aware"]) == 0
    cal = params.load_calibration(cal_file)
    assert cal.controller == "direction-aware" and cal.controller_params.c1 == round(model.c1, 2)
    assert run_scenario("fig17-da", ecu_config=cal).passed
