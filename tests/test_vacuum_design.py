"""The vacuum actuator's identify -> design workflow: a model file of eq. (6)/(7), a calibration file
for the lambda-tuned PI or the direction-aware controller, and the shipped vacuum calibration made
that way."""

from __future__ import annotations

from pathlib import Path

import pytest

from ecu import vacuum
from ecu.app import EcuConfig
from ecu.direction_aware import DirectionAwareParams
from ecu.lambda_pi import LambdaPIParams
from harness.cli import main
from harness.experiments.design import design_vacuum
from harness.nodes import params


def test_the_shipped_vacuum_calibration_is_the_design_of_its_reference_model() -> None:
    model = params.load_vacuum_model(params.shipped("vacuum-reference-model.toml"))
    shipped = params.load_calibration(params.shipped("ecu-vacuum.toml"))
    assert design_vacuum(model) == shipped == params.ecu_default("vacuum")
    p = shipped.controller_params
    assert isinstance(p, LambdaPIParams)
    # the ECU's identified constants (ecu.vacuum) are that model, rounded
    assert (p.c1, p.c2, p.T_wg) == (vacuum.C1, vacuum.C2, vacuum.T_WG_S)
    assert round(model.hyst_pct, 1) == vacuum.HYST_PCT


def test_design_takes_the_map_and_the_lag_or_the_play_from_the_model() -> None:
    model = vacuum.VacuumModel(c1=1.234, c2=-20.06, hyst_pct=4.26, T_wg=0.2104)
    pi = design_vacuum(model)
    assert pi.actuator == "vacuum" and pi.controller is None
    assert isinstance(pi.controller_params, LambdaPIParams)
    assert (pi.controller_params.c1, pi.controller_params.c2, pi.controller_params.T_wg) == (1.23, -20.1, 0.21)
    da = design_vacuum(model, controller="direction-aware")
    assert da.controller == "direction-aware" and isinstance(da.controller_params, DirectionAwareParams)
    assert (da.controller_params.c1, da.controller_params.hyst_pct) == (1.23, 4.3)
    # what the model does not tell stays the base calibration's
    tuned = design_vacuum(model, EcuConfig(actuator="vacuum", controller_params=LambdaPIParams(lam=1.5)))
    assert tuned.controller_params.lam == 1.5


def test_the_vacuum_commands_refuse_what_they_cannot_do(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "capture.asc"
    log.write_text("")
    assert main(["identify", "--actuator", "vacuum", "--log", str(log)]) == 1
    err = capsys.readouterr().err
    assert "no frames" in err and len(err.strip().splitlines()) == 1, err
    assert main(["identify", "--unit", str(params.shipped("electric-nominal.toml")), "--actuator", "vacuum"]) == 1
    assert "not a vacuum one" in capsys.readouterr().err
    ref = str(params.shipped("reference-model.toml"))
    assert main(["design", ref, "-o", str(tmp_path / "x.toml"), "--controller", "lambda-pi"]) == 1
    assert "electric model" in capsys.readouterr().err
    with pytest.raises(Exception, match="vacuum model"):
        params.load_model(params.shipped("vacuum-reference-model.toml"))
