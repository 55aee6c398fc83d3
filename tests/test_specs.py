"""Every scenario has a spec and every spec can fail: refusal at definition, expected failures (XFAIL)
and strictness (XPASS fails the run), and deliberately bad calibrations that the judge must fail."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from dbc.errors import ConfigError
from ecu.app import EcuConfig
from ecu.electric import ElectricControllerParams
from ecu.lambda_pi import LambdaPIParams
from emulator.unit import draw_unit
from harness.cli import main as wgbench
from harness.experiments.scenarios import (
    SCENARIOS,
    FigureBound,
    Scenario,
    Step,
    XFail,
    evaluate,
    get,
    run_scenario,
)

STEPS = (Step(0.0, 20.0), Step(0.5, 75.0))


def _verdicts(result, verdict: str) -> set[str]:  # type: ignore[no-untyped-def]
    return {c.name for c in result.verdicts(verdict)}


def test_every_registered_scenario_has_a_spec_that_can_fail() -> None:
    for name, scn in SCENARIOS.items():
        assert scn.spec is not None or scn.figures, name
        for bound in scn.figures:
            assert bound.lo > -math.inf or bound.hi < math.inf, (name, bound)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_meets_its_spec_on_unit_1(name: str) -> None:
    """What `wgbench run NAME` exits 0 on: no FAIL, no XPASS, and at least one row judged."""
    result = run_scenario(name, seed=1)
    assert result.checks and result.passed, [(c.name, c.value, c.verdict) for c in result.checks if not c.passed]


def test_a_scenario_without_a_spec_is_refused_at_definition() -> None:
    with pytest.raises(ConfigError, match="no spec"):
        Scenario("bare", "no spec", STEPS, 1.0, spec=None)
    with pytest.raises(ConfigError, match="judge"):
        Scenario("unjudged", "bounds, nobody computes them", STEPS, 1.0, figures=(FigureBound("x", "", 0.0, 1.0),))
    with pytest.raises(ConfigError, match="lacks"):
        Scenario("odd", "xfail of a row it has not", STEPS, 1.0, xfail=(XFail("rise_s", "?"),))
    with pytest.raises(ConfigError, match="step 2"):
        Scenario("odd", "xfail on a step it has not", STEPS, 1.0, xfail=(XFail("settling_s", "?", step=2),))


def test_lambda_pi_shortfalls_are_expected_failures_and_the_run_passes(capsys: pytest.CaptureFixture[str]) -> None:
    """fig18-l0.8 overshoots 42 % of the step onto the open stop: XFAIL, and `wgbench run` exits 0."""
    assert wgbench(["run", "fig18-l0.8"]) == 0
    out = capsys.readouterr().out
    assert "XFAIL (overshoot, settling, ss err)" in out
    assert "expected failure overshoot_pct <= 6: 41.556 %, failed as expected" in out
    assert out.strip().splitlines()[-1] == "verdict: PASS (3 XFAIL)"


def test_an_expected_failure_that_passes_fails_the_run(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Strict: the direction-aware controller claimed to overshoot fig. 17 does not; XPASS, exit 3."""
    scn = replace(get("fig17-da"), name="fig17-da-claimed", xfail=(XFail("overshoot_pct", "claimed 5 %"),))
    result = run_scenario(scn)
    assert _verdicts(result, "XPASS") == {"overshoot_pct"} and not result.passed
    monkeypatch.setitem(SCENARIOS, scn.name, scn)
    assert wgbench(["run", scn.name]) == 3
    out = capsys.readouterr().out
    assert "XPASS (overshoot)" in out and "PASSED UNEXPECTEDLY" in out
    assert out.strip().splitlines()[-1] == "verdict: FAIL (3 PASS, 1 XPASS)"


def test_an_expected_failure_is_only_expected_on_the_units_it_names() -> None:
    """fig19-l0.8's 85 -> 20 step overshoots 31 % on unit 1 only: on unit 1 XFAIL, a FAIL elsewhere if it did."""
    scn = get("fig19-l0.8")
    (x,) = [x for x in scn.xfail if x.figure == "overshoot_pct"]
    assert x.step == 4 and x.seeds == (1,)
    result = run_scenario(scn, seed=1)
    assert result.passed
    assert [c.verdict for c in result.steps[3].checks if c.name == "overshoot_pct"] == ["XFAIL"]


def test_a_slow_calibration_fails_settling() -> None:
    """+-10 % PWM authority: the fig. 14 step takes 0.37 s to settle into 2 %, over the 0.3 s allowed."""
    slow = EcuConfig(controller_params=ElectricControllerParams(duty_min=40.0, duty_max=60.0))
    result = run_scenario("fig14", ecu_config=slow)
    assert not result.passed
    assert _verdicts(result, "FAIL") == {"settling_s"}
    assert 0.3 < result.steps[0].metrics.settling_time_s < 0.5


def test_an_overshooting_calibration_fails_overshoot() -> None:
    """An integral weight 100 times the design's: 17 % overshoot on fig. 14."""
    hot = EcuConfig(controller_params=ElectricControllerParams(qi=1e4))
    result = run_scenario("fig14", ecu_config=hot)
    assert "overshoot_pct" in _verdicts(result, "FAIL")
    assert result.steps[0].metrics.overshoot_pct > 10.0


def test_a_slow_lambda_fails_the_direction_aware_controllers_spec() -> None:
    """lam = 5 on the fig. 17 step, against the bounds the direction-aware controller meets."""
    scn = replace(get("fig17-da"), controller="lambda-pi", controller_params=LambdaPIParams(lam=5.0))
    result = run_scenario(scn)
    assert {"settling_s", "first_reach_s"} <= _verdicts(result, "FAIL")
    assert not result.passed


def test_the_stop_errors_are_judged_against_the_units_truth() -> None:
    """fig11's learned stops judged against another unit's stop voltages: out of bounds."""
    result = run_scenario("fig11", seed=1)
    assert result.passed
    other = evaluate(result.scenario, result.trace, 1, result.t0, unit=draw_unit(3))
    assert {"stop_closed_error_pct", "stop_open_error_pct"} <= _verdicts(other, "FAIL")


def test_landing_without_soft_landing_fails_the_impact_bound() -> None:
    scn = replace(get("fig13"), controller_params=ElectricControllerParams(soft_landing=None))
    result = run_scenario(scn, seed=1)
    assert "impact_speed_pct_s" in _verdicts(result, "FAIL")
    assert result.figure("impact_speed_pct_s") > 300.0


def test_no_filter_fails_the_ripple_reduction() -> None:
    scn = replace(get("pulsation2400"), ecu={"pulsation": None})
    result = run_scenario(scn, seed=1)
    assert {"ripple_reduction_db", "ripple_pct", "filter_flag"} <= _verdicts(result, "FAIL")
    assert abs(result.figure("ripple_reduction_db")) < 1.0  # the same as its reference without a filter


def test_a_step_starts_where_the_valve_truly_was() -> None:
    """fig. 17's vacuum valve has not reached 20 % when the step comes: the step is measured from 17.4 %."""
    result = run_scenario("fig17-l0.8")
    t, y = result.trace.signal("Truth_Position")
    before = y[t < result.t0 + 0.5][-1]
    (step,) = result.steps
    assert step.metrics.start_pct == before == pytest.approx(17.4, abs=0.1)
    assert step.metrics.end_pct == 75.0
