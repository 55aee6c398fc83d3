"""Figs. 17-19 on the simulated-time bench: the lambda PI as the paper reports it, the direction-aware law beyond it."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import matplotlib.image
import numpy as np
import pytest

from ecu.lambda_pi import LambdaPIParams
from harness.cli import main as wgbench
from harness.experiments.scenarios import SCENARIOS, VACUUM_LAMBDAS, VACUUM_SPECS, ScenarioResult, get, run_scenario
from harness.experiments.vacuum_figures import StepFigures, figures, names


@cache
def res(name: str, seed: int = 1) -> ScenarioResult:
    return run_scenario(name, seed=seed)


def fig(name: str, seed: int = 1) -> tuple[StepFigures, ...]:
    return tuple(figures(res(name, seed)))


def test_every_vacuum_scenario_is_registered_with_its_figures_spec() -> None:
    for name in names():
        scn = SCENARIOS[name]
        assert scn.actuator == "vacuum" and scn.spec == VACUUM_SPECS[scn.paper_figure]
        # the lambda PI's shortfalls are named with their figures; the direction-aware law has none
        assert bool(scn.xfail) == (scn.controller == "lambda-pi"), name
        assert all(x.measured for x in scn.xfail)
    assert SCENARIOS["fig19-l0.8"].engine_rpm == 3000.0 and SCENARIOS["fig19-l0.8"].throttle_pct == 25.0
    assert SCENARIOS["fig17-l0.6"].engine_rpm == 2400.0 and SCENARIOS["fig17-l0.6"].throttle_pct == 30.0


SATURATION_MARGIN_PCT = 5.0  # of duty: "does not saturate" means it stays this far from 0 and 100 %


@pytest.mark.parametrize("figure", ["17", "18"])
def test_lambda_pi_does_not_saturate_for_lambda_of_one_and_more(figure: str) -> None:
    """Figs. 17/18 captions: "when lam >= 1 the control signal does not saturate", on the recorded duty."""
    for lam in VACUUM_LAMBDAS:
        result = res(f"fig{figure}-l{lam}")
        _, duty = result.trace.window("Command_Duty", result.t0 + 0.5, result.t0 + result.scenario.duration_s)
        assert duty.size > 2000  # every WG_Command after the step, 1 ms apart
        (step,) = fig(f"fig{figure}-l{lam}")
        assert (step.duty_min_pct, step.duty_max_pct) == (float(duty.min()), float(duty.max()))
        if lam >= 1.0:
            assert duty.min() >= SATURATION_MARGIN_PCT and duty.max() <= 100.0 - SATURATION_MARGIN_PCT, (lam, step)
    # below 1 it does on the opening step, where the kick meets the high gain near closed
    assert fig("fig18-l0.6")[0].duty_min_pct == 0.0 and fig("fig18-l0.8")[0].duty_min_pct == 0.0


def test_a_small_lambda_does_saturate_the_closing_step() -> None:
    """The fig. 17 check can fail: lam = 0.4 on the same closing step drives the duty to 100 %."""
    scn = replace(get("fig17-l0.6"), name="fig17-l0.4", controller_params=LambdaPIParams(lam=0.4), xfail=())
    (step,) = figures(run_scenario(scn))
    assert step.saturated and step.duty_max_pct == 100.0


def test_lambda_pi_closing_first_reaches_the_reference_after_about_0_75_s() -> None:
    """Fig. 17: every lam reaches 75 % for the first time some 0.75 s after the step (here 0.8-1.2 s)."""
    firsts = [fig(f"fig17-l{lam}")[0].first_reach_s for lam in VACUUM_LAMBDAS]
    for t in firsts:
        assert 0.6 <= t <= 1.3, firsts
    assert firsts == sorted(firsts)  # a larger lam is a slower loop


def test_lambda_pi_opening_is_faster_than_closing() -> None:
    """Section 7: closing works against the exhaust flow, opening is carried by it."""
    for lam in VACUUM_LAMBDAS:
        closing, opening = fig(f"fig17-l{lam}")[0], fig(f"fig18-l{lam}")[0]
        assert opening.rise_s < closing.rise_s / 3.0
        assert opening.first_reach_s < closing.first_reach_s / 3.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_direction_aware_closes_twice_as_fast_without_more_overshoot(seed: int) -> None:
    """Fig. 17 step: settling (2 % band) at most half the lam = 0.8 PI's, overshoot no larger."""
    (pi,) = fig("fig17-l0.8", seed)
    (da,) = fig("fig17-da", seed)
    assert res("fig17-da", seed).verdicts("PASS") == res("fig17-da", seed).checks
    assert math.isfinite(da.settling_s)
    assert da.settling_s <= 0.5 * pi.settling_s, (da, pi)
    assert da.overshoot_pct <= pi.overshoot_pct, (da, pi)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_direction_aware_is_no_worse_opening(seed: int) -> None:
    (pi,) = fig("fig18-l0.8", seed)
    (da,) = fig("fig18-da", seed)
    assert math.isfinite(da.settling_s)
    assert da.settling_s <= pi.settling_s and da.overshoot_pct <= pi.overshoot_pct, (da, pi)


def test_fig19_sequence() -> None:
    """Fig. 19: the PI overshoots on most steps; the direction-aware law settles every one of them."""
    pi, da = fig("fig19-l0.8"), fig("fig19-da")
    assert len(pi) == len(da) == 6
    assert sum(s.overshoot_pct > 2.0 for s in pi) >= 3
    for s in da:
        assert s.settling_s < 1.4, s
    assert np.mean([s.settling_s for s in da]) < 0.8


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_specs_hold_on_three_units(seed: int) -> None:
    """The direction-aware controller meets every bound; the lambda PI fails exactly its expected failures."""
    for name in names():
        result = res(name, seed)
        assert not result.verdicts("FAIL") and not result.verdicts("XPASS"), (name, result.checks)
        assert bool(result.verdicts("XFAIL")) == (result.scenario.controller == "lambda-pi"), name


def test_plot_draws_a_vacuum_scenario_in_the_papers_layout(tmp_path) -> None:
    png = tmp_path / "fig17.png"
    assert wgbench(["run", "fig17-l0.8", "--plot", str(png)]) == 0  # its shortfalls fail as expected
    assert png.stat().st_size > 20_000
    img = matplotlib.image.imread(png)
    assert img.shape[0] > 400 and img.shape[1] > 600
    # not a blank canvas: two panels of curves and text
    assert float(np.std(img[..., :3])) > 0.05
